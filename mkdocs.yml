# The documentation site: `make docs` builds it into site/ (mkdocs build --strict), offline:
# no web fonts (theme.font: false) and no plugin that fetches anything at build time.
site_name: quadmpc
site_description: A closed-loop multirotor MPC simulation testbed (MuJoCo, PIQP, Rerun)
docs_dir: docs
site_dir: site
strict: true
validation:  # under --strict, a link to a missing page or heading fails the build
  links:
    anchors: warn
use_directory_urls: false  # pages open from file:// as well as from a server
exclude_docs: |
  hooks/
  *.py
  *.toml

theme:
  name: material
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: indigo
      toggle:
        icon: material/weather-night
        name: Dark mode
    - scheme: slate
      primary: indigo
      toggle:
        icon: material/weather-sunny
        name: Light mode

extra_css:
  - stylesheets/extra.css

hooks:
  - docs/hooks/api_paths.py
  - docs/hooks/reference.py
  - docs/hooks/benchmarks.py
  - docs/hooks/changelog.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          # the package-dir mapping (mpc/ is quadmpc.mpc, ...): docs/hooks/api_paths.py lays
          # the package out as installed under build/docs-api/, where griffe reads it
          paths: [build/docs-api]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 4  # under the API page's own h2 and h3 sections
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            filters: ["!^_"]

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.inlinehilite

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The paper's scenarios: paper.md
  - Running: running.md
  - Option reference: reference.md
  - Scenario files: scenarios.md
  - Conditions: conditions.md
  - Studies: studies.md
  - Tuning: tune.md
  - Vehicles: vehicles.md
  - Controllers: controllers.md
  - Inner loops: inner.md
  - The shared sky: sky.md
  - Recordings and the viewer: recordings.md
  - Gymnasium environment: gym.md
  - Python API: api.md
  - The MPC alone: mpc.md
  - The MPC as embedded C: codegen.md
  - Benchmarks: benchmarks.md
  - Changelog: changelog.md
