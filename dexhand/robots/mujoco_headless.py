"""``mujoco``, imported so that a process without a display renders offscreen with EGL.

MuJoCo picks its GL backend when it is first imported, so every project module takes
``mujoco`` from here, whichever a process imports first; an explicit ``MUJOCO_GL`` wins.
"""

import os

if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

__all__ = ["mujoco"]
