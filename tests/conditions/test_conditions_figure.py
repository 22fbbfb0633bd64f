"""The README's conditions figure: figures.conditions_figure and docs/conditions_figure.py."""

import importlib.util
import math
from dataclasses import replace
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from quadmpc.sim.output.figures import DPI, conditions_figure
from quadmpc.sim.run import scenarios
from quadmpc.sim.run.cascade import RunSettings, run

# make test, not make test-fast: closed-loop runs of whole scenarios
pytestmark = pytest.mark.slow

SCRIPT = Path(__file__).resolve().parents[2] / "docs" / "conditions_figure.py"


def _script():
    spec = importlib.util.spec_from_file_location("conditions_figure_script", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def runs():
    script = _script()
    nominal = replace(scenarios.spiral(), duration=4.0, settle_time=2.0)
    loaded = replace(nominal, name="spiral-loaded", conditions=script.LOADED)
    settings = RunSettings(preview=True)
    return run(nominal, settings), run(loaded, settings)


def test_conditions_figure_draws_error_and_tilt_panels(runs, tmp_path):
    nominal, loaded = runs
    png = tmp_path / "sub" / "conditions.png"
    fig = conditions_figure(nominal, loaded, path=png)
    ax_e, ax_t = fig.axes
    assert ax_e.get_yscale() == "log" and ax_t.get_yscale() == "linear"
    # both runs on each panel, labelled
    labels_e = [ln.get_label() for ln in ax_e.get_lines()]
    labels_t = [ln.get_label() for ln in ax_t.get_lines()]
    for labels in (labels_e, labels_t):
        assert any(s.startswith("nominal") for s in labels)
        assert any(s.startswith("loaded") for s in labels)
    # phi_max drawn at the MPC's limit; the wind's holding tilt drawn (the loaded run has wind)
    phi = math.degrees(nominal.mpc_config.phi_max)
    limit = [ln for ln in ax_t.get_lines() if ln.get_label().startswith(r"$\phi_{max}$")]
    assert limit and np.allclose(limit[0].get_ydata(), phi)
    assert any("hold against the wind" in s for s in labels_t)
    # the error curves never drop below the log floor (an error of 0 stays drawable)
    for ln in ax_e.get_lines():
        if ln.get_label().startswith("_"):  # unlabelled: the settle-time marker
            continue
        assert np.all(np.asarray(ln.get_ydata(), dtype=float) > 0)
    # the PNG exists at the figure's size
    img = matplotlib.image.imread(png)
    w, h = fig.get_size_inches()
    assert img.shape[:2] == (round(h * DPI), round(w * DPI))
    assert "1.2 kg" in fig._suptitle.get_text() and "Kalman" in fig._suptitle.get_text()


def test_conditions_figure_writes_nothing_without_a_path(runs, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    conditions_figure(*runs)
    assert list(tmp_path.iterdir()) == []


def test_conditions_figure_script_runs(tmp_path, capsys):
    out = tmp_path / "c.png"
    assert _script().main(["--duration", "2", "--out", str(out)]) == 0
    assert out.stat().st_size > 10_000
    text = capsys.readouterr().out
    assert "spiral-full-preview: ok" in text and "spiral-loaded-full-preview" in text
