"""``dexhand_sim``: the MuJoCo twin of the hand as a LeRobot robot.

Same observation and action keys as the servo-bus robot (``<joint>.pos`` in degrees, 16 joints
in servo-ID order) and the same safety contract (:mod:`dexhand.robots.safety`: joint-limit
clamp, per-tick maximum step, NaN/inf rejected before anything reaches the actuators). The
physics model is the hand's spec (:func:`dexhand.robots.model.export.build_hand_spec`, the
model the MJCF export saves, with the hand config's dynamics) inside the scene of
:mod:`dexhand.robots.sim.scene` (gravity, lights, cameras, objects).

One ``send_action`` is one control tick: the position targets are set and the physics advances
by ``1 / control_hz`` seconds, as fast as possible or paced to the wall clock (``realtime``).

``--robot.task=grasp_hold`` (or ``pinch_object``) builds that task's scene (the env's objects,
:mod:`dexhand.robots.sim.objects`) and runs its episode schedule tick by tick. Each episode
(index ``first_episode`` at ``connect``, then one more at every :meth:`DexHandSim.start_episode`,
which lerobot-record calls through :mod:`dexhand.robots.record_hook`) gets a new object,
seed ``scene_seed + episode index``, the env's for ``reset(seed=that)``. :class:`HandSim` and
the safety contract are shared with :mod:`dexhand.envs`: recording and evaluation see the
same dynamics.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np  # noqa: E402
from lerobot.robots import Robot, RobotConfig  # noqa: E402
from lerobot.utils.decorators import check_if_already_connected, check_if_not_connected

from dexhand.errors import require_at_least  # noqa: E402
from dexhand.robots import record_hook  # noqa: E402
from dexhand.robots.model.hand_config import HandConfig, load_hand_config  # noqa: E402
from dexhand.robots.mujoco_headless import mujoco  # noqa: E402
from dexhand.robots.safety import action_targets, safe_command, validate_options  # noqa: E402
from dexhand.robots.sim import objects, outcome  # noqa: E402
from dexhand.robots.sim.camera import SimCamera  # noqa: E402
from dexhand.robots.sim.scene import (  # noqa: E402, F401 (re-exported for the env and configs)
    CAMERAS,
    DEFAULT_CAMERA,
    GRAVITY,
    build_scene_spec,
)
from dexhand.tasks import OBJECT_TASKS  # noqa: E402

# Stated tracking tolerance: a pose reached by a contact-free move and held for TRACKING_SETTLE_S
# is followed to within this on every joint (measured 0.07-0.19 degrees, gravity palm up).
TRACKING_TOL_DEG = 0.5
TRACKING_SETTLE_S = 0.5


class HandSim:
    """The hand in MuJoCo: joint state and position targets in config order, in radians."""

    def __init__(
        self,
        config: HandConfig,
        *,
        control_hz: float = 30.0,
        spec: mujoco.MjSpec | None = None,
        gravity: str = "palm_up",
    ):
        if not (control_hz > 0 and math.isfinite(control_hz)):
            raise ValueError(f"control_hz must be a positive number, got {control_hz!r}")
        self.config = config
        self.names = config.joint_names
        spec = spec if spec is not None else build_scene_spec(config, gravity=gravity)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.control_hz = float(control_hz)
        # The control period in an integer number of steps no longer than the model's own.
        max_step = self.model.opt.timestep
        self.n_substeps = max(1, math.ceil(1.0 / (control_hz * max_step) - 1e-9))
        self.model.opt.timestep = 1.0 / (control_hz * self.n_substeps)
        m = self.model
        self.qadr = np.array([m.joint(n).qposadr[0] for n in self.names])
        self.dofadr = np.array([m.joint(n).dofadr[0] for n in self.names])
        self.act = np.array([m.actuator(n).id for n in self.names])
        self.tip_names = [f"{c.name}_tip" for c in config.chains]
        self.tip_sites = np.array([m.site(n).id for n in self.tip_names])
        self.lower = config.lower.copy()
        self.upper = config.upper.copy()
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self.reset()

    @property
    def dt(self) -> float:
        """Seconds of simulated time per control tick."""
        return self.n_substeps * self.model.opt.timestep

    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(self, q: np.ndarray | None = None) -> None:
        """Rest at ``q`` (radians, clamped to the limits; default the open hand, all zeros)."""
        mujoco.mj_resetData(self.model, self.data)
        q = np.zeros(len(self.names)) if q is None else np.asarray(q, dtype=float)
        q = np.clip(q, self.lower, self.upper)
        self.data.qpos[self.qadr] = q
        self.data.ctrl[self.act] = q
        mujoco.mj_forward(self.model, self.data)

    @property
    def q(self) -> np.ndarray:
        return self.data.qpos[self.qadr].copy()

    @property
    def qdot(self) -> np.ndarray:
        return self.data.qvel[self.dofadr].copy()

    @property
    def target(self) -> np.ndarray:
        return self.data.ctrl[self.act].copy()

    def set_target(self, q: np.ndarray) -> None:
        """Position targets in radians; the caller has already made them safe."""
        q = np.asarray(q, dtype=float)
        if q.shape != (len(self.names),) or not np.all(np.isfinite(q)):
            raise ValueError(f"expected {len(self.names)} finite targets, got {q!r}")
        self.data.ctrl[self.act] = q

    def tick(self) -> None:
        """Advance the physics by one control period."""
        mujoco.mj_step(self.model, self.data, nstep=self.n_substeps)

    def tips(self) -> np.ndarray:
        """Fingertip site positions (4, 3) in metres, chain order (index, middle, ring, thumb)."""
        return self.data.site_xpos[self.tip_sites].copy()

    def render(self, width: int, height: int, camera: str = DEFAULT_CAMERA) -> np.ndarray:
        """An RGB image (height, width, 3) uint8 (needs MUJOCO_GL=egl or osmesa when headless)."""
        key = (width, height)
        if key not in self._renderers:
            self._renderers[key] = mujoco.Renderer(self.model, height, width)
        renderer = self._renderers[key]
        renderer.update_scene(self.data, camera=camera)
        return renderer.render().copy()

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()


# ------------------------------------------------------------------------------------ robot


@RobotConfig.register_subclass("dexhand_sim")
@dataclass(kw_only=True)
class DexHandSimConfig(RobotConfig):
    """Configuration of the simulated hand (``--robot.type=dexhand_sim``)."""

    # Hand description (default: the packaged configs/hand/dexhand.yaml) and sign convention.
    hand_config: Path | None = None
    convention: str | None = None
    # Control ticks per second of simulated time; one send_action is one tick. Use the
    # recording's --dataset.fps so that a recorded episode has the simulated time it claims.
    control_hz: float = 30.0
    # True: pace ticks to the wall clock; False: as fast as possible.
    realtime: bool = False
    # Safety (dexhand.robots.safety): largest change of a joint target per tick, degrees (None:
    # no step limit), counted from the present position by default (or "previous_goal").
    max_relative_target: float | None = 20.0
    step_reference: str = "present_position"
    # Name of a scene camera to render into the observation ("front", "side"), or None.
    camera: str | None = None
    camera_width: int = 128
    camera_height: int = 96
    gravity: str = "palm_up"
    # An object task whose scene to build ("grasp_hold", "pinch_object"), or None (the hand
    # alone); its object is redrawn per episode with seed scene_seed + episode index.
    task: str | None = None
    scene_seed: int = 0
    # Index of the first episode after connect (a shard of a recording starts at its range).
    first_episode: int = 0

    def __post_init__(self):
        super().__post_init__()
        validate_options(self.max_relative_target, self.step_reference, "robot")
        if not (self.control_hz > 0 and math.isfinite(self.control_hz)):
            raise ValueError(f"control_hz must be a positive number, got {self.control_hz}")
        if self.camera is not None and self.camera not in CAMERAS:
            raise ValueError(f"camera {self.camera!r} is not one of {list(CAMERAS)}")
        require_at_least("first_episode", self.first_episode, 0)
        if self.camera_width < 1 or self.camera_height < 1:
            raise ValueError(
                f"camera size must be positive, got {self.camera_width}x{self.camera_height}"
            )
        if self.gravity not in GRAVITY:
            raise ValueError(f"gravity {self.gravity!r} is not one of {sorted(GRAVITY)}")
        if self.task is not None and self.task not in OBJECT_TASKS:
            raise ValueError(
                f"task {self.task!r} has no dexhand_sim scene; use one of {list(OBJECT_TASKS)}"
            )
        if self.task is not None and self.gravity != "palm_up":
            raise ValueError(f"task {self.task!r} starts palm up; gravity must be 'palm_up'")


class DexHandSim(Robot):
    """The simulated hand; observation and action are ``<joint>.pos`` in degrees."""

    config_class = DexHandSimConfig
    name = "dexhand_sim"

    def __init__(self, config: DexHandSimConfig):
        super().__init__(config)
        self.config = config
        self.hand = load_hand_config(config.hand_config, config.convention)
        self.joint_names = self.hand.joint_names
        self.lower_deg = np.degrees(self.hand.lower)
        self.upper_deg = np.degrees(self.hand.upper)
        self.sim: HandSim | None = None
        self.scene: objects.ObjectScene | None = None
        self.scene_object: objects.SceneObject | None = None  # the current episode's object
        self.episode_index = -1  # episodes started since connect
        self.episode_step = 0  # ticks since the current episode started
        # the task's success rule over the episode, recorded as next.success (sim/outcome.py)
        self.outcome = outcome.EpisodeOutcome(config.task) if config.task is not None else None
        self._wall_start = 0.0
        self._sim_start = 0.0
        self.cameras: dict[str, SimCamera] = {}
        if config.camera is not None:
            self.cameras[config.camera] = SimCamera(
                lambda: self.sim,
                config.camera,
                config.camera_width,
                config.camera_height,
                config.control_hz,
            )

    @cached_property
    def _motors_ft(self) -> dict[str, type]:
        return {f"{n}.pos": float for n in self.joint_names}

    @property
    def observation_features(self) -> dict[str, Any]:
        cams = {k: (c.height, c.width, 3) for k, c in self.cameras.items()}
        return {**self._motors_ft, **cams}

    @property
    def action_features(self) -> dict[str, type]:
        return self._motors_ft

    @property
    def recorded_features(self) -> dict[str, dict[str, Any]]:
        """Dataset features lerobot-record adds for this robot (dexhand.lerobot_compat): the
        frame's outcome in an object task."""
        return dict(outcome.FEATURES) if self.outcome is not None else {}

    def recorded_frame(self) -> dict[str, Any]:
        """This frame's values of :attr:`recorded_features` (after its action's tick)."""
        return self.outcome.frame() if self.outcome is not None else {}

    @property
    def is_connected(self) -> bool:
        return self.sim is not None

    @property
    def is_calibrated(self) -> bool:
        return True  # the model's joint angles are the hand's joint angles

    def calibrate(self) -> None:
        """Nothing to calibrate in simulation."""

    def configure(self) -> None:
        """Gains and force limits live in the model; nothing to write."""

    @check_if_already_connected
    def connect(self, calibrate: bool = True) -> None:
        spec = None
        if self.config.task is not None:
            spec = build_scene_spec(self.hand, gravity="palm_up", customize=objects.add_object)
        self.sim = HandSim(
            self.hand, control_hz=self.config.control_hz, gravity=self.config.gravity, spec=spec
        )
        if self.config.task is not None:
            chains = [c.name for c in self.hand.chains]
            self.scene = objects.ObjectScene(self.sim.model, self.sim.data, chains)
            self.episode_index = self.config.first_episode - 1
            self.start_episode()
            record_hook.install()
        self._sync_clock()
        self.configure()

    def start_episode(self) -> objects.SceneObject | None:
        """Start the next episode: open hand at rest, palm up, a new object (seed
        ``scene_seed + episode index``). Idempotent at an episode's start (no tick yet), so
        that ``connect`` and the recorder's first call make one episode, not two."""
        if self.sim is None:
            raise RuntimeError("dexhand_sim is not connected")
        if self.scene is None:
            return None
        if self.scene_object is not None and self.episode_step == 0:
            return self.scene_object
        self.episode_index += 1
        self.episode_step = 0
        self.outcome.start()
        kind = "grasp" if self.config.task == "grasp_hold" else "pinch"
        self.scene_object = objects.sample_object(kind, self.config.scene_seed + self.episode_index)
        self.sim.reset()
        self.scene.apply_schedule(0)
        self.scene.place(self.scene_object)
        self._sync_clock()
        return self.scene_object

    def environment_state(self) -> np.ndarray:
        """The env's ``environment_state`` of this episode so far (32 numbers; a scripted
        teleoperator reads the object from it). Not an observation feature: lerobot-record
        would fold its floats into the 16-joint ``observation.state``."""
        if self.scene is None:
            raise RuntimeError("environment_state needs --robot.task (an object scene)")
        turn = objects.turn_fraction(self.episode_step)
        pose = self.scene.pose()
        return objects.object_env_state(
            self.sim.tips(), pose, turn, self.scene_object, self.config.task
        )

    def _sync_clock(self) -> None:
        self._wall_start = time.perf_counter()
        self._sim_start = self.sim.time if self.sim is not None else 0.0

    @check_if_not_connected
    def get_observation(self) -> dict[str, Any]:
        q = np.degrees(self.sim.q)
        names = self.joint_names
        obs: dict[str, Any] = {f"{n}.pos": float(v) for n, v in zip(names, q, strict=True)}
        for key, cam in self.cameras.items():
            obs[key] = cam.read()
        return obs

    def _parse_action(self, action: dict[str, Any]) -> np.ndarray:
        """Targets in degrees; joints missing from ``action`` keep their current target."""
        return action_targets(action, self.joint_names, np.degrees(self.sim.target))

    @check_if_not_connected
    def send_action(self, action: dict[str, Any]) -> dict[str, float]:
        """Clamp, step-limit and apply the targets, advance one tick; return what was sent."""
        target = self._parse_action(action)
        if self.config.step_reference == "present_position":
            reference = np.degrees(self.sim.q)
        else:  # "previous_goal": the target set by the last tick
            reference = np.degrees(self.sim.target)
        sent = safe_command(
            target, reference, self.lower_deg, self.upper_deg, self.config.max_relative_target
        )
        self.sim.set_target(np.radians(sent))
        if self.scene is not None:
            self.episode_step += 1
            self.scene.apply_schedule(self.episode_step)
        self.sim.tick()
        if self.scene is not None:
            self.outcome.update(self.scene, self.scene_object, self.episode_step)
        if self.config.realtime:
            self._pace()
        return {f"{n}.pos": float(v) for n, v in zip(self.joint_names, sent, strict=True)}

    def _pace(self) -> None:
        """Sleep until wall time catches up with simulated time; resync after a long stall."""
        ahead = (self.sim.time - self._sim_start) - (time.perf_counter() - self._wall_start)
        if ahead > 0:
            time.sleep(ahead)
        elif ahead < -0.25:  # the caller stalled: do not burst to catch up
            self._sync_clock()

    def reset(self, q_deg: Sequence[float] | None = None) -> None:
        """Put the hand at rest at ``q_deg`` (default: open hand)."""
        if self.sim is None:
            raise RuntimeError("dexhand_sim is not connected")
        self.sim.reset(None if q_deg is None else np.radians(np.asarray(q_deg, float)))
        self._sync_clock()

    @check_if_not_connected
    def disconnect(self) -> None:
        self.sim.close()
        self.sim = None
        self.scene = None
        self.scene_object = None
