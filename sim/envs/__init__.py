"""Gymnasium environments around the cascade (the optional extra: ``pip install 'quadmpc[gym]'``).

Importing this package registers ``quadmpc/Cascade-v0``
(:class:`quadmpc.sim.envs.cascade_env.CascadeEnv`) with gymnasium::

    import gymnasium
    import quadmpc.sim.envs  # noqa: F401  (registers the id)

    env = gymnasium.make("quadmpc/Cascade-v0", scenario="spiral", level="thrust")

or, without the import (gymnasium imports the module named before the colon; this is the form
that also works in the fresh interpreters of ``AsyncVectorEnv(context="spawn")``)::

    env = gymnasium.make("quadmpc.sim.envs:quadmpc/Cascade-v0", scenario="spiral")

Gymnasium 1.x finds third-party environments only this way: the ``gymnasium.envs`` entry-point
group that gym 0.2x read at import was removed in gymnasium 1.0 (1.4's
``gymnasium/envs/registration.py`` has no plugin loader), so the package registers itself here.
The environment's module (MuJoCo and the cascade) is imported by ``gymnasium.make`` only.
"""

from __future__ import annotations

import os
import sys

# render_mode "rgb_array" renders offscreen: MuJoCo reads MUJOCO_GL once, at its first import,
# and its default (GLFW) needs a display and the glfw package, which mujoco-core does not
# install; Mesa's EGL renders on the CPU with or without a display (as quadmpc run --video).
if sys.platform.startswith("linux") and "mujoco" not in sys.modules:
    os.environ.setdefault("MUJOCO_GL", "egl")

try:
    from gymnasium.envs.registration import register, registry
except ModuleNotFoundError as exc:  # the extra is not installed
    raise ModuleNotFoundError(
        "quadmpc.sim.envs needs gymnasium: pip install 'quadmpc[gym]'", name=exc.name
    ) from None

__all__ = ["CASCADE_ID"]

CASCADE_ID = "quadmpc/Cascade-v0"
"""The environment id: one outer-loop period per step of the MuJoCo cascade."""

if CASCADE_ID not in registry:  # a second import (or a reload) keeps the first registration
    register(id=CASCADE_ID, entry_point="quadmpc.sim.envs.cascade_env:CascadeEnv")
