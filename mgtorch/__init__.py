"""mgtorch: PyTorch-native data generation and imitation learning from few demonstrations."""

import ctypes.util as _ctypes_util
import os as _os

__version__ = "0.1.0"

# MuJoCo picks its GL back end when it is first imported. Without a display, choose headless EGL (when the
# library exists) so rollout videos work; an explicit MUJOCO_GL always wins. Nothing renders unless asked to.
if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY") and _ctypes_util.find_library("EGL"):
    _os.environ["MUJOCO_GL"] = "egl"
