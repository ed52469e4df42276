"""Independent physics check: the motion replayed in MuJoCo, which shares no code with Pinocchio."""

import os

# MuJoCo picks its OpenGL back end when it is first imported. With no display, GLFW cannot render;
# EGL renders off-screen (GPU or Mesa). A MUJOCO_GL set by the user is kept.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"
