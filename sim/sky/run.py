"""Flying a world: every vehicle its own cascade, all stepped together in one MuJoCo model.

Each vehicle has what a one-vehicle full-mode run has (:mod:`quadmpc.sim.run.loop_full`'s
Python loop): its own MPC (:class:`quadmpc.mpc.controller.MPC`) at Ts, its own set-point
conversion (Sec. 3.4, :func:`quadmpc.attitude.setpoint.force_setpoint`, through the loop's
command checks) and its MRP PD inner loop and mixer (:func:`quadmpc.sim.run.parts.
inner_loop_for`) at the inner-loop rate, its logs and :class:`~quadmpc.sim.run.result.
RunResult` (:class:`quadmpc.sim.run.loop.Loop` over a plant that is a view of the shared model,
:class:`SkyPlant`). One ``mj_step`` advances every vehicle at the physics rate.

What each vehicle knows, and when
---------------------------------
All vehicles solve at the same samples t_k = k Ts. At sample k, vehicle i knows:

- its own state x_i(t_k) (the true state: a world runs without sensors);
- every obstacle and gate bar (the world is known, exactly, from t = 0);
- every other vehicle j's position p_j(t_k) and its plan made at sample k-1 (the predicted
  positions y_j(k|k-1) .. y_j(k+N-1|k-1)), shifted one step (the last row repeated) and moved
  by p_j(t_k) - y_j(k|k-1) so that it starts where the vehicle is. This is what a radio link
  at the MPC's rate would carry: each vehicle broadcasts its plan once per sample, after its
  solve, and the others use it at the next sample. Before the first plan (k = 0) a vehicle's
  plan is its position held.

Position rows of the QP (``avoid.enabled``; :mod:`quadmpc.mpc.obstacles`), on the prediction
steps 1 .. min(N, :data:`ROW_REACH` M): ``avoid.obstacle_rows`` tangent half-spaces of the
nearest obstacles (the ground among them, :data:`GROUND_BOX`) grown by the vehicle's bounding
radius + ``avoid.margin_m``, taken at the vehicle's own shifted plan; and
``avoid.neighbour_rows`` buffered Voronoi half-spaces (Zhou et al., RA-L 2017) between the own
shifted plan and each other's, turned by ``avoid.right_hand_deg`` about z, for the distance
``avoid.separation_m`` (None: the pair's two bounding radii + the margin). Both
vehicles of a pair build their rows from the same two plans and the same distance, so their two
half-spaces are one plane (opposite normals, the distance between them). The rows are soft (an
exact penalty on one slack per step, ``avoid.penalty``); the largest slack is logged. The rows
hold at the prediction samples; the vehicles fly them within their tracking error (millimetres
in the swaps here).

Contacts: after every physics step the model's contacts (``d.contact[:d.ncon]``) are looked
at; the first that touches a vehicle geom ends the run there (the arrays up to that step, as a
divergence does) with :attr:`SkyResult.collision`. Clearance (each vehicle's geoms against the
obstacles and the ground, ``mujoco.mj_geomDistance`` with ``distmax`` = :data:`DISTMAX`) is
taken at every MPC sample. Divergence is the plant's (:meth:`Plant.divergence`), per vehicle,
at every sample.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Generator
from typing import Any

import mujoco
import numpy as np

from quadmpc.errors import ConfigError
from quadmpc.mpc import obstacles as ob
from quadmpc.mpc.controller import MPC
from quadmpc.sim.conditions.vehicle import VehicleConfig
from quadmpc.sim.control.interface import ThrustCommand
from quadmpc.sim.inner import loader as inner_loader
from quadmpc.sim.run.loop import Loop
from quadmpc.sim.run.model import VehicleParams
from quadmpc.sim.run.parts import inner_loop_for
from quadmpc.sim.run.plant import Plant
from quadmpc.sim.run.result import Divergence, Observer, RunResult
from quadmpc.sim.run.scenarios import MAX_POSITION, Scenario
from quadmpc.sim.run.settings import RunSettings
from quadmpc.sim.run.validate import Plan, validate
from quadmpc.sim.run.vehicle_files import DEFAULT_VEHICLE
from quadmpc.sim.sky.mjcf import SkyModel, bounding_radius, build
from quadmpc.sim.sky.result import Contact, SkyResult
from quadmpc.sim.sky.world import SkyVehicle, World

DISTMAX = 5.0
"""Farthest clearance [m] measured (``mj_geomDistance``'s ``distmax``); beyond it the clearance
is this value."""

ROW_REACH = 2
"""The position rows constrain the prediction steps 1 .. min(N, ROW_REACH * M): the M moves
and as many steps again. Beyond, the plan is the last input held, whose positions drift away
quadratically; rows there can often be met only with slack, and a plan that carries that slack
to the neighbours (shared plans) pushes theirs away in turn (measured on the 8-vehicle swap:
with rows on all 40 steps slacks of 5-19 m and separations down to 0.4 m, with PIQP and DAQP
answering differently; with 20 of 40 steps slack below 0.2 m and the same 0.868 m from both)."""

GROUND_BOX = ob.Box((0.0, 0.0, -1.0), (2.0 * MAX_POSITION, 2.0 * MAX_POSITION, 1.0))
"""The ground (z <= 0) as an obstacle of the position rows: a slab whose top is the plane z = 0
over the whole +-1e6 m a run may reach (:data:`~quadmpc.sim.run.scenarios.MAX_POSITION`), so
that its row is the plane itself, z >= radius + margin."""

REFUSED = (
    "a run with obstacles or [[vehicles]] flies full mode with the mpc controller and the "
    "mrp-pd inner loop"
)


def check_sky(scenario: Scenario, settings: RunSettings) -> None:
    """Refuse what a world cannot fly (ConfigError naming the setting): another mode,
    controller or inner loop, and the conditions (wind, drag, sensors, estimator, a changed
    vehicle), disturbances and a heading command."""
    bad = []
    if settings.mode != "full":
        bad.append(f"mode = {settings.mode!r}")
    if settings.controller != "mpc":
        bad.append(f"controller = {settings.controller_label!r}")
    if settings.inner != inner_loader.DEFAULT:
        bad.append(f"inner = {settings.inner!r}")
    c = scenario.conditions
    if c.vehicle.enabled:
        bad.append("[vehicle] mass_kg/inertia_scale/com_offset_m/rotor_thrust_scale")
    if c.wind.enabled:
        bad.append("[wind]")
    if c.aero is not None and c.aero.enabled:
        bad.append("[aero]")
    if c.sensors.enabled:
        bad.append("[sensors]")
    if c.estimator.enabled:
        bad.append("[estimator]")
    if scenario.disturbances:
        bad.append("disturbances")
    if scenario.heading is not None:
        bad.append("reference.yaw_deg")
    if bad:
        raise ConfigError(f"{REFUSED}; this one has {', '.join(bad)}")


def fleet(scenario: Scenario) -> tuple[SkyVehicle, ...]:
    """The vehicles of a scenario's world: its own, or the scenario's one vehicle (named
    ``vehicle``: its start, reference and ``[vehicle] model``)."""
    world = scenario.world
    assert world is not None
    if world.vehicles:
        return world.vehicles
    model = scenario.conditions.vehicle.model or DEFAULT_VEHICLE
    return (SkyVehicle("vehicle", model, scenario.r0, scenario.reference),)


class SkyPlant(Plant):
    """One vehicle of the shared model, with :class:`Plant`'s named accessors (its indices into
    the shared ``qpos``/``qvel``/``ctrl``); ``params`` is the vehicle's nominal
    :class:`VehicleParams` (its own MJCF, what its controllers know)."""

    def __init__(self, sky: SkyModel, i: int, data: mujoco.MjData, params: VehicleParams) -> None:
        m = sky.model
        self.model, self.data, self.params = m, data, params
        body = sky.bodies[i]
        j = int(m.body_jntadr[body])
        self._q, self._v, self._body = int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j]), body
        prefix = f"{sky.names[i]}/"
        self._act = [
            a
            for a in range(m.nu)
            if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) or "").startswith(prefix)
        ]
        if len(self._act) != params.n_rotors:
            raise ConfigError(f"vehicle {sky.names[i]!r}: {len(self._act)} actuators in the world")
        self._flags = int(m.opt.disableflags)
        self.real = {
            "mass": float(m.body_mass[body]),
            "inertia": [float(x) for x in m.body_inertia[body]],
            "com_offset": [float(x) for x in m.body_ipos[body]],
            "rotor_thrust_scale": [1.0] * params.n_rotors,
        }
        self.qpos, self.qvel, self.ctrl = data.qpos, data.qvel, data.ctrl
        self.actuator_force = data.actuator_force
        self.xfrc = data.xfrc_applied[body]
        self._badqacc = data.warning[int(mujoco.mjtWarning.mjWARN_BADQACC)]

    def place(self, position: tuple[float, float, float]) -> None:
        """At rest, level, at ``position`` [m], rotors at hover (the shared data is not reset:
        :meth:`Plant.reset` would reset every vehicle)."""
        q, v = self._q, self._v
        self.qpos[q : q + 3] = position
        self.qpos[q + 3 : q + 7] = (1.0, 0.0, 0.0, 0.0)
        self.qvel[v : v + 6] = 0.0
        hover = self.params.hover_thrusts
        self.ctrl[self._act] = hover
        if self.model.na:
            for a, h in zip(self._act, hover, strict=True):
                adr = int(self.model.actuator_actadr[a])
                if adr >= 0:
                    self.data.act[adr] = h


class _Vehicle:
    """One vehicle's pieces: its scenario, plan, plant, loop, inner loop and MPC."""

    def __init__(
        self,
        scenario: Scenario,
        settings: RunSettings,
        plan: Plan,
        plant: SkyPlant,
        rows: int,
        penalty: float,
    ) -> None:
        self.sc, self.plan, self.plant = scenario, plan, plant
        self.cfg = plan.cfg
        self.loop = Loop(plant, scenario, plan.cfg, plan.K, plan.spm, settings)
        self.loop.schedule(plan.cpp)
        self.inner = inner_loop_for(plan.vehicle, settings.gains, (plan.cfg.f_min, plan.cfg.f_max))
        solver = settings.solver
        self.mpc = (
            MPC(
                plan.cfg,
                solver=solver,
                position_rows=rows,
                penalty=penalty,
                row_steps=min(plan.cfg.N, ROW_REACH * plan.cfg.M),
            )
            if rows
            else MPC(plan.cfg, solver=solver)
        )
        self.rows = rows
        self.preview = plan.cfg.preview
        self.plan_prev: np.ndarray | None = None  # y_pred of the last sample (N, 3)
        self.slack: list[float] = []

    def command(self, obs: Any, halfspaces: Any) -> ThrustCommand:
        """The MPC's step on the observation, with the position rows."""
        ref = obs.reference.position
        r = ref[1:] if self.preview else ref[0]
        t0 = time.perf_counter()
        res = (
            self.mpc.step(obs.state.x, r, halfspaces=halfspaces)
            if self.rows
            else (self.mpc.step(obs.state.x, r))
        )
        self.loop.last_wall = time.perf_counter() - t0
        self.slack.append(float(getattr(res, "slack", 0.0)))
        self.plan_prev = np.asarray(res.y_pred, dtype=float)
        return ThrustCommand(
            thrust=res.thrust,
            predicted_path=res.y_pred,
            status=res.status,
            ok=res.ok,
            solve_time=res.solve_time,
            iterations=res.iterations,
        )


def shared_plan(v: _Vehicle, N: int) -> np.ndarray:
    """What the others (and the vehicle itself) know of vehicle ``v``'s path at this sample:
    its last plan shifted one step (the last row repeated) and moved to start at its position
    now; its position held before the first plan. Shape (N, 3)."""
    p = v.plant.position()
    y = v.plan_prev
    if y is None:
        return np.tile(p, (N, 1))
    shifted = np.vstack([y[1:], y[-1:]])
    return shifted + (p - y[0])


def halfspaces(
    world: World,
    shapes: tuple[Any, ...],
    plans: list[np.ndarray],
    radii: np.ndarray,
    i: int,
    reach: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Vehicle ``i``'s position rows (the module's description): A (S, R_o + R_n, 3), b for
    the steps 1 .. S = ``reach`` (None: all N), the MPC's ``row_steps``. Each pair keeps its
    own distance (:meth:`~quadmpc.mpc.avoid.AvoidConfig.separation` of the two radii)."""
    a = world.avoid
    plans = [p[:reach] for p in plans] if reach is not None else plans
    own = plans[i]
    blocks_A, blocks_b = [], []
    if a.obstacle_rows:
        if shapes:
            A, b = ob.obstacle_halfspaces(shapes, own, radii[i] + a.margin_m, a.obstacle_rows)
        else:
            A = np.zeros((own.shape[0], a.obstacle_rows, 3))
            b = np.full((own.shape[0], a.obstacle_rows), ob.FREE)
        blocks_A.append(A)
        blocks_b.append(b)
    if a.neighbour_rows:
        others = [p for j, p in enumerate(plans) if j != i]
        if others:
            dist = [a.separation(radii[i], radii[j]) for j in range(len(plans)) if j != i]
            A, b = ob.separation_halfspaces(
                own,
                others,
                dist,
                a.neighbour_rows,
                scale=(1.0, 1.0, a.vertical_scale),
                right_hand_deg=a.right_hand_deg,
            )
        else:
            A = np.zeros((own.shape[0], a.neighbour_rows, 3))
            b = np.full((own.shape[0], a.neighbour_rows), ob.FREE)
        blocks_A.append(A)
        blocks_b.append(b)
    return np.concatenate(blocks_A, axis=1), np.concatenate(blocks_b, axis=1)


def clearance(m: mujoco.MjModel, d: mujoco.MjData, sky: SkyModel, i: int, radius: float) -> float:
    """Vehicle ``i``'s distance [m] to the nearest obstacle or the ground, geom to geom
    (``mj_geomDistance``, at most :data:`DISTMAX`); inf when the world has none."""
    if not sky.obstacle_geoms:
        return math.inf
    centre = d.xpos[sky.bodies[i]]
    best = DISTMAX
    ft = np.zeros(6)
    for g in sky.obstacle_geoms:
        if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE:
            # cheap reject: the ball about the vehicle vs the geom's bounding sphere
            gap = np.linalg.norm(d.geom_xpos[g] - centre) - m.geom_rbound[g] - radius
            if gap >= best:
                continue
        for vg in sky.vehicle_geoms[i]:
            dist = mujoco.mj_geomDistance(m, d, vg, g, best, ft)
            if dist < best:
                best = dist
    return float(best)


def _contact(d: mujoco.MjData, sky: SkyModel) -> tuple[int, str] | None:
    """The first contact that touches a vehicle geom: (vehicle index, what it touched)."""
    gv, owner = sky.geom_vehicle, sky.geom_owner
    for c in d.contact[: d.ncon]:
        g1, g2 = int(c.geom1), int(c.geom2)
        for a, b in ((g1, g2), (g2, g1)):
            if a in gv:
                return gv[a], owner[b]
    return None


def run_sky(
    scenario: Scenario,
    settings: RunSettings | None = None,
    seed: int = 0,
    observer: Observer | None = None,
) -> RunResult:
    """Fly ``scenario.world`` (the module's description) and return vehicle 0's
    :class:`RunResult` with ``sky`` (a :class:`SkyResult`: every vehicle's result and the
    world's series). ``observer`` sees vehicle 0's samples. ``seed`` is unused (a world has no
    random conditions; a random field is drawn when the world is read)."""
    del seed
    settings = settings if settings is not None else RunSettings()
    world = scenario.world
    if world is None:
        raise ConfigError("run_sky: the scenario has no world")
    check_sky(scenario, settings)
    vehicles = fleet(scenario)
    radii = np.array([bounding_radius(v.model) for v in vehicles])
    world.check(vehicles, list(radii), scenario.duration)
    lag = settings.rotor_lag_tau
    sky = build(world, vehicles, settings.physics_dt, lag)
    m = sky.model
    d = mujoco.MjData(m)
    a = world.avoid
    rows = (a.obstacle_rows + a.neighbour_rows) if a.enabled else 0
    fleet_v: list[_Vehicle] = []
    for i, v in enumerate(vehicles):
        model = None if v.model == DEFAULT_VEHICLE else v.model
        sc = dataclasses.replace(
            scenario,
            r0=v.start,
            reference=v.reference,
            conditions=dataclasses.replace(scenario.conditions, vehicle=VehicleConfig(model=model)),
        )
        plan = validate(sc, settings)
        plant = SkyPlant(sky, i, d, plan.vehicle)
        plant.place(v.start)
        fleet_v.append(_Vehicle(sc, settings, plan, plant, rows, a.penalty))
    spms = {(f.plan.spm, f.plan.ipp, f.plan.K, f.plan.dt) for f in fleet_v}
    if len(spms) != 1:
        raise ConfigError("vehicles: every vehicle of a world must fly at the same rates")
    spm, ipp, K, dt = spms.pop()
    mujoco.mj_forward(m, d)
    fleet_v[0].loop.observer = observer
    shapes = world.shapes() + ((GROUND_BOX,) if world.ground else ()) if rows else ()
    V = len(vehicles)
    clear: list[list[float]] = []
    collision: Contact | None = None
    t0 = time.perf_counter()
    n = 0
    N = fleet_v[0].cfg.N
    step = mujoco.mj_step
    loops = [f.loop for f in fleet_v]
    io = [f.plant.fast_io() for f in fleet_v]
    thrusts = [f.inner.rotor_thrusts for f in fleet_v]
    lagged = m.na > 0
    rs: list[tuple] = [(0.0,) * f.plant.params.n_rotors + (False,) for f in fleet_v]
    ended = False

    def end_all(n_keep: int) -> None:
        for lp in loops:
            lp.n_keep = min(lp.n_keep, n_keep)
            lp.k_keep = min(lp.K, -(-lp.n_keep // spm))

    for k in range(K):
        if k:
            gone = [lp for lp in loops if lp._diverged(n)]
            if gone:
                end_all(min(lp.n_keep for lp in gone))
                ended = True
                break
        clear.append([clearance(m, d, sky, i, float(radii[i])) for i in range(V)])
        plans = [shared_plan(f, N) for f in fleet_v] if rows else []
        for i, f in enumerate(fleet_v):
            hs = halfspaces(world, shapes, plans, radii, i, f.mpc.row_steps) if rows else None
            gen: Generator[Any, Any, Any] = f.loop._mpc_step(k, n)
            obs = next(gen)
            try:
                gen.send(f.command(obs, hs))
            except StopIteration as stop:
                held = stop.value
            else:  # pragma: no cover - the step yields once
                raise RuntimeError("the MPC step asked twice")
            if held is None:  # the loop refused the command (never for the MPC's)
                end_all(n)
                ended = True
                break
            f.inner.set_reference(held.f, held.m_ref)
        if ended:
            break
        for s in range(spm):
            qps = []
            for i in range(V):
                read_q, read_w, rotor_ctrl, _ = io[i]
                qp = read_q()
                qps.append(qp)
                if ipp == 1 or s % ipp == 0:
                    wx, wy, wz = read_w()
                    try:
                        r = thrusts[i](qp[3], qp[4], qp[5], qp[6], wx, wy, wz)
                    except ValueError as exc:
                        loops[i]._diverged(n, f"non-finite rotor demand ({exc})")
                        end_all(n)
                        ended = True
                        break
                    rs[i] = r
                    for j in range(len(r) - 1):
                        rotor_ctrl[j] = r[j]
            if ended:
                break
            step(m, d)
            for i in range(V):
                loops[i].qlog.extend(qps[i])
                loops[i].flog.extend(rs[i])
                if lagged:
                    loops[i].laglog.extend(io[i][3]())
            n += 1
            if d.ncon:
                hit = _contact(d, sky)
                if hit is not None:
                    collision = Contact(t=n * dt, vehicle=sky.names[hit[0]], other=hit[1])
                    end_all(n)
                    ended = True
                    break
        if ended:
            break
    if not ended:
        gone = [lp for lp in loops if lp._diverged(n)]
        if gone:
            end_all(min(lp.n_keep for lp in gone))
    wall = time.perf_counter() - t0
    # a divergence of one vehicle ends every vehicle's arrays there; each keeps its own cause
    runs = [f.loop.result(f.sc, settings, f.cfg, wall) for f in fleet_v]
    kk = runs[0].t.size
    pos = np.stack([r.pos for r in runs]) if runs else np.zeros((0, 0, 3))
    sep = np.full(pos.shape[1], math.inf)
    for i in range(V):
        for j in range(i):
            sep = np.minimum(sep, np.linalg.norm(pos[i] - pos[j], axis=1))
    slack = np.array([f.slack[:kk] for f in fleet_v], dtype=float).reshape(V, -1).T
    goals = np.array([v.goal(scenario.duration) for v in vehicles])
    result = SkyResult(
        world=world,
        names=sky.names,
        runs=tuple(runs),
        t_sample=runs[0].t.copy(),
        clearance=np.asarray(clear[:kk], dtype=float).reshape(-1, V),
        separation=sep,
        slack=slack,
        radius=radii,
        goals=goals,
        collision=collision,
    )
    first = runs[0]
    if first.divergence is None and any(r.divergence is not None for r in runs[1:]):
        other = next(r for r in runs[1:] if r.divergence is not None)
        name = sky.names[runs.index(other)]
        div = other.divergence
        assert div is not None
        first = dataclasses.replace(
            first, divergence=Divergence(t=div.t, cause=f"vehicle {name!r}: {div.cause}")
        )
    return dataclasses.replace(first, sky=result)
