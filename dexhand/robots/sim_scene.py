"""What a simulated scene adds around the hand: here, the objects of the task suite.

The hand's model is built elsewhere (:mod:`dexhand.robots.sim_robot`); a scene function takes
the editable ``mujoco.MjSpec`` and adds bodies to it before it is compiled.
"""

from __future__ import annotations

import mujoco

CUBE = "cube"  # the name of the cube's body, free joint, geom and site
CUBE_HALF = 0.02  # a 40 mm cube
CUBE_X = 0.012 + CUBE_HALF  # resting on the palm face (the palm box is 12 mm half-thick)
CUBE_Z = 0.06  # over the upper palm, under the curled fingers


def add_cube(spec: mujoco.MjSpec) -> None:
    """A free 40 mm cube (300 kg/m^3) resting on the upturned palm, for ``hold_cube``."""
    body = spec.worldbody.add_body(name=CUBE, pos=[CUBE_X, 0.0, CUBE_Z])
    body.add_freejoint(name=CUBE)
    body.add_geom(
        name=CUBE,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[CUBE_HALF] * 3,
        density=300.0,
        rgba=[0.9, 0.5, 0.1, 1.0],
        contype=1,
        conaffinity=1,
        condim=4,
        friction=[1.0, 0.01, 0.001],
    )
    body.add_site(name=CUBE, size=[0.003] * 3)
