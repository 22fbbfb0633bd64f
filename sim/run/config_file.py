"""User scenarios in TOML: read them strictly, and write a run's fully resolved configuration.

The file (every key optional unless said; an unknown key or a bad value is an error naming it)::

    name = "my-run"                 # run/folder name (default: the file's stem)
    base = "spiral"                 # start from a paper scenario (pulse, spiral, ...)
    duration = 30.0                 # [s]
    initial_position = [0, 0, 1]    # [m], at rest, level
    settle_time = 5.0               # [s], for the "settled" error metrics

    [reference]                     # required unless `base` is given
    shape = "helix"                 # pulse | helix | steps | waypoints | minsnap | lissajous | file
    radius = 2.0                    # shape parameters (see sim.scenarios)
                                    # (file: path = "flight.csv", from this file's folder)
    yaw_deg = 30                    # heading: one number, or one per step / waypoint
                                    # (without `shape`, the table extends the base's reference)

    [[disturbance]]                 # any number; forces add up where they overlap
    t_start = 30.0
    t_end = 40.0                    # optional, default: to the end
    force = [0, 0, 4]               # [N], world frame

    [mpc]                           # any MPCConfig field; angles in degrees here
    N = 70
    phi_max_deg = 12

    [run]                           # mode, preview, solver, controller, inner, inner_dt,
                                    # physics_dt, rotor_lag_tau; for px4: px4_rate_hz (50),
                                    # px4_feedforward (default: as preview)
    mode = "full"

    [controller]                    # keyword arguments of the controller's factory
    kp = [6.5, 6.5, 15]             # (run.controller = "mpc" | "px4" | "se3" |
                                    #  "pkg.module:factory" | "file.py:factory", a file path
                                    #  relative to this file)

    [inner]                         # keyword arguments of the inner loop's factory
                                    # (run.inner = "mrp-pd" | "betaflight" |
                                    #  "pkg.module:factory" | "file.py:factory"; full mode)

    [attitude]                      # wn [rad/s], zeta, gyro_compensation
    wn = [25, 25, 10]

``config.toml`` in every run folder is written in this format, so ``quadmpc run --config`` on
it reruns the same run.
"""

from __future__ import annotations

import functools
import math
import re
import tomllib
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import tomli_w

from quadmpc.attitude.control import AttitudeGains
from quadmpc.errors import ConfigError
from quadmpc.mpc.config import G_RANGE, MASS_RANGE, MPCConfig
from quadmpc.settings import Setting, declared, reworded, toml_key
from quadmpc.sim.conditions.aero import AeroConfig
from quadmpc.sim.conditions.bundle import Conditions
from quadmpc.sim.conditions.estimator import KalmanConfig
from quadmpc.sim.conditions.sensors import SensorConfig
from quadmpc.sim.conditions.vehicle import VehicleConfig
from quadmpc.sim.conditions.wind import Gust, WindConfig
from quadmpc.sim.control.loader import resolve_spec
from quadmpc.sim.inner import loader as inner_loader
from quadmpc.sim.run import scenarios
from quadmpc.sim.run.model import nominal_params
from quadmpc.sim.run.paths import resolve_path
from quadmpc.sim.run.scenarios import (
    FileTrajectory,
    ForceStep,
    Heading,
    Helix,
    Lissajous,
    MinSnap,
    Pulse,
    Scenario,
    Steps,
    Waypoints,
)
from quadmpc.sim.run.settings import RunSettings
from quadmpc.sim.sky import builtin as sky_builtin
from quadmpc.sim.sky.world import TOP_KEYS as SKY_TOP_KEYS
from quadmpc.sim.sky.world import parse_world
from quadmpc.validate import finite_number

_TOP = {"name", "base", "duration", "initial_position", "settle_time", "description"}
_SECTIONS = (
    {"reference", "disturbance", "mpc", "run", "attitude", "controller", "inner"}
    | {
        "vehicle",
        "wind",
        "aero",
        "sensors",
        "estimator",
    }
    | set(SKY_TOP_KEYS)
)
_ESTIMATORS = ("none", "kalman")
_SHAPES = {
    "pulse": Pulse,
    "helix": Helix,
    "steps": Steps,
    "waypoints": Waypoints,
    "minsnap": MinSnap,
    "lissajous": Lissajous,
    "file": FileTrajectory,
}
_POINTS_KEY = {"steps": "steps", "waypoints": "waypoints", "minsnap": "waypoints"}
"""The key of the timed-point list of the shapes that have one."""
_FILE_KEYS = {"path", "smoothing_m"}


# mass and g come from the MJCF, preview from [run]; the tilt limit is given in degrees
# mass and g are the MPC's own model (default: the MJCF's nominal values), preview from [run];
# the tilt limit is given in degrees
SOURCE = "config"
"""The field of an error about the scenario file itself (it cannot be read): ``--config`` on
the command line, ``scenario`` from Python."""


def _keys(owner: type) -> dict[str, Setting]:
    """The keys of an owner's TOML table (:func:`quadmpc.settings.toml_key`) -> setting."""
    return {toml_key(s): s for s in declared(owner) if toml_key(s) is not None}  # type: ignore[misc]


_MPC_KEYS = _keys(MPCConfig)  # mpc.phi_max_deg in degrees; preview comes from [run]
_RUN_KEYS = _keys(RunSettings)  # px4_rate_hz, px4_feedforward: controller px4 only
_ATT_KEYS = _keys(AttitudeGains)  # wn, zeta, gyro_compensation
_WIND_KEYS = _keys(WindConfig)  # gust: the [[wind.gust]] tables, WindConfig's gusts
_GUST_KEYS = tuple(_keys(Gust))  # t_start, duration, amplitude: each required (no default)


def _unknown(where: str, got: dict[str, Any], allowed: set[str]) -> None:
    extra = sorted(set(got) - allowed)
    if extra:
        raise ConfigError(
            f"{where}: unknown key {extra[0]!r}; allowed keys: {', '.join(sorted(allowed))}"
        )


def _reference(d: dict[str, Any], folder: Path | None = None) -> Any:
    """The reference of a ``[reference]`` table; ``folder`` resolves a relative ``path``."""
    shape = d.get("shape")
    if "shape" not in d:
        raise ConfigError(
            f"reference.shape is needed (one of {', '.join(sorted(_SHAPES))}): without a base "
            "scenario there is no reference to extend"
        )
    if not isinstance(shape, str) or shape not in _SHAPES:
        raise ConfigError(
            f"reference.shape must be one of {', '.join(sorted(_SHAPES))}, got {shape!r}"
        )
    args = {k: v for k, v in d.items() if k not in ("shape", "yaw_deg")}
    if shape in _POINTS_KEY:
        key = _POINTS_KEY[shape]
        _unknown(f"[reference] ({shape})", args, {key})
        pts = args.get(key)
        if not isinstance(pts, list):
            raise ConfigError(f"reference.{key} must be a list of {{t, position}} tables")
        items = []
        for i, p in enumerate(pts):
            if not isinstance(p, dict):
                raise ConfigError(f"reference.{key}[{i}] must be a table {{t, position}}")
            _unknown(f"reference.{key}[{i}]", p, {"t", "position"})
            if "t" not in p or "position" not in p:
                raise ConfigError(f"reference.{key}[{i}] needs both t and position")
            items.append((p["t"], p["position"]))
        return {"steps": Steps, "waypoints": Waypoints, "minsnap": MinSnap}[shape](tuple(items))
    if shape == "file":
        _unknown("[reference] (file)", args, _FILE_KEYS)
        if "path" not in args:
            raise ConfigError(
                'reference.path is needed with shape = "file" (a CSV or Parquet file)'
            )
        p = args["path"]
        if not isinstance(p, str) or not p:
            raise ConfigError(f"reference.path must be a file path (a string), got {p!r}")
        return FileTrajectory(
            str(resolve_path("reference.path", p, folder)), args.get("smoothing_m", 0.0)
        )
    cls = _SHAPES[shape]
    allowed = {f.name for f in fields(cls)} - {"kind"}
    _unknown(f"[reference] ({shape})", args, allowed)
    try:
        return cls(**args)
    except TypeError as exc:
        raise ConfigError(f"[reference] ({shape}): {exc}") from None


def resolve_paths(d: dict[str, Any], folder: Path) -> dict[str, Any]:
    """A scenario table with its file paths (``[reference] path``, ``[vehicle] model``) made
    absolute from ``folder`` when relative; other tables are returned as they are (not copied).

    For readers that hold a scenario table apart from its file (a study's ``scenario = FILE``):
    the file's relative paths are relative to the file, as :func:`load` takes them.
    """
    d = _vehicle_path(d, folder)
    ref = d.get("reference")
    if not isinstance(ref, dict) or not isinstance(ref.get("path"), str):
        return d
    path = resolve_path("reference.path", ref["path"], folder)
    return {**d, "reference": {**ref, "path": str(path)}}


def named_files(d: dict[str, Any]) -> list[Path]:
    """The data files a scenario table names, the paths :func:`resolve_paths` resolves: its
    ``[reference] path`` (a flight file) and a ``[vehicle] model`` that is an MJCF file
    (``FILE.xml``; a built-in name is none). As given (relative ones: from the working
    folder); whether they exist is not checked."""
    out: list[Path] = []
    ref, v = d.get("reference"), d.get("vehicle")
    if isinstance(ref, dict) and isinstance(ref.get("path"), str) and ref["path"]:
        out.append(Path(ref["path"]).expanduser())
    if isinstance(v, dict) and isinstance(v.get("model"), str):
        if v["model"].lower().endswith(".xml"):
            out.append(Path(v["model"]).expanduser())
    return out


def _vehicle_path(d: dict[str, Any], folder: Path | None) -> dict[str, Any]:
    """``[vehicle] model``, when a relative ``.xml`` path, taken from ``folder`` (the scenario
    file's, as ``[reference] path``); a built-in name is left as it is."""
    v = d.get("vehicle")
    if not isinstance(v, dict) or not isinstance(v.get("model"), str):
        return d
    model = v["model"]
    if not model.lower().endswith(".xml"):
        return d
    return {**d, "vehicle": {**v, "model": str(resolve_path("vehicle.model", model, folder))}}


def load(path: Path) -> tuple[Scenario, dict[str, Any]]:
    """Read a scenario file.

    Returns
    -------
    scenario, run_overrides
        ``run_overrides`` are the keys of ``[run]`` (and ``gains`` from ``[attitude]``) given in
        the file, to merge with the command line and pass to :func:`make_settings`.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(
            f": cannot read {path}: {exc.strerror}", field=SOURCE, name="--config"
        ) from None
    except UnicodeDecodeError:
        raise ConfigError(
            f": {path} is not UTF-8 text (TOML files are UTF-8)", field=SOURCE, name="--config"
        ) from None
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    return from_dict(d, str(path), Path(path).stem, Path(path).parent)


@functools.cache
def _paper_scenario(name: str) -> Scenario:
    """``scenarios.get(name)``, built once: a Scenario is frozen (tuples and frozen dataclasses
    all the way down), so every table that names the same base starts from the same instance
    (a study reads one table per run; building the pulse took about half of that, issue 9)."""
    return scenarios.get(name)


def from_dict(
    d: dict[str, Any], source: str, stem: str, folder: Path | str | None = None
) -> tuple[Scenario, dict[str, Any]]:
    """A scenario from a parsed TOML table (what :func:`load` reads from a file).

    ``source`` names the table in error messages (a file path); ``stem`` is the default run
    name. ``folder`` is what relative file paths in the table are taken against (a controller,
    ``run.controller = "my.py:make"``; a flight file, ``[reference] path``); None: the folder of
    the file ``source`` names, else the working folder. Studies call this with the base table
    plus the factor values of one run, and their study file's folder.
    """
    path = source
    d = sky_builtin.expand(d)  # base = "corridor": the built-in sky scenario's table under d's
    _unknown(str(path), d, _TOP | _SECTIONS)
    base_name = d.get("base")
    if base_name is not None:
        if not isinstance(base_name, str) or base_name not in scenarios.SCENARIOS:
            names = (*scenarios.SCENARIOS, *sky_builtin.SKY_SCENARIOS)
            raise ConfigError(f"base must be one of {', '.join(names)}, got {base_name!r}")
        sc = _paper_scenario(base_name)
    else:
        if "reference" not in d:
            raise ConfigError(f"{path}: give a [reference] table or a base scenario")
        sc = Scenario(name="user", duration=10.0, r0=(0.0, 0.0, 0.0), reference=Pulse())
    changes: dict[str, Any] = {}
    ref_table = d.get("reference")
    if ref_table is not None:
        if not isinstance(ref_table, dict):
            raise ConfigError("[reference] must be a table")
        # without `shape` the table extends the base scenario's reference (its keys override
        # the base's, e.g. a heading on the paper's pulse); with `shape` it replaces it
        extends = "shape" not in ref_table and base_name is not None
        if extends:
            ref_table = {"shape": sc.reference.kind, **sc.reference.params(), **ref_table}
        changes["reference"] = _reference(
            ref_table, Path(folder) if folder is not None else _base_dir(source)
        )
    if "duration" in d:
        changes["duration"] = finite_number("duration", d["duration"])
    if "initial_position" in d:
        changes["r0"] = scenarios._vec3("initial_position", d["initial_position"])
    if "settle_time" in d:
        changes["settle_time"] = finite_number("settle_time", d["settle_time"])
    if "description" in d:
        changes["description"] = str(d["description"])
    if "disturbance" in d:
        dist = d["disturbance"]
        if not isinstance(dist, list):
            raise ConfigError("disturbance must be an array of tables [[disturbance]]")
        steps = []
        for i, item in enumerate(dist):
            if not isinstance(item, dict):
                raise ConfigError(f"disturbance[{i}] must be a table")
            _unknown(f"[[disturbance]] {i}", item, {"t_start", "t_end", "force"})
            if "t_start" not in item or "force" not in item:
                raise ConfigError(f"disturbance[{i}] needs t_start and force")
            f = item["force"]
            if not isinstance(f, list) or len(f) != 3:
                raise ConfigError(f"disturbance[{i}].force must be 3 numbers [N], got {f!r}")
            steps.append(
                ForceStep(
                    finite_number(f"disturbance[{i}].t_start", item["t_start"]),
                    tuple(finite_number(f"disturbance[{i}].force", v) for v in f),  # type: ignore[arg-type]
                    finite_number(f"disturbance[{i}].t_end", item.get("t_end", math.inf))
                    if "t_end" in item
                    else math.inf,
                )
            )
        changes["disturbances"] = tuple(steps)
    if ref_table is not None and "yaw_deg" in ref_table:
        changes["heading"] = _heading(ref_table["yaw_deg"], changes["reference"])
    elif ref_table is not None and not extends:
        # a new reference drops the base's heading; a file's yaw_deg column is its heading
        ref = changes["reference"]
        changes["heading"] = ref.heading() if isinstance(ref, FileTrajectory) else None
    d = _vehicle_path(d, Path(folder) if folder is not None else _base_dir(source))
    changes["conditions"] = _conditions(d, sc.conditions)
    if "mpc" in d:
        m = d["mpc"]
        if not isinstance(m, dict):
            raise ConfigError("[mpc] must be a table")
        _unknown("[mpc]", m, set(_MPC_KEYS))
        mc = dict(m)
        if "f_min" in mc or "f_max" in mc:
            changes["mpc_limits_given"] = True
        for k in ("mass", "g"):  # the MPC's own model of the vehicle (Scenario.mpc_mass, mpc_g)
            if k in mc:
                v = finite_number(f"mpc.{k}", mc.pop(k))
                lo, hi = MASS_RANGE if k == "mass" else G_RANGE
                if not lo <= v <= hi:
                    unit = "kg" if k == "mass" else "m/s^2"
                    raise ConfigError(f"mpc.{k} must be in [{lo:g}, {hi:g}] {unit}, got {v}")
                changes[f"mpc_{k}"] = mc[k] = v
        if "phi_max_deg" in mc:
            mc["phi_max"] = math.radians(finite_number("mpc.phi_max_deg", mc.pop("phi_max_deg")))
        for k in ("mu", "rho"):
            if k in mc and isinstance(mc[k], list):
                mc[k] = tuple(mc[k])
        model = changes["conditions"].vehicle.model
        if model is not None and "mass" not in mc:
            # the file's limits are checked against the vehicle it names, not the paper's 1 kg

            vp = nominal_params(model=model)
            mc.setdefault("mass", vp.mass)
            mc.setdefault("g", vp.gravity)
        try:
            changes["mpc"] = replace(sc.mpc, **mc)
        except ConfigError as exc:  # MPCConfig names its field; the file's key is mpc.<key>
            raise reworded(exc, declared(MPCConfig), "file") from None
    ref_dir = Path(folder) if folder is not None else _base_dir(source)
    world = parse_world(d, lambda t, where: _reference(t, ref_dir), ref_dir)
    if world is not None:  # obstacles, gates or [[vehicles]]: a run in the shared sky
        changes["world"] = world
    # the file's stem, made a valid folder name, unless the file names the run
    name = d["name"] if "name" in d else re.sub(r"[^A-Za-z0-9._-]", "-", stem)
    if not isinstance(name, str):
        raise ConfigError(f"name must be a string, got {name!r}")
    changes["name"] = name
    try:
        sc = replace(sc, **changes)
    except TypeError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    overrides: dict[str, Any] = {}
    if "run" in d:
        if not isinstance(d["run"], dict):
            raise ConfigError("[run] must be a table")
        _unknown("[run]", d["run"], set(_RUN_KEYS))
        overrides.update(d["run"])
        if "controller" in overrides:
            # a file path in the spec is relative to the scenario file
            where = _base_dir(source) if folder is None else Path(folder)
            overrides["controller"] = resolve_spec(overrides["controller"], where)
        if "inner" in overrides:  # the same for the inner loop's
            where = _base_dir(source) if folder is None else Path(folder)
            overrides["inner"] = inner_loader.resolve_spec(overrides["inner"], where)
    if "inner" in d:
        t = d["inner"]
        if not isinstance(t, dict):
            raise ConfigError("[inner] must be a table (the inner loop factory's arguments)")
        overrides["inner_options"] = tuple(sorted((k, _frozen(v)) for k, v in t.items()))
    if "controller" in d:
        c = d["controller"]
        if not isinstance(c, dict):
            raise ConfigError("[controller] must be a table (the controller factory's arguments)")
        overrides["controller_options"] = tuple(sorted((k, _frozen(v)) for k, v in c.items()))
    if "attitude" in d:
        a = d["attitude"]
        if not isinstance(a, dict):
            raise ConfigError("[attitude] must be a table")
        _unknown("[attitude]", a, set(_ATT_KEYS))
        ga = {_ATT_KEYS[k].name: (tuple(v) if isinstance(v, list) else v) for k, v in a.items()}
        try:
            overrides["gains"] = AttitudeGains(**ga)
        except ConfigError as exc:  # AttitudeGains names its field; the file's key attitude.<key>
            raise reworded(exc, declared(AttitudeGains), "file") from None
    try:  # validate [run] and [attitude] now, naming a [run] key as the file does (run.mode)
        make_settings(overrides)
    except ConfigError as exc:
        raise reworded(exc, declared(RunSettings), "file") from None
    return sc, overrides


def _base_dir(source: str) -> Path:
    """The folder relative paths in a scenario are taken against: the file's, else the working
    folder (a table that did not come from a file)."""
    p = Path(source)
    return p.parent if p.is_file() else Path.cwd()


def _frozen(v: Any) -> Any:
    """A TOML value made hashable (lists -> tuples, tables -> sorted item tuples stay dicts)."""
    if isinstance(v, list):
        return tuple(_frozen(x) for x in v)
    return v


def _table(d: dict[str, Any], name: str, allowed: set[str]) -> dict[str, Any]:
    t = d[name]
    if not isinstance(t, dict):
        raise ConfigError(f"[{name}] must be a table")
    _unknown(f"[{name}]", t, allowed)
    return {k: (tuple(v) if isinstance(v, list) else v) for k, v in t.items()}


def _fields(cls: Any) -> set[str]:
    return {f.name for f in fields(cls)}


def _build(cls: Any, name: str, kw: dict[str, Any]) -> Any:
    try:
        return cls(**kw)
    except TypeError as exc:
        raise ConfigError(f"[{name}]: {exc}") from None


def _conditions(d: dict[str, Any], base: Conditions) -> Conditions:
    """[vehicle], [wind] (with [[wind.gust]]), [aero], [sensors], [estimator] -> Conditions.

    A table given replaces the base scenario's value of that condition as a whole.
    """
    changes: dict[str, Any] = {}
    if "vehicle" in d:
        changes["vehicle"] = _build(
            VehicleConfig, "vehicle", _table(d, "vehicle", _fields(VehicleConfig))
        )
    if "wind" in d:
        w = _table(d, "wind", set(_WIND_KEYS))
        w = {_WIND_KEYS[k].name: v for k, v in w.items()}  # the file's gust is the field gusts
        gusts = w.pop("gusts", ())
        if isinstance(gusts, dict) or not isinstance(gusts, tuple):
            raise ConfigError("wind.gust must be an array of tables [[wind.gust]]")
        for i, g in enumerate(gusts):
            missing = [k for k in _GUST_KEYS if isinstance(g, dict) and k not in g]
            if missing:
                raise ConfigError(
                    f"wind.gust[{i}] needs {', '.join(_GUST_KEYS[:-1])} and {_GUST_KEYS[-1]}; "
                    f"missing: {', '.join(missing)}"
                )
        w["gusts"] = tuple(
            {k: (tuple(v) if isinstance(v, list) else v) for k, v in g.items()}
            if isinstance(g, dict)
            else g
            for g in gusts
        )
        try:
            changes["wind"] = _build(WindConfig, "wind", w)
        except ConfigError as exc:  # named as the file names it: wind.gust[0]: wind.gust.<key>
            raise reworded(exc, declared(WindConfig, Gust), "file") from None
    if "aero" in d:
        changes["aero"] = _build(AeroConfig, "aero", _table(d, "aero", _fields(AeroConfig)))
    if "sensors" in d:
        changes["sensors"] = _build(
            SensorConfig, "sensors", _table(d, "sensors", _fields(SensorConfig))
        )
    if "estimator" in d:
        e = _table(d, "estimator", (_fields(KalmanConfig) - {"enabled"}) | {"kind"})
        kind = e.pop("kind", "none")
        if kind not in _ESTIMATORS:
            raise ConfigError(
                f"estimator.kind must be one of {', '.join(map(repr, _ESTIMATORS))}, got {kind!r}"
            )
        changes["estimator"] = _build(KalmanConfig, "estimator", e | {"enabled": kind == "kalman"})
    return replace(base, **changes) if changes else base


def _heading(value: Any, reference: Any) -> Heading:
    """``[reference] yaw_deg``: one heading, or one per step (held) / waypoint (interpolated)."""
    if isinstance(reference, FileTrajectory) and reference.has_yaw:
        raise ConfigError(
            f"reference.yaw_deg: the file {reference.path} has a yaw_deg column (the heading); "
            "give one or the other"
        )
    if isinstance(value, list):
        if isinstance(reference, Steps | Waypoints | MinSnap):
            points = reference.steps if isinstance(reference, Steps) else reference.points
            return Heading(
                tuple(value),
                tuple(t for t, _ in points),
                interpolate=not isinstance(reference, Steps),
            )
        raise ConfigError(
            "reference.yaw_deg: a list needs a steps, waypoints or minsnap reference (one value "
            f"per point); the {reference.kind} reference takes one number"
        )
    return Heading((value,))


def make_settings(overrides: dict[str, Any]) -> RunSettings:
    """RunSettings from [run]/[attitude] keys (validated by RunSettings)."""
    try:
        return RunSettings(**overrides)
    except TypeError as exc:
        raise ConfigError(f"[run]: {exc}") from None


# ------------------------------------------------------------------ writing
def _plain(value: Any) -> Any:
    """A config value as TOML data: tuples become lists, dataclasses tables, None is dropped."""
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if hasattr(value, "__dataclass_fields__"):
        return {
            f.name: _plain(getattr(value, f.name))
            for f in fields(value)
            if getattr(value, f.name) is not None
        }
    return value


def _condition_tables(c: Conditions) -> dict[str, Any]:
    """The tables of the conditions that are on (none at all for a nominal run)."""
    out: dict[str, Any] = {}
    if c.vehicle.enabled or c.vehicle.model is not None:
        out["vehicle"] = _plain(c.vehicle)
    if c.wind.enabled:
        w = _plain(c.wind)  # by the file's keys (the gusts as [[wind.gust]], when any)
        out["wind"] = {k: w[st.name] for k, st in _WIND_KEYS.items() if w.get(st.name, []) != []}
    if c.aero is not None:
        out["aero"] = _plain(c.aero)
    if c.sensors.enabled:
        out["sensors"] = _plain(c.sensors)
    if c.estimator.enabled:
        e = _plain(c.estimator)
        e.pop("enabled")
        out["estimator"] = {"kind": "kalman", **e}
    return out


def degrees_exact(rad: float) -> float:
    """``rad`` in degrees, as the shortest decimal that reads back (through ``math.radians``,
    as ``[mpc] phi_max_deg`` is read) to the same float: ``math.degrees(math.radians(12))`` is
    12.000000000000002, whose radians is one ulp off, so a written config.toml would not rerun
    bit for bit."""
    d = math.degrees(rad)
    for digits in range(16):
        c = round(d, digits)
        if math.radians(c) == rad:
            return c
    for c in (math.nextafter(d, math.inf), math.nextafter(d, -math.inf)):
        if math.radians(c) == rad:
            return c
    return d


def as_table(
    sc: Scenario, settings: RunSettings, name: str, mpc_config: MPCConfig | None = None
) -> dict[str, Any]:
    """The fully resolved configuration of a run as a TOML table (what :func:`from_dict` reads).

    Every value is plain TOML data (str, bool, int, float, lists, tables); ``None`` values are
    left out (TOML has no null: an absent key means the default). ``mpc_config`` is the MPC's
    configuration as the run resolved it (its mass and g: the MJCF's unless the scenario gave
    its own); without it, ``[mpc] mass`` and ``g`` are written only when the scenario gives them.
    """
    cfg = sc.mpc
    mpc: dict[str, Any] = {}
    if mpc_config is not None:
        mpc["mass"], mpc["g"] = mpc_config.mass, mpc_config.g
    else:
        if sc.mpc_mass is not None:
            mpc["mass"] = sc.mpc_mass
        if sc.mpc_g is not None:
            mpc["g"] = sc.mpc_g
    for f in fields(MPCConfig):
        if f.name in ("mass", "g", "preview"):
            continue  # the MPC's model of the vehicle is above, preview is in [run]
        v = getattr(cfg, f.name)
        if f.name in ("f_min", "f_max") and mpc_config is not None:
            v = getattr(mpc_config, f.name)  # scaled to the vehicle (vehicle_limits)
        if f.name == "phi_max":
            mpc["phi_max_deg"] = degrees_exact(v)
        else:
            mpc[f.name] = list(v) if isinstance(v, tuple) else v
    run = {k: getattr(settings, k) for k in sorted(_RUN_KEYS) if getattr(settings, k) is not None}
    g = settings.gains
    table: dict[str, Any] = {
        "name": name,
        "description": sc.description,
        "duration": sc.duration,
        "initial_position": list(sc.r0),
        "settle_time": sc.settle_time,
        "reference": {"shape": sc.reference.kind, **sc.reference.params()},
    }
    ref = sc.reference
    from_file = isinstance(ref, FileTrajectory) and ref.has_yaw and sc.heading == ref.heading()
    if sc.heading is not None and not from_file:  # a file's heading is re-read from the file
        ys = list(sc.heading.yaw_deg)
        table["reference"]["yaw_deg"] = ys[0] if len(ys) == 1 else ys
    if sc.disturbances:
        table["disturbance"] = [
            {"t_start": d.t_start, "force": list(d.force)}
            | ({"t_end": d.t_end} if math.isfinite(d.t_end) else {})
            for d in sc.disturbances
        ]
    table |= _condition_tables(sc.conditions)
    table["mpc"] = mpc
    table["run"] = run
    if settings.controller_options:
        table["controller"] = {k: _plain(v) for k, v in settings.controller_options}
    if settings.inner_options:
        table["inner"] = {k: _plain(v) for k, v in settings.inner_options}
    table["attitude"] = {k: _plain(getattr(g, s.name)) for k, s in _ATT_KEYS.items()}
    if sc.world is not None:  # the shared sky's tables (world, obstacles, gates, vehicles, avoid)
        table |= sc.world.to_tables()
    return table


def dump(
    sc: Scenario, settings: RunSettings, name: str, mpc_config: MPCConfig | None = None
) -> str:
    """The fully resolved configuration of a run, in the format :func:`load` reads.

    Written by ``tomli-w`` (the TOML writer that pairs with the standard library's
    ``tomllib``): strings are escaped to the TOML spec, floats round-trip exactly.
    """
    head = "# quadmpc run configuration (fully resolved): quadmpc run --config <this file>\n"
    return head + tomli_w.dumps(as_table(sc, settings, name, mpc_config))
