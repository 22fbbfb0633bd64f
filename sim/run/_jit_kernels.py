"""numba kernels of the compiled 1 kHz loop (imported only by :mod:`quadmpc.sim.run.jit`, after
it has set numba's cache folder). Module-level functions, so that ``cache=True`` works.

The attitude math is not written here: :func:`quadmpc.attitude.inner_loop.pd_torque`,
:func:`~quadmpc.attitude.inner_loop.quad_thrusts` and the mixer's functions are registered with
numba as they are (``register_jitable``) and called from :func:`period`.
"""

from __future__ import annotations

import ctypes
import math
from pathlib import Path

import mujoco
import numpy as np
from llvmlite import binding
from numba import njit, types
from numba.extending import overload, register_jitable

from quadmpc.attitude import inner_loop as _il
from quadmpc.attitude import mixer as _mx
from quadmpc.sim.conditions import aero as _aero
from quadmpc.sim.conditions import sensors as _sensors
from quadmpc.sim.run.plant import BOX_M as PLANT_BOX_M

for _f in (
    _mx.clip,
    _mx.yaw_interval,
    _mx.desaturate4,
    _mx.mix4,
    _mx._collective_range,
    _mx.window_factor,
    _mx.mix_into,
    _il.pd_torque,
    _il.quad_thrusts,
    _aero.drag_force_quat,
    _sensors.measured_attitude,
    _sensors.measured_rates,
):
    register_jitable(_f)

BOX_M = 1000.0  # as quadmpc.sim.run.plant.BOX_M (checked by self_check)


def _library() -> ctypes.CDLL:
    """The MuJoCo C library that the Python bindings load (it sits next to the package)."""
    here = Path(mujoco.__file__).parent
    names = [f"libmujoco.so.{mujoco.__version__}", "libmujoco.so"]
    names += [p.name for p in sorted(here.glob("libmujoco*.dylib"))] + ["mujoco.dll"]
    for name in names:
        if (here / name).is_file():
            return ctypes.CDLL(str(here / name))
    raise OSError(f"no MuJoCo C library found next to {here}")


_LIB = _library()
# the C function under a name of our own, resolved by the JIT linker (also for cached code)
binding.add_symbol("quadmpc_mj_step", ctypes.cast(_LIB.mj_step, ctypes.c_void_p).value)
_mj_step = types.ExternalFunction("quadmpc_mj_step", types.void(types.intp, types.intp))


def _mix_step(f, t1, t2, t3, k, rout):
    """Rotor thrusts into ``rout`` and the saturation flag: the four-rotor path
    (``quad_thrusts``) or the n-rotor one (``mix_into``), as ``InnerLoop.rotor_thrusts``."""
    raise NotImplementedError("compiled only")


@overload(_mix_step)
def _mix_step_impl(f, t1, t2, t3, k, rout):
    if k.types[0].count == 4:

        def four(f, t1, t2, t3, k, rout):
            r = _il.quad_thrusts(f, t1, t2, t3, k)
            rout[0] = r[0]
            rout[1] = r[1]
            rout[2] = r[2]
            rout[3] = r[3]
            return r[4]

        return four

    def many(f, t1, t2, t3, k, rout):
        return _mx.mix_into(rout, f, t1, t2, t3, k)

    return many


@njit(cache=True)
def step_n(mp: int, dp: int, n: int) -> None:
    """``n`` calls of ``mj_step`` (the self-check's)."""
    for _ in range(n):
        _mj_step(mp, dp)


@njit(cache=True)
def period(
    mp,
    dp,
    io,
    logs,
    st,
    fst,
    opts,
    fstep,
    fval,
    air,
    onboard,
    ref,
    gains,
    k,
    rbuf,
    rout,
    center,
):
    """One controller period of ``FullLoops.run_full``: ``opts = (steps, ipp, lagged, log_v)``
    physics steps from step ``st[0]``; ``st[1]`` is the next scenario force, ``fst`` the
    scenario force in force [N] (world frame).

    ``io = (pose, rates, vel, ctrl, actf, xfrc)``: the views into MjData; ``logs = (qlog, flog,
    llog, vlog, fdrag)``: the flat 1 kHz logs and the MPC row's drag force; ``air = (on,
    wind_on, W, kx, ky, kz)``: drag from the air velocity with the wind series ``W`` (n, 3);
    ``onboard = (on, att, gyro)``: the pre-drawn attitude errors and gyro offsets.

    Per step, in the Python loop's order: the scenario force from this step on, the drag, the PD
    law and the mixer every ``ipp`` steps (on the onboard sensors' attitude and rates), the
    rotor commands, ``mj_step``, and the logs (pose and velocity before the step, the commands
    and saturation flag, the lagged rotors' forces). Returns 0, or 1 when the vehicle flipped,
    left the box around ``center`` or is not finite after step ``st[0] - 1`` (the period ends
    there). A non-finite demand raises the mixer's ValueError, ``st[0]`` at that step.
    """
    pose, rates, vel, ctrl, actf, xfrc = io
    qlog, flog, llog, vlog, fdrag = logs
    steps, ipp, lagged, log_v = opts
    air_on, wind_on, W, kx, ky, kz = air
    ob_on, att, gyr = onboard
    n = st[0]
    fi = st[1]
    nr = rout.shape[0]
    kp, kd, jd, gyro = gains
    rw = ref[0]
    rx = ref[1]
    ry = ref[2]
    rz = ref[3]
    f = ref[4]
    nf = fstep.shape[0]
    wx = 0.0
    wy = 0.0
    wz = 0.0
    for i in range(steps):
        if fi < nf and fstep[fi] == n:
            fst[0] = fval[fi, 0]
            fst[1] = fval[fi, 1]
            fst[2] = fval[fi, 2]
            if not air_on:
                xfrc[0] = fst[0]
                xfrc[1] = fst[1]
                xfrc[2] = fst[2]
                xfrc[3] = 0.0
                xfrc[4] = 0.0
                xfrc[5] = 0.0
            fi += 1
            st[1] = fi
        for j in range(7):
            qlog[n * 7 + j] = pose[j]
        if log_v:
            vlog[n * 3] = vel[0]
            vlog[n * 3 + 1] = vel[1]
            vlog[n * 3 + 2] = vel[2]
        if air_on:
            if wind_on:
                wx = W[n, 0]
                wy = W[n, 1]
                wz = W[n, 2]
            ax, ay, az = _aero.drag_force_quat(
                kx,
                ky,
                kz,
                pose[3],
                pose[4],
                pose[5],
                pose[6],
                vel[0] - wx,
                vel[1] - wy,
                vel[2] - wz,
            )
            xfrc[0] = fst[0] + ax
            xfrc[1] = fst[1] + ay
            xfrc[2] = fst[2] + az
            if i == 0:
                fdrag[0] = ax
                fdrag[1] = ay
                fdrag[2] = az
        if ipp == 1 or i % ipp == 0:
            qw = pose[3]
            qx = pose[4]
            qy = pose[5]
            qz = pose[6]
            bx = rates[0]
            by = rates[1]
            bz = rates[2]
            if ob_on:
                qw, qx, qy, qz = _sensors.measured_attitude(
                    qw, qx, qy, qz, att[n, 0], att[n, 1], att[n, 2], att[n, 3]
                )
                bx, by, bz = _sensors.measured_rates(bx, by, bz, gyr[n, 0], gyr[n, 1], gyr[n, 2])
            t1, t2, t3 = _il.pd_torque(rw, rx, ry, rz, qw, qx, qy, qz, bx, by, bz, kp, kd, jd, gyro)
            sat = _mix_step(f, t1, t2, t3, k, rout)
            for j in range(nr):
                rbuf[j] = rout[j]
                ctrl[j] = rout[j]
            rbuf[nr] = 1.0 if sat else 0.0
        _mj_step(mp, dp)
        base = n * (nr + 1)
        for j in range(nr + 1):
            flog[base + j] = rbuf[j]
        if lagged:
            for j in range(nr):
                llog[n * nr + j] = actf[j]
        n += 1
        st[0] = n
        # Plant.divergence's flip, box and finiteness tests, at every step
        x = pose[0]
        y = pose[1]
        z = pose[2]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            return 1
        far = max(abs(x - center[0]), abs(y - center[1]), abs(z - center[2]))
        if far > BOX_M or 1.0 - 2.0 * (pose[4] * pose[4] + pose[5] * pose[5]) < 0.0:
            return 1
    return 0


_CHECK_XML = """
<mujoco>
  <option timestep="0.001" integrator="RK4"/>
  <worldbody>
    <body name="b" pos="0 0 1">
      <freejoint/>
      <geom type="box" size=".1 .1 .02" mass="1"/>
      <site name="s1" pos=".1 .1 0"/><site name="s2" pos="-.1 .1 0"/>
      <site name="s3" pos="-.1 -.1 0"/><site name="s4" pos=".1 -.1 0"/>
    </body>
  </worldbody>
  <actuator>
    <motor site="s1" gear="0 0 1 0 0 .01"/><motor site="s2" gear="0 0 1 0 0 -.01"/>
    <motor site="s3" gear="0 0 1 0 0 .01"/><motor site="s4" gear="0 0 1 0 0 -.01"/>
  </actuator>
</mujoco>
"""


def self_check() -> None:
    """Step a scratch model with the bindings' ``mj_step`` and with the compiled one: the states
    must be bit-identical (the library found is the bindings' own, the addresses are right).

    Raises
    ------
    RuntimeError
        If they differ.
    """
    if PLANT_BOX_M != BOX_M:
        raise RuntimeError(f"BOX_M {BOX_M} differs from the plant's {PLANT_BOX_M}")
    m = mujoco.MjModel.from_xml_string(_CHECK_XML)
    a, b = mujoco.MjData(m), mujoco.MjData(m)
    for d in (a, b):
        d.ctrl[:] = (2.6, 2.4, 2.5, 2.45)
    mujoco.mj_step(m, a, nstep=25)
    step_n(m._address, b._address, 25)
    for name in ("qpos", "qvel", "act", "time"):
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        if x.tobytes() != y.tobytes():
            raise RuntimeError(f"the compiled mj_step differs from the bindings' in {name}")
