"""exo_gym: a virtual-control testbed for rehabilitation exoskeletons (MuJoCo + Gymnasium).

``import exo_gym`` registers the environments under the Gymnasium namespace ``exo_gym``.
"""

import os
import sys

# Headless use: MuJoCo picks its OpenGL backend when it is first imported. On Linux without a display, EGL
# (GPU or Mesa's llvmpipe) is the one that works, where its library is installed; a user's own MUJOCO_GL (osmesa,
# glfw) is kept. (Where neither is possible, rendering says which variable to set: ExoEnv.render.)
if (
    sys.platform.startswith("linux")
    and not os.environ.get("MUJOCO_GL")
    and not os.environ.get("DISPLAY")
    and not os.environ.get("WAYLAND_DISPLAY")
    and "mujoco" not in sys.modules
):
    import ctypes.util

    if ctypes.util.find_library("EGL"):  # ~6 ms
        os.environ["MUJOCO_GL"] = "egl"

from exo_gym.registry import ENV_SPECS, register_all  # noqa: E402

__version__ = "0.1.0"

register_all()

__all__ = ["ENV_SPECS", "__version__"]
