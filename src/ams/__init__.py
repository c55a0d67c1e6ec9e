"""AMS: Agility Meets Stability — one whole-body tracking policy for the Unitree G1."""

import os

# MuJoCo picks its offscreen OpenGL when it is first imported. `ams render` runs headless
# (no display on a server or in CI): EGL, unless the user chose another.
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
