"""Built-in studies (``quadmpc study list``, ``quadmpc study NAME``), written as study files."""

from __future__ import annotations

BUILTIN: dict[str, str] = {
    "horizons": """
name = "horizons"
description = "The pulse over an N x M grid (Fig. 6 generalised), ideal and full mode"
base = "pulse"
seed = 1
[grid]
"mpc.N" = [20, 40, 70, 80]
"mpc.M" = [3, 5, 10]
"run.mode" = ["ideal", "full"]
[output]
# the step responses tell the horizons apart; not the max error (the 1 m step itself in every
# run) nor the max tilt (7.107 deg in every run: the 4-facet pyramid's limit along x,
# atan(tan 10 deg cos 45 deg), which violations.png checks against the true limit)
metrics = [
  "rms_error_settled_m", "step_rise_time_max_s", "step_overshoot_max_pct",
  "step_settling_time_max_s", "qp_iter_max",
]
worst = { by = "rms_error_settled_m", count = 3 }
""",
    "robustness": """
name = "robustness"
description = "The pulse, full mode: random start, tilt limit, rotor lag, mass, wind, mocap noise"
base = "pulse"
seed = 1
runs = 200
seed_path = "sensors.seed"  # each run's noise has its own seed
[set]
"run.mode" = "full"
"sensors.rate_hz" = 100.0
"estimator.kind" = "kalman"
[random]
"initial_position" = { normal = { mean = [0, 0, 10], std = [0.2, 0.2, 0.2] } }
"mpc.phi_max_deg" = { uniform = [6, 10] }  # above ~10.9 deg f_max cos(phi) < m g
"run.rotor_lag_tau" = { uniform = [0.005, 0.05] }
# the real vehicle: up to 15 % lighter (the pulse's 10 N cannot carry a heavier one)
"vehicle.mass_kg" = { uniform = [0.85, 1.0] }
"wind.mean" = { normal = { mean = [0, 0, 0], std = [1, 1, 0] } }  # [m/s], drag from the MJCF
"sensors.position_noise_m" = { uniform = [0.0, 0.01] }
[output]
metrics = ["rms_error_settled_m", "max_error_settled_m", "max_tilt_act_deg", "max_f_act_N"]
worst = { by = "max_error_settled_m", count = 3 }
""",
    "facets": """
name = "facets"
description = "Thrust sets on the abrupt run (12 deg, 13 N): pyramids, circumscribed, cone"
base = "abrupt"
seed = 1
[set]
"run.mode" = "full"
[grid]
# one factor, the thrust set: the cone has no facets, so it is one level (a product of
# facets x constraint would run the cone once per facet count, the same run each time)
"mpc" = [
  { constraint = "pyramid", facets = 4 },
  { constraint = "pyramid", facets = 6 },
  { constraint = "pyramid", facets = 8 },
  { constraint = "pyramid", facets = 16 },
  { constraint = "circumscribed", facets = 4 },
  { constraint = "circumscribed", facets = 6 },
  { constraint = "circumscribed", facets = 8 },
  { constraint = "circumscribed", facets = 16 },
  { constraint = "cone" },
]
[output]
metrics = ["rms_error_settled_m", "max_tilt_cmd_deg", "max_tilt_act_deg", "qp_median_us"]
worst = { by = "max_tilt_act_deg", count = 3 }
""",
}
"""Name -> study file text."""
