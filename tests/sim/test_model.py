"""Tests of the quadrotor MJCF and of sim/model.py (loading, rotor lag, VehicleParams)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadmpc.errors import ConfigError
from quadmpc.sim.run.model import (
    HOVER_KEY,
    ROTOR_ACTUATORS,
    TRACK_CAMERA,
    VEHICLE_BODY,
    VehicleParams,
    load_model,
    vehicle_params,
)
from quadmpc.sim.run.vehicle_files import MODEL_DIR, SCENE_XML, VEHICLE_XML

SEED = 20240607

# Every compiled variant a user can ask for: (rotor_lag_tau, scene).
VARIANTS = [(None, True), (None, False), (0.05, True), (0.05, False)]


def _warnings(data: mujoco.MjData) -> dict[str, int]:
    """Non-zero MuJoCo warning counters, by warning name."""
    return {
        mujoco.mjtWarning(i).name: int(data.warning[i].number)
        for i in range(mujoco.mjtWarning.mjNWARNING)
        if data.warning[i].number
    }


def _rotor_index(params: VehicleParams, number: int) -> int:
    """Actuator id of rotor ``number`` (1..4)."""
    return params.actuator_ids[number - 1]


# --- files and loading ---------------------------------------------------------------------------


def test_model_files_sit_in_the_repo() -> None:
    assert MODEL_DIR.is_dir()
    assert VEHICLE_XML.parent == MODEL_DIR and VEHICLE_XML.is_file()
    assert SCENE_XML.parent == MODEL_DIR and SCENE_XML.is_file()
    assert (MODEL_DIR / "README.md").is_file()


@pytest.mark.parametrize("path", [VEHICLE_XML, SCENE_XML], ids=["quadrotor", "scene"])
def test_xml_loads_directly(path) -> None:
    model = mujoco.MjModel.from_xml_path(str(path))
    assert model.nu == 4
    assert model.nkey == 1


def test_load_model_matches_plain_xml_loading() -> None:
    # load_model goes through MjSpec; without lag it must give the same physics as the XML.
    for scene, path in ((True, SCENE_XML), (False, VEHICLE_XML)):
        a = load_model(scene=scene)
        b = mujoco.MjModel.from_xml_path(str(path))
        for field in (
            "body_mass",
            "body_inertia",
            "site_pos",
            "actuator_gear",
            "actuator_ctrlrange",
        ):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
        assert a.ngeom == b.ngeom


@pytest.mark.parametrize(("tau", "scene"), VARIANTS)
def test_random_controls_five_seconds_without_warnings(tau, scene) -> None:
    """Menagerie-style smoke test: random controls inside ctrlrange, no warning, finite state."""
    rng = np.random.default_rng(SEED)
    model = load_model(rotor_lag_tau=tau, scene=scene)
    data = mujoco.MjData(model)
    low, high = model.actuator_ctrlrange.T
    nstep = round(5.0 / model.opt.timestep)
    for _ in range(nstep):
        data.ctrl[:] = rng.uniform(low, high)
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    assert data.time == pytest.approx(5.0)
    assert _warnings(data) == {}
    for name in ("qpos", "qvel", "act", "sensordata", "actuator_force"):
        assert np.all(np.isfinite(getattr(data, name))), name
    # Without drag the vehicle goes somewhere under random thrust, but it must have moved.
    assert np.linalg.norm(data.qpos[:3]) > 0.1


# --- the numbers the paper fixes -----------------------------------------------------------------


@pytest.mark.parametrize(("tau", "scene"), VARIANTS)
def test_mass_timestep_integrator(tau, scene) -> None:
    model = load_model(rotor_lag_tau=tau, scene=scene)
    params = vehicle_params(model)
    assert params.mass == pytest.approx(1.0, abs=1e-12)
    assert model.body_subtreemass[0] == pytest.approx(1.0, abs=1e-12)  # nothing else has mass
    assert params.timestep == model.opt.timestep == pytest.approx(1e-3)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    np.testing.assert_array_equal(model.opt.gravity, [0.0, 0.0, -9.81])
    assert params.gravity == pytest.approx(9.81)
    # The paper has no air drag.
    assert model.opt.density == 0.0 and model.opt.viscosity == 0.0
    np.testing.assert_array_equal(model.opt.wind, [0.0, 0.0, 0.0])


def test_thrust_to_weight_near_2_4() -> None:
    params = vehicle_params(load_model())
    assert 2.3 <= params.thrust_to_weight <= 2.5
    assert params.thrust_min == 0.0
    # The paper's largest thrust bound (f_max = 13 N) fits well inside the four rotors' range.
    assert params.n_rotors * params.thrust_max > 13.0


def test_geometry_is_a_450_class_x_frame() -> None:
    params = vehicle_params(load_model())
    arm = np.linalg.norm(params.rotor_xy, axis=1)
    np.testing.assert_allclose(arm, 0.225, atol=1e-8)
    angles = np.degrees(np.arctan2(params.rotor_xy[:, 1], params.rotor_xy[:, 0]))
    # PX4 quad X numbering: 1 front-right, 2 rear-left, 3 front-left, 4 rear-right.
    np.testing.assert_allclose(angles, [-45.0, 135.0, 45.0, -135.0], atol=1e-6)
    # CCW rotors (1, 2) push the body CW: negative coefficient about body +z.
    np.testing.assert_allclose(params.yaw_coeff, [-0.038255, -0.038255, 0.038255, 0.038255])
    assert params.yaw_coeff.sum() == 0.0
    np.testing.assert_allclose(params.inertia, [0.010376, 0.010376, 0.018806])


def test_vehicle_never_collides() -> None:
    model = load_model(scene=True)
    params = vehicle_params(model)
    vehicle = [g for g in range(model.ngeom) if model.geom_bodyid[g] == params.body_id]
    assert len(vehicle) >= 9
    for g in vehicle:
        assert model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0, model.geom(g).name
    # A vehicle below the floor plane still has no contact.
    data = mujoco.MjData(model)
    data.qpos[params.qpos_adr + 2] = -0.5
    mujoco.mj_forward(model, data)
    assert data.ncon == 0


def test_named_visual_geoms() -> None:
    model = load_model(scene=False)
    types = {model.geom(g).name: int(model.geom_type[g]) for g in range(model.ngeom)}
    assert types["frame"] == mujoco.mjtGeom.mjGEOM_BOX
    for i in range(1, 5):
        assert types[f"arm{i}"] == mujoco.mjtGeom.mjGEOM_CAPSULE
        assert types[f"rotor{i}"] == mujoco.mjtGeom.mjGEOM_CYLINDER
    # Each rotor disc sits on its thrust site.
    for i in range(1, 5):
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"rotor{i}")
        s = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"thrust{i}")
        np.testing.assert_allclose(model.geom_pos[g], model.site_pos[s])


# --- hover ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(("tau", "scene"), VARIANTS)
def test_hover_keyframe_holds_for_one_second(tau, scene) -> None:
    model = load_model(rotor_lag_tau=tau, scene=scene)
    params = vehicle_params(model)
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, HOVER_KEY)
    assert key >= 0
    np.testing.assert_allclose(
        model.key_ctrl[key], params.mass * params.gravity / 4, rtol=0, atol=1e-12
    )
    assert params.hover_thrust_per_rotor == pytest.approx(model.key_ctrl[key, 0], abs=1e-12)

    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, key)
    start = data.qpos[params.qpos_adr : params.qpos_adr + 3].copy()
    np.testing.assert_array_equal(start, [0.0, 0.0, 1.0])
    mujoco.mj_step(model, data, nstep=round(1.0 / model.opt.timestep))
    pos = data.qpos[params.qpos_adr : params.qpos_adr + 3]
    quat = data.qpos[params.qpos_adr + 3 : params.qpos_adr + 7]
    assert np.max(np.abs(pos - start)) < 1e-6
    np.testing.assert_allclose(quat, [1.0, 0.0, 0.0, 0.0], atol=1e-9)
    assert np.max(np.abs(data.qvel)) < 1e-6
    assert _warnings(data) == {}


def test_imu_sensors_at_hover() -> None:
    model = load_model()
    params = vehicle_params(model)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    sd = data.sensordata
    np.testing.assert_allclose(sd[params.gyro_adr : params.gyro_adr + 3], 0.0, atol=1e-12)
    # An accelerometer measures specific force: +g along body z while hovering.
    np.testing.assert_allclose(
        sd[params.accel_adr : params.accel_adr + 3], [0.0, 0.0, params.gravity], atol=1e-9
    )
    np.testing.assert_allclose(sd[params.quat_adr : params.quat_adr + 4], [1, 0, 0, 0])
    np.testing.assert_allclose(sd[list(params.rotor_force_adr)], params.hover_thrust_per_rotor)
    assert model.site_bodyid[params.imu_site_id] == params.body_id
    np.testing.assert_allclose(model.site_pos[params.imu_site_id], model.body_ipos[params.body_id])


# --- geometry read from the model = what MuJoCo applies ------------------------------------------


def test_front_right_rotor_torque_signs() -> None:
    """Independent of VehicleParams: rotor 1 (front-right, CCW) in FLU body axes."""
    model = load_model()
    data = mujoco.MjData(model)
    data.ctrl[:] = 0.0
    data.ctrl[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "thrust1")] = 1.0
    mujoco.mj_forward(model, data)
    tau = data.qfrc_actuator[3:6]
    assert tau[0] < 0  # lifts the right side (-y): negative roll
    assert tau[1] < 0  # lifts the nose (+x): negative pitch about +y
    assert tau[2] < 0  # CCW rotor: clockwise reaction on the body


@pytest.mark.parametrize("rotor", [1, 2, 3, 4])
def test_one_rotor_wrench_matches_vehicle_params(rotor) -> None:
    rng = np.random.default_rng(SEED + rotor)
    model = load_model()
    params = vehicle_params(model)
    data = mujoco.MjData(model)
    # A random attitude checks the frames: force in the world, torque in body axes.
    quat_wxyz = Rotation.random(random_state=rng).as_quat(scalar_first=True)
    q0, v0 = params.qpos_adr, params.dof_adr
    data.qpos[q0 : q0 + 3] = [0.3, -0.2, 2.0]
    data.qpos[q0 + 3 : q0 + 7] = quat_wxyz
    thrust = 3.0
    data.ctrl[:] = 0.0
    data.ctrl[_rotor_index(params, rotor)] = thrust
    mujoco.mj_forward(model, data)

    t = np.zeros(params.n_rotors)
    t[rotor - 1] = thrust
    wrench = params.effectiveness_matrix() @ t
    x, y = params.rotor_xy[rotor - 1]
    k = params.yaw_coeff[rotor - 1]
    np.testing.assert_allclose(wrench, [thrust, y * thrust, -x * thrust, k * thrust])

    rot = Rotation.from_quat(quat_wxyz, scalar_first=True).as_matrix()
    force_world = rot @ np.array([0.0, 0.0, wrench[0]])
    torque_body = wrench[1:]
    np.testing.assert_allclose(data.qfrc_actuator[v0 : v0 + 3], force_world, atol=1e-12)
    np.testing.assert_allclose(data.qfrc_actuator[v0 + 3 : v0 + 6], torque_body, atol=1e-12)
    # At zero rate: m a = f - m g e3 and J omega_dot = tau (no gyroscopic term).
    accel = force_world / params.mass - np.array([0.0, 0.0, params.gravity])
    np.testing.assert_allclose(data.qacc[v0 : v0 + 3], accel, atol=1e-10)
    np.testing.assert_allclose(params.inertia * data.qacc[v0 + 3 : v0 + 6], torque_body, atol=1e-10)


def test_effectiveness_matrix_is_invertible_x_mixer() -> None:
    params = vehicle_params(load_model())
    E = params.effectiveness_matrix()
    assert E.shape == (4, 4)
    # Hover thrusts give a pure vertical force m g.
    np.testing.assert_allclose(
        E @ np.full(4, params.hover_thrust_per_rotor),
        [params.mass * params.gravity, 0, 0, 0],
        atol=1e-12,
    )
    assert abs(np.linalg.det(E)) > 1e-6


# --- rotor lag -----------------------------------------------------------------------------------


def test_no_lag_by_default_force_equals_ctrl() -> None:
    model = load_model()
    params = vehicle_params(model)
    assert params.rotor_lag_tau is None
    assert model.na == 0
    data = mujoco.MjData(model)
    ctrl = np.array([0.5, 1.5, 4.0, 5.0])
    data.ctrl[:] = ctrl
    mujoco.mj_forward(model, data)
    np.testing.assert_array_equal(data.actuator_force[list(params.actuator_ids)], ctrl)
    # ctrl above the range is clamped to thrust_max.
    data.ctrl[:] = 2 * params.thrust_max
    mujoco.mj_forward(model, data)
    np.testing.assert_array_equal(data.actuator_force, params.thrust_max)


def test_rotor_lag_follows_first_order_step() -> None:
    tau = 0.05
    model = load_model(rotor_lag_tau=tau)
    params = vehicle_params(model)
    assert params.rotor_lag_tau == pytest.approx(tau)
    assert model.na == 4
    # Same sites and gears as the model without lag.
    plain = load_model()
    np.testing.assert_array_equal(model.actuator_gear, plain.actuator_gear)
    np.testing.assert_array_equal(model.actuator_trnid, plain.actuator_trnid)

    data = mujoco.MjData(model)  # thrust (activation) starts at zero
    step = 4.0
    data.ctrl[:] = step
    mujoco.mj_forward(model, data)
    np.testing.assert_array_equal(data.actuator_force, 0.0)  # no jump at t = 0
    checked = 0
    for n in range(1, round(4 * tau / model.opt.timestep) + 1):
        mujoco.mj_step(model, data)
        if n in (10, 50, 100, 200):  # t = 0.2 tau, tau, 2 tau, 4 tau
            mujoco.mj_forward(model, data)
            expected = step * (1.0 - math.exp(-data.time / tau))
            np.testing.assert_allclose(data.actuator_force, expected, rtol=0, atol=1e-3 * step)
            sensed = data.sensordata[list(params.rotor_force_adr)]
            np.testing.assert_allclose(sensed, data.actuator_force)
            checked += 1
    assert checked == 4


@pytest.mark.parametrize("bad", [0.0, -0.05, math.nan, math.inf, 1e-4, True, "0.05"])
def test_bad_rotor_lag_tau_raises(bad) -> None:
    with pytest.raises(ConfigError, match="rotor_lag_tau"):
        load_model(rotor_lag_tau=bad)


def test_rotor_lag_tau_accepts_numpy_float() -> None:
    assert vehicle_params(load_model(np.float32(0.02))).rotor_lag_tau == pytest.approx(0.02)


# --- VehicleParams checks the model's assumptions ------------------------------------------------


def _spec() -> mujoco.MjSpec:
    return mujoco.MjSpec.from_file(str(VEHICLE_XML))


def test_vehicle_params_rejects_rotated_principal_axes() -> None:
    spec = _spec()
    body = spec.body(VEHICLE_BODY)
    half = math.radians(30.0) / 2  # principal axes turned 30 deg about body x
    body.iquat = [math.cos(half), math.sin(half), 0.0, 0.0]
    model = spec.compile()
    assert not np.allclose(model.body_iquat[1], [1, 0, 0, 0])
    with pytest.raises(ConfigError, match="body_iquat"):
        vehicle_params(model)


def test_vehicle_params_rejects_unequal_rotor_limits() -> None:
    spec = _spec()
    spec.actuator(ROTOR_ACTUATORS[2]).ctrlrange = [0.0, 4.0]
    with pytest.raises(ConfigError, match="ctrlrange"):
        vehicle_params(spec.compile())


def test_vehicle_params_rejects_tilted_thrust() -> None:
    spec = _spec()
    spec.actuator(ROTOR_ACTUATORS[0]).gear = [0.0, 0.1, 1.0, 0.0, 0.0, -0.038255]
    with pytest.raises(ConfigError, match="actuator_gear"):
        vehicle_params(spec.compile())


def test_vehicle_params_arrays_are_read_only() -> None:
    params = vehicle_params(load_model())
    with pytest.raises(ValueError):
        params.rotor_pos[0, 0] = 1.0
    with pytest.raises(AttributeError):
        params.mass = 2.0  # type: ignore[misc]


# --- scene ---------------------------------------------------------------------------------------


def test_track_camera_follows_the_vehicle() -> None:
    model = load_model(scene=True)
    params = vehicle_params(model)
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, TRACK_CAMERA)
    assert cam >= 0
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    before = data.cam_xpos[cam].copy()
    shift = np.array([3.0, -1.0, 10.0])
    data.qpos[params.qpos_adr : params.qpos_adr + 3] += shift
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.cam_xpos[cam] - before, shift, atol=1e-12)
    # The camera looks at the vehicle: the vehicle is in front of it (along -z_cam).
    to_vehicle = data.xpos[params.body_id] - data.cam_xpos[cam]
    view = -data.cam_xmat[cam].reshape(3, 3)[:, 2]
    assert to_vehicle @ view / np.linalg.norm(to_vehicle) > 0.99
