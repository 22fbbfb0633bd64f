"""MkDocs hook: the option reference, generated from the code at build time.

A page holds a marker line ``<!-- quadmpc:options -->`` (every ``quadmpc`` command's options)
or ``<!-- quadmpc:scenario-keys -->`` (every key a scenario file accepts); the hook replaces
it with Markdown tables. Each table comes from one small function below (``cli_options``,
``scenario_keys``) that reads the declarations the code itself uses (the argparse parsers,
whose run options are built from the settings' declarations, and for every table of a
settings owner -- ``[mpc]``, ``[run]``, ``[vehicle]``, the conditions -- the declarations
themselves, :func:`quadmpc.settings.reference_rows`: key, default, what, range, unit, what it
applies to), so that the reference cannot disagree with the command.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from typing import Any

OPTIONS = "<!-- quadmpc:options -->"
SCENARIO_KEYS = "<!-- quadmpc:scenario-keys -->"


# ------------------------------------------------------------------ the data
def _parser() -> argparse.ArgumentParser:
    """The ``quadmpc`` command's parser (the one ``quadmpc.sim.cli.main`` parses with)."""
    from quadmpc.sim import cli

    return cli._parser()


def cli_options() -> list[tuple[str, list[dict[str, str]]]]:
    """Every ``quadmpc`` command and its arguments: ``[(command, [row, ...]), ...]``.

    A row has ``option`` (the flags, or the positional's name), ``value`` (its metavar or
    choices, as Markdown), ``default`` and ``help``, as argparse holds them.
    """
    ap = _parser()
    out: list[tuple[str, list[dict[str, str]]]] = [("quadmpc", _rows(ap))]
    (sub,) = [a for a in ap._actions if isinstance(a, argparse._SubParsersAction)]
    for name, p in sub.choices.items():
        out.append((f"quadmpc {name}", _rows(p)))
    return out


def _rows(p: argparse.ArgumentParser) -> list[dict[str, str]]:
    rows = []
    for a in p._actions:
        if isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        if a.option_strings:
            option = ", ".join(a.option_strings)
        else:
            option = a.metavar or a.dest
        if a.choices is not None and not isinstance(a.choices, dict):
            value = " \\| ".join(f"`{c}`" for c in a.choices)
        elif a.nargs == 0 or not a.option_strings:
            value = ""
        else:
            value = a.metavar or a.dest.upper()
            value = f"`[{value}]`" if a.nargs == "?" else f"`{value}`"
        default = a.default
        if default in (None, False, [], argparse.SUPPRESS) or not a.option_strings:
            default = ""
        rows.append(
            {"option": option, "value": value, "default": str(default), "help": a.help or ""}
        )
    return rows


def scenario_keys() -> list[tuple[str, list[dict[str, str]]]]:
    """Every key of a scenario file: ``[(table, [row, ...]), ...]`` with ``key``, ``default``.

    The tables and keys are the config file's own (``quadmpc.sim.run.config_file``: the key
    sets it checks a file against, and the fields of the dataclasses it builds); a default is
    the dataclass field's.
    """
    from quadmpc.attitude.control import AttitudeGains
    from quadmpc.mpc.avoid import AvoidConfig
    from quadmpc.mpc.config import MPCConfig
    from quadmpc.sim.conditions import aero, estimator, sensors, vehicle, wind
    from quadmpc.sim.run import config_file as cf
    from quadmpc.sim.run.settings import RunSettings
    from quadmpc.sim.sky import world as sw

    def table(keys: set[str], defaults: dict[str, Any]) -> list[dict[str, str]]:
        return [{"key": k, "default": _toml(defaults.get(k, ""))} for k in sorted(keys)]

    shapes = []
    for shape in cf._SHAPES:
        shapes.append({"key": f"shape = {_toml(shape)}", "default": "", "keys": _shape_keys(shape)})
    kind = {"key": "kind", "default": '"none"', "what": '`"none"` or `"kalman"`: the filter on'}
    return [
        ("top level", table(cf._TOP, {})),
        ("[reference] (its keys by shape)", shapes),
        ("[[disturbance]]", table({"t_start", "t_end", "force"}, {})),
        ("[mpc]", _declared(MPCConfig)),
        ("[run]", _declared(RunSettings)),
        ("[attitude]", _declared(AttitudeGains)),
        ("[controller]", [{"key": "(any)", "default": "the factory's keyword arguments"}]),
        ("[inner]", [{"key": "(any)", "default": "the inner loop factory's keyword arguments"}]),
        ("[vehicle]", _declared(vehicle.VehicleConfig)),
        ("[wind]", _declared(wind.WindConfig)),
        ("[[wind.gust]]", _declared(wind.Gust)),
        ("[aero]", _declared(aero.AeroConfig)),
        ("[sensors]", _declared(sensors.SensorConfig)),
        ("[estimator]", [kind, *_declared(estimator.KalmanConfig)]),
        # the shared sky (quadmpc.sim.sky.world: the keys its reader checks a file against)
        ("[world]", table(set(sw._WORLD_KEYS), {"ground": False})),
        ("[world.field]", table(set(sw._FIELD_KEYS), sw.FIELD_DEFAULTS)),
        ("[world.swap]", table(set(sw._SWAP_KEYS), sw.SWAP_DEFAULTS)),
        ("[[obstacles]]", table(set(sw._OBSTACLE_KEYS), _defaults(sw.Obstacle))),
        (
            "[[gates]]",
            table(set(sw._GATE_KEYS), _defaults(sw.Gate)),
        ),
        ("[[vehicles]]", table(set(sw._VEHICLE_KEYS), {"model": "quadrotor"})),
        ("[avoid]", _declared(AvoidConfig)),
    ]


def _defaults(cls: Any) -> dict[str, Any]:
    """A dataclass's field defaults by name (the fields without one left out)."""
    return {
        f.name: f.default for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING
    }


def _declared(cls: Any) -> list[dict[str, str]]:
    """The keys of a settings owner's table, from its declarations (:mod:`quadmpc.settings`):
    each key with its default and what it is (doc, unit, range, what it applies to)."""
    from quadmpc.settings import declared, reference_rows, toml_key

    settings = declared(cls)
    rows = []
    for s, r in zip(settings, reference_rows(settings), strict=True):
        key = toml_key(s)
        if key is None:
            continue
        default, unit = s.default, r["unit"]
        if default is dataclasses.MISSING:  # a key every table must give (a gust's)
            default = ""
        if key.endswith("_deg") and unit == "rad":  # a file gives the angle in degrees
            default, unit = round(math.degrees(default), 9), ""
        what = r["doc"]
        if unit or r["range"]:
            what += " (" + ", ".join(x for x in (r["range"], unit) if x) + ")"
        if r["applies"] != "all":
            what += f"; {r['applies']} only"
        if r["option"]:
            what += f"; `{r['option']}`"
        rows.append({"key": key, "default": _toml(default), "what": what})
    return rows


def _shape_keys(shape: str) -> str:
    """The keys a ``[reference]`` table of ``shape`` takes besides ``shape`` and ``yaw_deg``,
    with their defaults: the reader's rule (``config_file._reference``)."""
    from quadmpc.sim.run import config_file as cf

    if shape in cf._POINTS_KEY:
        return f"{cf._POINTS_KEY[shape]} = [{{ t, position }}, ...]"
    if shape == "file":
        return ", ".join(sorted(cf._FILE_KEYS))
    keys = []
    for f in dataclasses.fields(cf._SHAPES[shape]):
        if f.name == "kind":
            continue
        default = "" if f.default is dataclasses.MISSING else f" = {_toml(f.default)}"
        keys.append(f"{f.name}{default}")
    return ", ".join(keys)


def _fields_table(cls: Any) -> list[dict[str, str]]:
    rows = []
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = ""
        rows.append({"key": f.name, "default": _toml(default)})
    return rows


def _toml(v: Any) -> str:
    if v is None or v == "":
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return str(v)


# ------------------------------------------------------------------ Markdown
def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ") if "\\|" not in text else text


def options_markdown() -> str:
    parts = []
    for command, rows in cli_options():
        parts.append(f"### `{command}`\n")
        if not rows:
            parts.append("No options.\n")
            continue
        parts.append("| option | value | default | what |\n| --- | --- | --- | --- |")
        for r in rows:
            default = f"`{r['default']}`" if r["default"] else ""
            help = _cell(r["help"])
            parts.append(f"| `{r['option']}` | {r['value']} | {default} | {help} |")
        parts.append("")
    return "\n".join(parts)


def scenario_keys_markdown() -> str:
    parts = []
    for name, rows in scenario_keys():
        parts.append(f"### {name}\n")
        if any("keys" in r for r in rows):
            parts.append("| shape | its keys (and `yaw_deg`), with their defaults |\n| --- | --- |")
            for r in rows:
                parts.append(f"| `{r['key']}` | `{_cell(r['keys'])}` |")
            parts.append("")
            continue
        what = any("what" in r for r in rows)
        head = "| key | default | what |\n| --- | --- | --- |"
        parts.append(head if what else "| key | default |\n| --- | --- |")
        for r in rows:
            default = f"`{r['default']}`" if r["default"] else ""
            tail = f" {_cell(r.get('what', ''))} |" if what else ""
            parts.append(f"| `{r['key']}` | {default} |{tail}")
        parts.append("")
    return "\n".join(parts)


def on_page_markdown(markdown: str, **kwargs: Any) -> str:
    """Replace the markers of a page by the generated tables."""
    if OPTIONS in markdown:
        markdown = markdown.replace(OPTIONS, options_markdown())
    if SCENARIO_KEYS in markdown:
        markdown = markdown.replace(SCENARIO_KEYS, scenario_keys_markdown())
    return markdown
