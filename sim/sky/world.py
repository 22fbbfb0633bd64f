"""A world for the shared sky: obstacles, gates, a ground and the vehicles that fly in it.

Read from a scenario file's top-level keys (:func:`parse_world`):

- ``obstacles`` -- an array of tables ``{kind, position, size | radius, height, yaw_deg, name}``:
  ``kind = "box"`` with ``size`` = its three half-extents [m] (MuJoCo's box size);
  ``"cylinder"`` with ``radius`` and ``height`` (the full height) [m], or ``size = [radius,
  half_height]``; ``"sphere"`` with ``radius`` (or ``size = [radius]``). ``position`` is the
  centre [m], world frame; ``yaw_deg`` turns the obstacle about world z.
- ``gates`` -- an array of tables ``{position, yaw_deg, width, height, bar, name}``: a square frame
  of four bars (boxes of section ``bar`` x ``bar``) around a ``width`` x ``height`` opening
  centred at ``position``; the opening faces the gate's x axis (yawed by ``yaw_deg``).
- ``vehicles`` -- an array of tables ``{name, model, start, goal | reference}``: each vehicle's
  MJCF (a built-in name or a file), its start [m] (at rest, level) and either a ``goal`` held from
  t = 0 or a ``reference`` table (read as the scenario's own ``[reference]``).
- ``world`` -- ``{ground, field, swap}``: ``ground = true`` puts a plane at z = 0;
  ``field = {count, seed, low, high, radius = [lo, hi], height}`` adds ``count`` upright
  cylinders standing on z = 0, centres uniform in the box ``low``..``high`` (x, y) and radii
  uniform in ``radius``, drawn with ``numpy.random.default_rng(seed)`` and drawn again (at most
  :data:`FIELD_TRIES` times) until none overlaps a start or a goal; ``swap = {count, radius,
  altitude, model, speed}`` puts ``count`` vehicles on a circle, each flying to its antipode
  (a goal held from t = 0; with ``speed`` [m/s], a command moving along the diameter at that
  speed, then held).
- ``avoid`` -- :class:`~quadmpc.mpc.avoid.AvoidConfig`'s keys.

Without ``vehicles`` or ``world.swap`` the one vehicle is the scenario's own (its
``initial_position``, ``[reference]`` and ``[vehicle] model``).

Every refusal is one :class:`~quadmpc.errors.ConfigError` line naming the key's path
(``obstacles[2].radius must be in (0, 100] m, got -1``): unknown keys, sizes outside
(0, :data:`MAX_SIZE`] m, non-finite numbers, an obstacle that (grown by the vehicle's bounding
radius and the margin) overlaps a start or a goal, a vehicle that starts within the separation of
another, a start or a goal below the ground.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadmpc.errors import ConfigError
from quadmpc.mpc.avoid import AvoidConfig
from quadmpc.sim.run.scenarios import MAX_POSITION, Reference, Steps, Waypoints
from quadmpc.validate import finite_number

MAX_SIZE = 100.0
"""Largest size [m] of an obstacle, a gate or a field region's side (a radius, a half-extent, a
height): larger is a unit mistake, not a wall."""

MAX_VEHICLES = 64
"""Most vehicles in one world (each flies its own MPC at every sample)."""

MAX_OBSTACLES = 10_000
"""Most obstacles (and field cylinders) in one world."""

FIELD_TRIES = 100
"""Draws of a random field before it is refused for overlapping a start or a goal."""

KINDS = ("box", "cylinder", "sphere")
"""The obstacle kinds (their sizes: :class:`Obstacle`)."""

GROUND = "ground"
"""The name of the ground plane (a contact with it names this)."""

FIELD_DEFAULTS: dict[str, Any] = {"seed": 0, "radius": [0.2, 0.5], "height": 3.0}
"""``[world.field]``'s defaults (``count``, ``low`` and ``high`` must be given)."""
SWAP_DEFAULTS: dict[str, Any] = {"altitude": 1.5}
"""``[world.swap]``'s defaults (``count`` and ``radius`` must be given; ``model``: the
scenario's vehicle; ``speed``: none, the goal held)."""

_WORLD_KEYS = ("ground", "field", "swap")
_FIELD_KEYS = ("count", "seed", "low", "high", "radius", "height")
_SWAP_KEYS = ("count", "radius", "altitude", "model", "speed")
_OBSTACLE_KEYS = ("kind", "position", "size", "radius", "height", "yaw_deg", "name")
_GATE_KEYS = ("position", "yaw_deg", "width", "height", "bar", "name")
_VEHICLE_KEYS = ("name", "model", "start", "goal", "reference")
TOP_KEYS = ("world", "obstacles", "gates", "vehicles", "avoid")
"""The scenario file's top-level keys :func:`parse_world` reads."""


def _err(path: str, detail: str, value: Any = None) -> ConfigError:
    return ConfigError(detail, field=path, value=value)


def _size(path: str, v: object) -> float:
    x = finite_number(path, v, "m")
    if not 0.0 < x <= MAX_SIZE:
        raise _err(path, f"must be in (0, {MAX_SIZE:g}] m, got {v!r}", v)
    return x


def _vec(path: str, v: object, n: int = 3) -> tuple[float, ...]:
    if isinstance(v, str | bytes) or not isinstance(v, Sequence | np.ndarray) or len(v) != n:
        raise _err(path, f"must be {n} finite numbers [m], got {v!r}", v)
    out = tuple(finite_number(path, c, "m", index=f"[{i}]") for i, c in enumerate(v))
    if max(abs(c) for c in out) > MAX_POSITION:
        raise _err(path, f"must lie within +-{MAX_POSITION:g} m, got {list(out)}", v)
    return out


def _yaw(path: str, v: object) -> float:
    y = finite_number(path, v, "deg")
    if abs(y) > 360.0:
        raise _err(path, f"must be in [-360, 360] deg, got {v!r}", v)
    return y


def _name(path: str, v: object) -> str:
    if not isinstance(v, str) or not v or len(v) > 100 or not v.isprintable() or "/" in v:
        raise _err(path, f"must be a non-empty name without '/' (up to 100 characters), got {v!r}")
    return v


def _yaw_matrix(yaw_deg: float) -> tuple[float, ...]:
    """Rotation about world z, body to world, 9 floats row-major."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return (c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class Obstacle:
    """One obstacle: a box, an upright cylinder or a sphere.

    Attributes
    ----------
    kind : {"box", "cylinder", "sphere"}
    position : tuple of 3 floats
        Centre [m], world frame.
    size : tuple of floats
        Box: the three half-extents (x, y, z) [m]; cylinder: (radius, half_height) [m], axis
        along world z; sphere: (radius,) [m]. Each in (0, :data:`MAX_SIZE`].
    yaw_deg : float
        Turn about world z [deg] (a box's or a cylinder's; none for a sphere).
    name : str
        The obstacle's name (its MuJoCo geom's; a contact names it).
    """

    kind: str
    position: tuple[float, float, float]
    size: tuple[float, ...]
    yaw_deg: float = 0.0
    name: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise _err("kind", f"must be one of {', '.join(KINDS)}, got {self.kind!r}")
        object.__setattr__(self, "position", _vec("position", self.position))
        n = {"box": 3, "cylinder": 2, "sphere": 1}[self.kind]
        size = self.size
        if isinstance(size, str | bytes) or not isinstance(size, Sequence) or len(size) != n:
            raise _err("size", f"of a {self.kind} must be {n} numbers [m], got {size!r}")
        words = {"box": ("size",) * 3, "cylinder": ("radius", "height"), "sphere": ("radius",)}
        out = []
        for i, (w, v) in enumerate(zip(words[self.kind], size, strict=True)):
            path = f"size[{i}]" if self.kind == "box" else w
            if w == "height":  # a half height, refused as the full height the file gives
                out.append(_size(path, 2.0 * finite_number(path, v, "m")) / 2.0)
            else:
                out.append(_size(path, v))
        object.__setattr__(self, "size", tuple(out))
        object.__setattr__(self, "yaw_deg", _yaw("yaw_deg", self.yaw_deg))
        if self.name:
            _name("name", self.name)

    @property
    def rotation(self) -> tuple[float, ...]:
        """Body to world, 9 floats row-major (the yaw about world z)."""
        return _yaw_matrix(self.yaw_deg)

    def shape(self) -> Any:
        """The obstacle as a :mod:`quadmpc.mpc.obstacles` shape."""
        from quadmpc.mpc import obstacles as ob

        if self.kind == "box":
            return ob.Box(self.position, self.size, self.rotation)  # type: ignore[arg-type]
        if self.kind == "cylinder":
            return ob.Cylinder(self.position, self.size[0], self.size[1], self.rotation)
        return ob.Sphere(self.position, self.size[0])

    def reach(self) -> float:
        """The radius [m] of the ball about ``position`` that holds the obstacle."""
        if self.kind == "box":
            return math.sqrt(sum(h * h for h in self.size))
        if self.kind == "cylinder":
            return math.hypot(*self.size)
        return self.size[0]

    def distance(self, point: Sequence[float]) -> float:
        """Signed distance [m] from ``point`` (world frame) to the obstacle (< 0 inside); exact
        for all three kinds (pure numpy, no MuJoCo)."""
        d = np.asarray(point, dtype=float) - np.asarray(self.position)
        R = np.asarray(self.rotation).reshape(3, 3)
        p = R.T @ d  # body frame
        if self.kind == "sphere":
            return float(np.linalg.norm(p) - self.size[0])
        if self.kind == "box":
            q = np.abs(p) - np.asarray(self.size)
        else:
            q = np.array([math.hypot(p[0], p[1]) - self.size[0], abs(p[2]) - self.size[1]])
        return float(np.linalg.norm(np.maximum(q, 0.0)) + min(float(q.max()), 0.0))

    def table(self) -> dict[str, Any]:
        """The obstacle as a scenario file's table (:func:`parse_world` reads it back)."""
        out: dict[str, Any] = {"kind": self.kind, "position": list(self.position)}
        if self.kind == "box":
            out["size"] = list(self.size)
        else:
            out["radius"] = self.size[0]
            if self.kind == "cylinder":
                out["height"] = 2.0 * self.size[1]
        if self.yaw_deg:
            out["yaw_deg"] = self.yaw_deg
        out["name"] = self.name
        return out


@dataclass(frozen=True)
class Gate:
    """A square gate: four bars (boxes ``bar`` x ``bar`` in section) around a ``width`` x
    ``height`` opening [m] centred at ``position`` [m]; the opening faces the gate's x axis, the
    world x axis turned by ``yaw_deg`` about world z."""

    position: tuple[float, float, float]
    yaw_deg: float = 0.0
    width: float = 1.0
    height: float = 1.0
    bar: float = 0.1
    name: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _vec("position", self.position))
        object.__setattr__(self, "yaw_deg", _yaw("yaw_deg", self.yaw_deg))
        for k in ("width", "height", "bar"):
            object.__setattr__(self, k, _size(k, getattr(self, k)))
        if self.name:
            _name("name", self.name)

    def parts(self) -> tuple[Obstacle, ...]:
        """The four bars as boxes named ``<name>.top``, ``.bottom``, ``.left``, ``.right``."""
        w, h, b = self.width / 2.0, self.height / 2.0, self.bar / 2.0
        R = np.asarray(_yaw_matrix(self.yaw_deg)).reshape(3, 3)
        c = np.asarray(self.position)
        local = (
            ("top", (0.0, 0.0, h + b), (b, w + 2 * b, b)),
            ("bottom", (0.0, 0.0, -h - b), (b, w + 2 * b, b)),
            ("left", (0.0, w + b, 0.0), (b, b, h)),
            ("right", (0.0, -w - b, 0.0), (b, b, h)),
        )
        return tuple(
            Obstacle(
                "box",
                tuple((c + R @ np.asarray(p)).tolist()),  # type: ignore[arg-type]
                size,
                self.yaw_deg,
                f"{self.name}.{part}",
            )
            for part, p, size in local
        )

    def table(self) -> dict[str, Any]:
        """The gate as a scenario file's table."""
        return {
            "position": list(self.position),
            "yaw_deg": self.yaw_deg,
            "width": self.width,
            "height": self.height,
            "bar": self.bar,
            "name": self.name,
        }


@dataclass(frozen=True)
class SkyVehicle:
    """One vehicle of the world: ``name`` (its MuJoCo prefix; a contact names it), ``model``
    (a built-in vehicle or an MJCF file, :func:`~quadmpc.sim.run.vehicle_files.vehicle_files`),
    ``start`` [m] (at rest, level) and its command ``reference``."""

    name: str
    model: str
    start: tuple[float, float, float]
    reference: Reference

    def __post_init__(self) -> None:
        _name("name", self.name)
        if self.name == GROUND:
            raise _err("name", f"must not be {GROUND!r} (the ground's name)")
        object.__setattr__(self, "start", _vec("start", self.start))

    def goal(self, duration: float) -> np.ndarray:
        """Where the reference ends: r_d(duration) [m], shape (3,)."""
        return np.asarray(self.reference(np.array([float(duration)]))[0], dtype=float)


@dataclass(frozen=True)
class World:
    """Obstacles, gates, a ground and vehicles; ``avoid``: the MPC's position rows (on or off,
    margin, rows, penalty, separation)."""

    obstacles: tuple[Obstacle, ...] = ()
    gates: tuple[Gate, ...] = ()
    ground: bool = False
    vehicles: tuple[SkyVehicle, ...] = ()
    avoid: AvoidConfig = field(default_factory=AvoidConfig)

    def __post_init__(self) -> None:
        for k in ("obstacles", "gates", "vehicles"):
            object.__setattr__(self, k, tuple(getattr(self, k)))
        if len(self.vehicles) > MAX_VEHICLES:
            raise _err("vehicles", f"must be at most {MAX_VEHICLES}, got {len(self.vehicles)}")
        if len(self.obstacles) + 4 * len(self.gates) > MAX_OBSTACLES:
            raise _err("obstacles", f"must be at most {MAX_OBSTACLES} (gate bars included)")
        if not isinstance(self.ground, bool):
            raise _err("world.ground", f"must be true or false, got {self.ground!r}")
        seen: dict[str, str] = {GROUND: "the ground"}
        named = [(o.name, f"obstacles[{i}]") for i, o in enumerate(self.obstacles)]
        named += [(g.name, f"gates[{i}]") for i, g in enumerate(self.gates)]
        named += [(v.name, f"vehicles[{i}]") for i, v in enumerate(self.vehicles)]
        for name, path in named:
            if name in seen:
                raise _err(f"{path}.name", f"{name!r} is already the name of {seen[name]}")
            seen[name] = path

    def parts(self) -> tuple[Obstacle, ...]:
        """Every obstacle and every gate's bar, in that order (one MuJoCo geom each)."""
        return self.obstacles + tuple(p for g in self.gates for p in g.parts())

    def shapes(self) -> tuple[Any, ...]:
        """Every obstacle and gate bar as a :mod:`quadmpc.mpc.obstacles` shape (:meth:`parts`'s
        order)."""
        return tuple(o.shape() for o in self.parts())

    def label(self, name: str) -> str:
        """How a message names the thing called ``name``: ``obstacles[2] 'wall'``,
        ``gates[0] 'g0' (top)``, ``vehicle 'v1'``, ``the ground``."""
        if name == GROUND:
            return "the ground"
        for i, o in enumerate(self.obstacles):
            if o.name == name:
                return f"obstacles[{i}] {name!r}"
        for i, g in enumerate(self.gates):
            if name.startswith(f"{g.name}."):
                return f"gates[{i}] {g.name!r} ({name[len(g.name) + 1 :]})"
        return f"vehicle {name!r}"

    def check(
        self, vehicles: Sequence[SkyVehicle], radii: Sequence[float], duration: float
    ) -> None:
        """Refuse starts and goals the world cannot have (ConfigError, one line): a part that,
        grown by the vehicle's bounding radius plus ``avoid.margin_m``, overlaps a vehicle's
        start or goal; a vehicle starting within the separation of another (the
        ``avoid.separation_m``, or the two radii plus the margin); a start or a goal whose
        vehicle would reach below the ground."""
        where = _vehicle_paths(vehicles, self.vehicles)
        bad = _overlap(self.parts(), vehicles, radii, self.avoid.margin_m, duration)
        if bad is not None:
            j, what, o = bad
            label = self.label(self.parts()[o].name)
            raise _err(
                _point(where[j], what),
                f"lies within {label} grown by the vehicle's bounding radius "
                f"{radii[j]:.3g} m + margin {self.avoid.margin_m:g} m",
            )
        for j, v in enumerate(vehicles):
            if not self.ground:
                continue
            for what, p in (("start", v.start), ("goal", v.goal(duration))):
                if p[2] < radii[j]:
                    raise _err(
                        _point(where[j], what),
                        f"z = {p[2]:g} m is below the ground plus the vehicle's bounding "
                        f"radius ({radii[j]:.3g} m)",
                    )
        for a in range(len(vehicles)):
            for b in range(a):
                sep = self.avoid.separation(radii[a], radii[b])
                d = math.dist(vehicles[a].start, vehicles[b].start)
                if d < sep:
                    raise _err(
                        f"{where[a]}.start",
                        f"is {d:.3g} m from {where[b]}'s start, within the separation {sep:.3g} m",
                    )

    def to_tables(self) -> dict[str, Any]:
        """The world as a scenario file's top-level tables (a random field or a swap as the
        obstacles and vehicles they made); :func:`parse_world` reads it back."""
        out: dict[str, Any] = {}
        if self.ground:
            out["world"] = {"ground": True}
        if self.obstacles:
            out["obstacles"] = [o.table() for o in self.obstacles]
        if self.gates:
            out["gates"] = [g.table() for g in self.gates]
        if self.vehicles:
            out["vehicles"] = [_vehicle_table(v) for v in self.vehicles]
        out["avoid"] = {
            f.name: getattr(self.avoid, f.name)
            for f in dataclasses.fields(self.avoid)
            if getattr(self.avoid, f.name) is not None
        }
        return out


def _point(path: str, what: str) -> str:
    """The key a user wrote for a vehicle's start or goal: ``vehicles[i].start`` / ``.goal``;
    for the scenario's own vehicle ``initial_position`` and the ``reference`` (its end)."""
    if path != "initial_position":
        return f"{path}.{what}"
    return "initial_position" if what == "start" else "reference (its goal, the end)"


def _vehicle_paths(vehicles: Sequence[SkyVehicle], own: Sequence[SkyVehicle]) -> list[str]:
    if tuple(vehicles) == tuple(own):
        return [f"vehicles[{i}]" for i in range(len(vehicles))]
    return ["initial_position" if i == 0 else f"vehicles[{i}]" for i in range(len(vehicles))]


def _overlap(
    parts: Sequence[Obstacle],
    vehicles: Sequence[SkyVehicle],
    radii: Sequence[float],
    margin: float,
    duration: float,
) -> tuple[int, str, int] | None:
    """The first (vehicle, "start" | "goal", part) whose grown part holds the point."""
    for j, v in enumerate(vehicles):
        grow = radii[j] + margin
        for what, p in (("start", v.start), ("goal", v.goal(duration))):
            for o, part in enumerate(parts):
                if math.dist(p, part.position) > part.reach() + grow:
                    continue  # cheap reject
                if part.distance(p) < grow:
                    return j, what, o
    return None


def _vehicle_table(v: SkyVehicle) -> dict[str, Any]:
    out: dict[str, Any] = {"name": v.name, "model": v.model, "start": list(v.start)}
    ref = v.reference
    if isinstance(ref, Steps) and len(ref.steps) == 1 and ref.steps[0][0] == 0.0:
        out["goal"] = list(ref.steps[0][1])
    else:
        out["reference"] = {"kind": ref.kind, **ref.params()}
    return out


def held(goal: Sequence[float]) -> Steps:
    """A goal held from t = 0 (a :class:`~quadmpc.sim.run.scenarios.Steps` of one step)."""
    return Steps(((0.0, tuple(float(c) for c in goal)),))  # type: ignore[arg-type]


def _table(path: str, v: object, allowed: Iterable[str]) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise _err(path, f"must be a table, got {v!r}")
    allowed = tuple(allowed)
    for k in v:
        if k not in allowed:
            raise _err(f"{path}.{k}", f"is not a key of {path} (allowed: {', '.join(allowed)})")
    return v


def _tables(path: str, v: object) -> list[Any]:
    if not isinstance(v, list):
        raise _err(path, f"must be an array of tables ([[{path}]]), got {v!r}")
    return v


def _count(path: str, v: object, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral) or not lo <= v <= hi:
        raise _err(path, f"must be a whole number in [{lo}, {hi}], got {v!r}", v)
    return int(v)


def _prefixed(path: str, exc: ConfigError) -> ConfigError:
    """``exc`` (about a field of an entry) with the entry's path before its field."""
    if exc.field is None:
        return ConfigError(f"{path}: {exc}")
    return ConfigError(exc.detail, field=f"{path}.{exc.field}", index=exc.index, value=exc.value)


def _obstacle(path: str, t: object, default_name: str) -> Obstacle:
    t = _table(path, t, _OBSTACLE_KEYS)
    kind = t.get("kind")
    if kind not in KINDS:
        raise _err(f"{path}.kind", f"must be one of {', '.join(KINDS)}, got {kind!r}")
    if "position" not in t:
        raise _err(f"{path}.position", "is missing (the obstacle's centre [x, y, z] m)")
    given = {k for k in ("radius", "height") if k in t}
    if "size" in t and given:
        raise _err(f"{path}.size", f"and {', '.join(sorted(given))} are two sizes; give one")
    if kind == "box" and given:
        raise _err(f"{path}.{min(given)}", "applies to a cylinder or a sphere (a box has size)")
    if kind == "sphere" and "height" in t:
        raise _err(f"{path}.height", "applies to a cylinder (a sphere has radius)")
    if "size" in t:
        size = t["size"]
    elif kind == "box":
        raise _err(f"{path}.size", "is missing (the box's half-extents [x, y, z] m)")
    else:
        need = ("radius", "height") if kind == "cylinder" else ("radius",)
        for k in need:
            if k not in t:
                raise _err(f"{path}.{k}", f"is missing (a {kind} needs {' and '.join(need)})")
        size = [t["radius"]] if kind == "sphere" else [t["radius"], _half(path, t["height"])]
    try:
        return Obstacle(
            kind=kind,
            position=t["position"],
            size=size,
            yaw_deg=t.get("yaw_deg", 0.0),
            name=t.get("name", default_name),
        )
    except ConfigError as exc:
        raise _prefixed(path, exc) from None


def _half(path: str, h: object) -> float:
    return finite_number(f"{path}.height", h, "m") / 2.0


def _gate(path: str, t: object, default_name: str) -> Gate:
    t = _table(path, t, _GATE_KEYS)
    if "position" not in t:
        raise _err(f"{path}.position", "is missing (the opening's centre [x, y, z] m)")
    kw = {k: t[k] for k in _GATE_KEYS if k in t}
    kw.setdefault("name", default_name)
    try:
        return Gate(**kw)
    except ConfigError as exc:
        raise _prefixed(path, exc) from None


def _vehicle(
    path: str, t: object, make_reference: Callable[[dict, str], Reference], default_model: str
) -> SkyVehicle:
    t = _table(path, t, _VEHICLE_KEYS)
    for k in ("name", "start"):
        if k not in t:
            raise _err(f"{path}.{k}", "is missing")
    if ("goal" in t) == ("reference" in t):
        raise _err(path, "needs either goal ([x, y, z] m, held from t = 0) or a reference table")
    model = t.get("model", default_model)
    if not isinstance(model, str) or not model:
        raise _err(f"{path}.model", f"must be a vehicle name or an MJCF file, got {model!r}")
    if "goal" in t:
        ref: Reference = held(_vec(f"{path}.goal", t["goal"]))
    else:
        if not isinstance(t["reference"], dict):
            raise _err(f"{path}.reference", f"must be a table, got {t['reference']!r}")
        ref = make_reference(t["reference"], f"{path}.reference")
    try:
        return SkyVehicle(name=t["name"], model=model, start=t["start"], reference=ref)
    except ConfigError as exc:
        raise _prefixed(path, exc) from None


def _swap(t: object, default_model: str) -> tuple[SkyVehicle, ...]:
    """``count`` vehicles on a circle of ``radius`` at ``altitude``, each flying to its
    antipode: vehicle i at angle 2 pi i / count, its reference the straight line to the antipode
    at ``speed`` [m/s] when given, else the goal held from t = 0 (a step)."""
    t = _table("world.swap", t, _SWAP_KEYS)
    for k in ("count", "radius"):
        if k not in t:
            raise _err(f"world.swap.{k}", "is missing")
    n = _count("world.swap.count", t["count"], 2, MAX_VEHICLES)
    r = _size("world.swap.radius", t["radius"])
    alt = finite_number("world.swap.altitude", t.get("altitude", SWAP_DEFAULTS["altitude"]), "m")
    if abs(alt) > MAX_POSITION:
        raise _err("world.swap.altitude", f"must lie within +-{MAX_POSITION:g} m, got {alt}")
    model = t.get("model", default_model)
    if not isinstance(model, str) or not model:
        raise _err("world.swap.model", f"must be a vehicle name or an MJCF file, got {model!r}")
    speed = None
    if "speed" in t:
        speed = finite_number("world.swap.speed", t["speed"], "m/s")
        if not 0.0 < speed <= MAX_SIZE:
            raise _err("world.swap.speed", f"must be in (0, {MAX_SIZE:g}] m/s, got {t['speed']!r}")
    out = []
    for i in range(n):
        a = 2.0 * math.pi * i / n
        x, y = r * math.cos(a), r * math.sin(a)
        start, goal = (x, y, alt), (-x, -y, alt)
        ref: Reference = held(goal)
        if speed is not None:  # along the diameter at that speed, then held
            ref = Waypoints(((0.0, start), (2.0 * r / speed, goal)))
        out.append(SkyVehicle(f"v{i}", model, start, ref))
    return tuple(out)


def _field(
    t: object,
    vehicles: Sequence[SkyVehicle],
    radii: Sequence[float],
    margin: float,
    duration: float,
    fixed: Sequence[Obstacle],
) -> tuple[Obstacle, ...]:
    """The random field's cylinders (:mod:`module docs <quadmpc.sim.sky.world>`)."""
    t = _table("world.field", t, _FIELD_KEYS)
    for k in ("count", "low", "high"):
        if k not in t:
            raise _err(f"world.field.{k}", "is missing")
    n = _count("world.field.count", t["count"], 0, MAX_OBSTACLES)
    seed = _count("world.field.seed", t.get("seed", FIELD_DEFAULTS["seed"]), 0, 2**63 - 1)
    low = _vec("world.field.low", t["low"], 2)
    high = _vec("world.field.high", t["high"], 2)
    for i in range(2):
        if not low[i] < high[i] or high[i] - low[i] > 10 * MAX_SIZE:
            raise _err(
                f"world.field.high[{i}]",
                f"must exceed low[{i}] = {low[i]:g} m by at most {10 * MAX_SIZE:g} m, "
                f"got {high[i]:g}",
            )
    rr = t.get("radius", FIELD_DEFAULTS["radius"])
    if isinstance(rr, str | bytes) or not isinstance(rr, Sequence) or len(rr) != 2:
        raise _err("world.field.radius", f"must be [lo, hi] [m], got {rr!r}")
    r_lo, r_hi = (_size(f"world.field.radius[{i}]", v) for i, v in enumerate(rr))
    if r_hi < r_lo:
        raise _err("world.field.radius[1]", f"must be >= radius[0] = {r_lo:g} m, got {r_hi:g}")
    h = _size("world.field.height", t.get("height", FIELD_DEFAULTS["height"]))
    rng = np.random.default_rng(seed)
    start = len(fixed)
    for _ in range(FIELD_TRIES):
        xy = rng.uniform(low, high, size=(n, 2))
        rad = rng.uniform(r_lo, r_hi, size=n)
        cyl = tuple(
            Obstacle(
                "cylinder",
                (float(x), float(y), h / 2.0),
                (float(r), h / 2.0),
                0.0,
                f"obstacle{start + i}",
            )
            for i, ((x, y), r) in enumerate(zip(xy, rad, strict=True))
        )
        if _overlap(cyl, vehicles, radii, margin, duration) is None:
            return cyl
    raise _err(
        "world.field",
        f"no draw of {n} cylinders in {FIELD_TRIES} tries keeps clear of every start and goal "
        "(fewer or thinner cylinders, or a larger region)",
    )


def _avoid(t: object) -> AvoidConfig:
    names = [f.name for f in dataclasses.fields(AvoidConfig)]
    t = _table("avoid", t, names)
    try:
        return AvoidConfig(**t)
    except ConfigError as exc:
        if exc.field is not None and not str(exc).startswith("avoid."):
            raise exc.named(f"avoid.{exc.field}") from None
        raise
    except TypeError as exc:  # a wrong type the dataclass did not check
        raise _err("avoid", str(exc)) from None


def parse_world(
    doc: dict[str, Any],
    make_reference: Callable[[dict, str], Reference],
    base_dir: Path | None = None,
) -> World | None:
    """The world of a scenario file's document (the module's keys), or None when it has none.

    Parameters
    ----------
    doc
        The whole scenario file as a dict (its top-level keys :data:`TOP_KEYS` are read; the
        scenario's own ``initial_position``, ``[reference]``, ``duration`` and ``[vehicle]
        model`` stand for the one vehicle when there are no ``vehicles``).
    make_reference
        Reads a reference table (``(table, path) -> Reference``; the scenario file's own
        reader), for ``vehicles[i].reference``.
    base_dir
        The file's folder: a relative vehicle ``model`` file is taken from there.

    Raises
    ------
    ConfigError
        One line naming the key path and its allowed range.
    """
    if not any(k in doc for k in TOP_KEYS):
        return None
    from quadmpc.sim.sky.vehicle import bounding_radius  # MuJoCo, only for a world

    w = _table("world", doc.get("world", {}), _WORLD_KEYS)
    ground = w.get("ground", False)
    if not isinstance(ground, bool):
        raise _err("world.ground", f"must be true or false, got {ground!r}")
    avoid = _avoid(doc.get("avoid", {}))
    vdoc = doc.get("vehicle", {})
    default_model = vdoc.get("model", "quadrotor") if isinstance(vdoc, dict) else "quadrotor"
    default_model = _model_path(default_model, base_dir)
    duration = doc.get("duration", 10.0)
    duration = float(duration) if isinstance(duration, int | float) else 10.0
    if "vehicles" in doc and "swap" in w:
        raise _err("world.swap", "and vehicles are two fleets; give one")
    vehicles: tuple[SkyVehicle, ...] = ()
    if "vehicles" in doc:
        vlist = _tables("vehicles", doc["vehicles"])
        if not 1 <= len(vlist) <= MAX_VEHICLES:
            raise _err("vehicles", f"must hold 1 to {MAX_VEHICLES} vehicles, got {len(vlist)}")
        vehicles = tuple(
            _vehicle(f"vehicles[{i}]", t, make_reference, default_model)
            for i, t in enumerate(vlist)
        )
        vehicles = tuple(
            dataclasses.replace(v, model=_model_path(v.model, base_dir)) for v in vehicles
        )
    elif "swap" in w:
        vehicles = _swap(w["swap"], default_model)
    obstacles = tuple(
        _obstacle(f"obstacles[{i}]", t, f"obstacle{i}")
        for i, t in enumerate(_tables("obstacles", doc.get("obstacles", [])))
    )
    gates = tuple(
        _gate(f"gates[{i}]", t, f"gate{i}")
        for i, t in enumerate(_tables("gates", doc.get("gates", [])))
    )
    # the vehicles the checks see: the fleet, or the scenario's own one
    fleet = vehicles or _own_vehicle(doc, make_reference, default_model)
    radii = [bounding_radius(v.model) for v in fleet]
    if "field" in w:
        obstacles += _field(w["field"], fleet, radii, avoid.margin_m, duration, obstacles)
    try:
        world = World(obstacles, gates, ground, vehicles, avoid)
    except ConfigError:
        raise
    world.check(fleet, radii, duration)
    return world


def _model_path(model: str, base_dir: Path | None) -> str:
    """A relative MJCF file taken from the scenario file's folder; a built-in name as it is."""
    if base_dir is None or not isinstance(model, str) or not model.lower().endswith(".xml"):
        return model
    p = Path(model)
    return str(p if p.is_absolute() else base_dir / p)


def _own_vehicle(
    doc: dict[str, Any], make_reference: Callable[[dict, str], Reference], model: str
) -> tuple[SkyVehicle, ...]:
    """The scenario's own vehicle as its file gives it (start and reference; none when the file
    leaves them to its base scenario: they are checked again when the run starts)."""
    if "initial_position" not in doc or not isinstance(doc.get("reference"), dict):
        return ()
    ref = make_reference(doc["reference"], "reference")
    return (SkyVehicle("vehicle", model, doc["initial_position"], ref),)
