"""What a simulated scene adds around the hand: gravity, lights, cameras and objects.

The hand itself, with its dynamics, is :func:`dexhand.robots.model.export.build_hand_spec` (the
spec the MJCF export saves); this module only adds what a scene adds, like MuJoCo Menagerie's
``scene.xml`` around a ``hand.xml``. There is no floor: the hand is fixed in space, and a cube
it drops falls freely (the task suite measures how far).
"""

from __future__ import annotations

from collections.abc import Callable

from dexhand.robots.model.export import build_hand_spec  # noqa: E402
from dexhand.robots.model.hand_config import HandConfig  # noqa: E402
from dexhand.robots.mujoco_headless import mujoco  # noqa: E402

# Gravity in palm coordinates. "palm_up": the palm normal (+x) points up, so an object can rest
# on the palm; "fingers_up": the MJCF's own frame (world z = palm z).
GRAVITY = {"palm_up": (-9.81, 0.0, 0.0), "fingers_up": (0.0, 0.0, -9.81), "zero": (0.0, 0.0, 0.0)}
DEFAULT_CAMERA = "front"
# "palm": a close-up of the palm, where the object tasks put their object (3x the pixels on it).
CAMERAS = (DEFAULT_CAMERA, "side", "palm")


def add_hand_scene(spec: mujoco.MjSpec, gravity: str = "palm_up") -> None:
    """Gravity, offscreen buffer, sky, the three cameras and two lights around the hand."""
    if gravity not in GRAVITY:
        raise ValueError(f"gravity {gravity!r} is not one of {sorted(GRAVITY)}")
    spec.option.gravity = GRAVITY[gravity]
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    # Without a GPU, EGL renders in software: shadows and multisampling made a 128x96 frame
    # take 250 ms here; without them it takes 11-15 ms.
    spec.visual.quality.offsamples = 0
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.55, 0.65, 0.8],
        rgb2=[0.1, 0.12, 0.18],
        width=256,
        height=1536,
    )
    world = spec.worldbody
    # front and side frame the open hand (about 0.3 m tall, thumb out to +y) with some margin.
    # "front" looks at the palm side (from +x), image right = thumb side (+y), image up = +z.
    world.add_camera(
        name=DEFAULT_CAMERA, pos=[0.45, 0.05, 0.14], fovy=45.0, xyaxes=[0, 1, 0, 0, 0, 1]
    )
    world.add_camera(name="side", pos=[0.03, -0.42, 0.14], fovy=45.0, xyaxes=[1, 0, 0, 0, 0, 1])
    # "palm" frames the palm and the finger roots (about 0.22 x 0.17 m): at 128x96 an object
    # of the grasp tasks (10-60 mm) spans 6-35 pixels instead of 3-15 in "front".
    world.add_camera(name="palm", pos=[0.2, 0.01, 0.07], fovy=45.0, xyaxes=[0, 1, 0, 0, 0, 1])
    directional = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    world.add_light(name="key", pos=[0.6, 0.2, 0.5], dir=[-0.7, -0.2, -0.5], type=directional)
    world.add_light(
        name="fill",
        pos=[0.3, -0.4, 0.3],
        dir=[-0.4, 0.7, -0.3],
        type=directional,
        diffuse=[0.4, 0.4, 0.4],
    )
    for light in spec.lights:
        light.castshadow = False


def build_scene_spec(
    config: HandConfig,
    *,
    gravity: str = "palm_up",
    customize: Callable[[mujoco.MjSpec], None] | None = None,
) -> mujoco.MjSpec:
    """The hand's spec with the scene around it, editable: ``customize`` may add objects."""
    spec = build_hand_spec(config)
    add_hand_scene(spec, gravity)
    if customize is not None:
        customize(spec)
    return spec


# ---------------------------------------------------------------------------------- objects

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
