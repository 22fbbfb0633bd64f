"""Rerun recordings of a closed-loop run: offline ``.rrd`` files and live streaming to a viewer.

Runs return data; this module only consumes it (a finished
:class:`~quadmpc.sim.run.result.RunResult`, or the :class:`~quadmpc.sim.run.result.MPCSample`
stream of the ``observer`` hook of :func:`quadmpc.sim.run.cascade.run`).

- :func:`record` writes a finished run to an ``.rrd`` file, every series through
  ``send_columns`` (one call per entity, no loop over samples), atomically: the data go to a
  temporary file next to the target, renamed over it only once complete.
- :class:`LiveRecorder` streams a run while it runs (``observer=rec.on_sample``) to a viewer it
  spawns or connects to, optionally saving to a file too; ``finish(result)`` then adds the
  physics-rate data in bulk. A viewer that cannot be reached costs one warning, never the run.

All data are in the world frame (z up), SI units unless the path says otherwise, on the
timeline ``sim_time`` (a duration, seconds from the start of the run). Rates: ``physics`` = one
row per physics step (``result.t_phys``), ``mpc`` = one row per MPC step (``result.t``),
``static`` = logged once, without time.

=============================  =========  ========================================================
Entity path                    Rate       Content
=============================  =========  ========================================================
``world``                      static     view coordinates: right-handed, z up
``world/ground``               static     line grid (1 m) on the MJCF's ``floor`` plane, covering
                                          the reference path and the start position
``world/vehicle``              physics    Transform3D: position [m] and attitude (Rerun's x y z w
                                          order; MuJoCo's w x y z is converted here)
``world/vehicle/<geom>``       static     the geoms of body ``quadrotor`` as compiled from the
                                          MJCF (``frame`` box, ``arm1..4`` capsules, ``rotor1..4``
                                          cylinders): type, size, pos, quat and rgba of the model
``world/reference``            static     LineStrips3D: the command r_d at the MPC samples
``world/reference/marks``      static     Points3D: every :data:`REFERENCE_MARK_EVERY`-th of them
``world/target``               mpc        Points3D: the current command r_d(t_k)
``world/trajectory``           mpc        LineStrips3D: the path flown since the previous MPC
                                          step, at physics rate (row k at t_k, k = 1..K-1, covers
                                          [t_k-1, t_k]; the last row, at the final physics time,
                                          covers [t_K-1, end]); the blueprint shows every row up
                                          to the time cursor, so the path grows with the replay
``world/prediction``           mpc        LineStrips3D: the MPC's predicted positions r(k+1..k+N)
                                          (``y_pred[k]``, N points) [m]
``world/thrust_cmd``           mpc        Arrows3D from the vehicle position: the commanded thrust
                                          vector f_cmd times :data:`THRUST_ARROW_SCALE` [m/N]
``world/thrust_act``           physics    Arrows3D from the vehicle position: the real thrust
                                          vector f_act times :data:`THRUST_ARROW_SCALE`
``plots/position/{x,y,z}``     physics    Scalars: position [m]
``plots/reference/{x,y,z}``    mpc        Scalars: command r_d [m]
``plots/error/{x,y,z}``        mpc        Scalars: position error p - r_d per axis [m], at the
                                          MPC instants (p = the vehicle position then)
``plots/error/norm``           mpc        Scalars: \\|p - r_d\\| [m]
``plots/tilt/cmd``             mpc        Scalars: tilt of f_cmd [deg] (eq. 2)
``plots/tilt/act``             physics    Scalars: tilt of f_act (real body z) [deg]
``plots/tilt/limit``           mpc        Scalars: phi_max [deg]
``plots/thrust/cmd``           mpc        Scalars: \\|f_cmd\\| [N]
``plots/thrust/act``           physics    Scalars: \\|f_act\\| [N]
``plots/thrust/{f_min,f_max}`` mpc        Scalars: the thrust limits of Problem 1 [N]
``plots/rotors/{1..n}``         physics    Scalars: rotor thrusts [N], one per rotor (0 in ideal)
``plots/qp/solve_us``          mpc        Scalars: QP solve time [us]
``plots/qp/iterations``        mpc        Scalars: QP iterations
=============================  =========  ========================================================

Every plot entity also carries a static ``SeriesLines`` (name, colour). :data:`ENTITY_PATHS`
holds the table's paths and rates; :func:`entity_paths` adds the geom paths of a model.

In a live recording (:class:`LiveRecorder`) every path has the same rows, with one difference:
``world/trajectory`` rows logged during the run are straight segments between consecutive MPC
samples (the physics-rate positions exist only after the run); its last row is physics-rate.
(A file saved while streaming to a viewer is written by :func:`record` at the end.)

The default blueprint (:func:`default_blueprint`) puts the 3D scene beside stacked time series.
A viewer URL is probed with a plain TCP connect before Rerun's gRPC sink is made: with nothing
listening, Rerun 0.41 would block ~5 s in ``connect_grpc``/``set_sinks`` and ~5 s more on
``disconnect``, printing errors; the probe turns that into one warning in well under a second.

The package's modules, by role: :mod:`~quadmpc.sim.output.recorder.entities` (the paths, rates,
timeline and colours below), :mod:`~quadmpc.sim.output.recorder.scene` (the vehicle's geoms and
the floor), :mod:`~quadmpc.sim.output.recorder.blueprint` (the viewer's layout),
:mod:`~quadmpc.sim.output.recorder.columns` (the columns a run becomes),
:mod:`~quadmpc.sim.output.recorder.writer` (the file and its stall guard) and
:mod:`~quadmpc.sim.output.recorder.live` (the live viewer). The names below are the public ones.
"""

from quadmpc.sim.output.recorder.blueprint import default_blueprint, scene_eye
from quadmpc.sim.output.recorder.entities import (
    APP_ID,
    ENTITY_PATHS,
    FLOOR_GEOM,
    PREDICTION_COLOR,
    REFERENCE_COLOR,
    REFERENCE_MARK_EVERY,
    TARGET_COLOR,
    THRUST_ARROW_SCALE,
    TIMELINE,
    TRAJECTORY_COLOR,
)
from quadmpc.sim.output.recorder.live import (
    DEFAULT_VIEWER_URL,
    LiveRecorder,
    ViewerUnavailableWarning,
    _has_display,
    _viewer_address,
    viewer_reachable,
)
from quadmpc.sim.output.recorder.scene import (
    GeomShape,
    entity_paths,
    geom_archetype,
    vehicle_geoms,
    wxyz_to_xyzw,
)
from quadmpc.sim.output.recorder.writer import DISCONNECT_TIMEOUT_S, WRITE_STALL_S, record

__all__ = [
    "APP_ID",
    "DEFAULT_VIEWER_URL",
    "DISCONNECT_TIMEOUT_S",
    "ENTITY_PATHS",
    "FLOOR_GEOM",
    "PREDICTION_COLOR",
    "REFERENCE_COLOR",
    "REFERENCE_MARK_EVERY",
    "TARGET_COLOR",
    "THRUST_ARROW_SCALE",
    "TIMELINE",
    "TRAJECTORY_COLOR",
    "WRITE_STALL_S",
    "GeomShape",
    "LiveRecorder",
    "ViewerUnavailableWarning",
    "_has_display",
    "_viewer_address",
    "default_blueprint",
    "entity_paths",
    "geom_archetype",
    "record",
    "scene_eye",
    "vehicle_geoms",
    "viewer_reachable",
    "wxyz_to_xyzw",
]
