"""``DexHandEnv``: one task of the suite as a gymnasium env on the MuJoCo twin of the hand.

Tasks and their success rules are in :mod:`dexhand.tasks`. Observations:
``agent_pos`` (the joint positions, degrees, servo-ID order: the same numbers as
``observation.state`` recorded from ``dexhand_sim``), ``environment_state`` (24 numbers, see
:data:`ENV_STATE_LAYOUT`; 32 for the object tasks, whose drawn object, its shape, size and
pose, follows in :data:`OBJECT_STATE_LAYOUT`), and ``pixels`` = ``{camera: (H, W, 3) uint8}``
with ``obs_type="pixels_agent_pos"`` (``camera`` "front" by default, or "palm", "side"; maps to
``observation.images.<camera>``, the key a ``dexhand_sim`` recording with
``--robot.camera=<camera>`` has). Actions: joint targets in degrees, made safe by
the contract of :mod:`dexhand.robots.safety` exactly as ``dexhand_sim`` does (step limit from the
present position by default, joint limits, NaN/inf rejected). Episodes time out after
``max_episode_steps`` (gymnasium's TimeLimit; default 150 steps = 5 s at 30 Hz).
"""

from __future__ import annotations

from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from gymnasium import spaces  # noqa: E402
from gymnasium.envs.registration import register, registry  # noqa: E402

from dexhand.robots.model.hand_config import load_hand_config  # noqa: E402
from dexhand.robots.mujoco_headless import mujoco  # noqa: E402
from dexhand.robots.safety import check_finite, safe_command, validate_options  # noqa: E402
from dexhand.robots.sim.objects import (  # noqa: E402
    GRASP_DENSITY,
    PINCH_DENSITY,
    SHAPES,
    ObjectScene,
    SceneObject,
    add_object,
    object_env_state,
    sample_object,
    turn_fraction,
    turn_gravity,
)
from dexhand.robots.sim.outcome import task_met  # noqa: E402
from dexhand.robots.sim.scene import CUBE, CUBE_X, CUBE_Z, add_cube  # noqa: E402
from dexhand.robots.sim.sim_robot import (  # noqa: E402
    CAMERAS,
    DEFAULT_CAMERA,
    HandSim,
    build_scene_spec,
)
from dexhand.tasks import (  # noqa: E402
    EPISODE_STEPS,
    FPS,
    OBJECT_TASKS,
    PINCH_TASKS,
    TASKS,
    THUMB,
    get_task,
)

GYM_NAMESPACE = "DexHand"
ENV_STATE_DIM = 24
# The tasks of the one-hot (the suite before the object tasks; those name themselves below).
ONEHOT_TASKS = tuple(t for t in TASKS if t not in OBJECT_TASKS)
ENV_STATE_LAYOUT = {
    "fingertips": (0, 12),  # index, middle, ring, thumb tip positions, metres, palm frame
    "task_onehot": (12, 16),  # order of ONEHOT_TASKS (zeros for an object task)
    "object_pos": (16, 19),  # cube or object centre (zeros without an object)
    "object_quat": (19, 23),  # its orientation wxyz (1, 0, 0, 0 without an object)
    "turn": (23, 24),  # fraction of the hand's turn done (hold_cube, object tasks), 0..1
}
OBJECT_ENV_STATE_DIM = 32
OBJECT_STATE_LAYOUT = {
    "object_shape": (24, 27),  # one-hot, order of objects.SHAPES (cube, sphere, cylinder)
    "object_size": (27, 30),  # full extents along the object's own x, y, z, metres
    "object_task": (30, 32),  # one-hot, order of OBJECT_TASKS (grasp_hold, pinch_object)
}


def env_state_dim(task: str) -> int:
    """Length of ``environment_state`` for ``task``: 24, or 32 for an object task."""
    get_task(task)
    return OBJECT_ENV_STATE_DIM if task in OBJECT_TASKS else ENV_STATE_DIM


def decode_object(env_state: np.ndarray) -> SceneObject:
    """The object an object task's ``environment_state`` describes (what its expert sees)."""
    v = np.asarray(env_state, dtype=float).reshape(-1)
    if v.shape != (OBJECT_ENV_STATE_DIM,):
        raise ValueError(
            f"an object task's env state has {OBJECT_ENV_STATE_DIM} numbers, got {v.shape}"
        )
    (p0, p1), (q0, q1) = ENV_STATE_LAYOUT["object_pos"], ENV_STATE_LAYOUT["object_quat"]
    (s0, s1), (z0, z1) = OBJECT_STATE_LAYOUT["object_shape"], OBJECT_STATE_LAYOUT["object_size"]
    t0, t1 = OBJECT_STATE_LAYOUT["object_task"]
    quat = v[q0:q1] / np.linalg.norm(v[q0:q1])
    held = OBJECT_TASKS[int(np.argmax(v[t0:t1]))] == "pinch_object"  # a steel cube held out
    shape = SHAPES[int(np.argmax(v[s0:s1]))]
    density = PINCH_DENSITY if held else GRASP_DENSITY
    size, pos = tuple(map(float, v[z0:z1])), tuple(map(float, v[p0:p1]))
    return SceneObject(shape, size, pos, tuple(map(float, quat)), held, None, density)


def gym_id(task: str) -> str:
    return f"{GYM_NAMESPACE}/{task}-v0"


class DexHandEnv(gym.Env):
    """One task of the suite; see the module docstring for spaces, reward and success."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": FPS}

    def __init__(
        self,
        task: str = "pinch_index",
        obs_type: str = "state",
        render_mode: str | None = "rgb_array",
        observation_width: int = 128,
        observation_height: int = 96,
        visualization_width: int = 320,
        visualization_height: int = 240,
        hand_config: str | Path | None = None,
        max_relative_target: float | None = 20.0,
        step_reference: str = "present_position",
        init_noise_deg: float = 2.0,
        terminate_on_success: bool = True,
        camera: str = DEFAULT_CAMERA,
    ):
        self.task_spec = get_task(task)
        if obs_type not in ("state", "pixels_agent_pos"):
            raise ValueError(f"obs_type must be 'state' or 'pixels_agent_pos', got {obs_type!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        validate_options(max_relative_target, step_reference, "env")
        if camera not in CAMERAS:
            raise ValueError(f"camera must be one of {list(CAMERAS)}, got {camera!r}")
        if not init_noise_deg >= 0:
            raise ValueError(f"init_noise_deg must be >= 0, got {init_noise_deg}")
        sizes = (observation_width, observation_height, visualization_width, visualization_height)
        if min(sizes) < 1:
            raise ValueError(f"image sizes must be positive, got {sizes}")
        self.task = task
        self.task_description = self.task_spec.description
        self.obs_type = obs_type
        self.camera = camera  # the one rendered into the observation (``pixels``)
        self.render_mode = render_mode
        self.obs_size = (observation_width, observation_height)
        self.vis_size = (visualization_width, visualization_height)
        self.max_relative_target = max_relative_target
        self.step_reference = step_reference
        self.init_noise_deg = init_noise_deg
        self.terminate_on_success = terminate_on_success
        self.hand = load_hand_config(hand_config)
        self.joint_names = self.hand.joint_names
        self.n_joints = len(self.joint_names)
        self.lower_deg = np.degrees(self.hand.lower)
        self.upper_deg = np.degrees(self.hand.upper)
        scene = self.task_spec.scene
        customize = {"cube": add_cube, "grasp": add_object, "pinch": add_object}.get(scene)
        spec = build_scene_spec(self.hand, gravity="palm_up", customize=customize)
        self.sim = HandSim(self.hand, control_hz=FPS, spec=spec)
        m = self.sim.model
        has_cube = scene == "cube"
        self._cube_body = m.body(CUBE).id if has_cube else -1
        self._cube_geom = m.geom(CUBE).id if has_cube else -1
        chains = [c.name for c in self.hand.chains]
        self.objects = ObjectScene(m, self.sim.data, chains) if customize is add_object else None
        self.scene_object: SceneObject | None = None  # the object of the current episode
        n_onehot = ENV_STATE_LAYOUT["task_onehot"][1] - ENV_STATE_LAYOUT["task_onehot"][0]
        self._onehot = np.zeros(n_onehot)
        if task in ONEHOT_TASKS:
            self._onehot[ONEHOT_TASKS.index(task)] = 1.0
        self._pair = None
        self._others: list[int] = []
        finger = self.task_spec.finger
        if finger is not None:
            names = [c.name for c in self.hand.chains]
            self._pair = (names.index(finger), names.index(THUMB))
            self._others = [names.index(f) for f in PINCH_TASKS.values() if f != finger]

        lo = self.lower_deg.astype(np.float32)
        hi = self.upper_deg.astype(np.float32)
        self.action_space = spaces.Box(lo, hi, (self.n_joints,), np.float32)
        obs_spaces: dict[str, spaces.Space] = {
            "agent_pos": spaces.Box(lo, hi, (self.n_joints,), np.float32),
            "environment_state": spaces.Box(-np.inf, np.inf, (env_state_dim(task),), np.float32),
        }
        if obs_type == "pixels_agent_pos":
            w, h = self.obs_size
            obs_spaces["pixels"] = spaces.Dict({camera: spaces.Box(0, 255, (h, w, 3), np.uint8)})
        self.observation_space = spaces.Dict(obs_spaces)
        self._steps = 0
        self._held = 0
        self._cube_start = np.zeros(3)

    # -- state

    def _cube_pose(self) -> tuple[np.ndarray, np.ndarray]:
        if self.objects is not None:
            return self.objects.pose()
        if self._cube_body < 0:
            return np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
        d = self.sim.data
        return d.xpos[self._cube_body].copy(), d.xquat[self._cube_body].copy()

    def _turn_fraction(self) -> float:
        if self.task_spec.scene is None:
            return 0.0
        return turn_fraction(self._steps)

    def _set_gravity(self) -> None:
        """The episode schedule: the hand's turn (and the let-go of a held object)."""
        if self.objects is not None:
            self.objects.apply_schedule(self._steps)
        else:
            self.sim.model.opt.gravity[:] = turn_gravity(self._turn_fraction())

    def _env_state(self) -> np.ndarray:
        pos, quat = self._cube_pose()
        if self.objects is not None:
            turn = self._turn_fraction()
            return object_env_state(
                self.sim.tips(), (pos, quat), turn, self.scene_object, self.task
            )
        parts = [self.sim.tips().ravel(), self._onehot, pos, quat, [self._turn_fraction()]]
        return np.concatenate(parts).astype(np.float32)

    def _obs(self) -> dict[str, Any]:
        obs: dict[str, Any] = {
            "agent_pos": np.degrees(self.sim.q).astype(np.float32),
            "environment_state": self._env_state(),
        }
        if self.obs_type == "pixels_agent_pos":
            w, h = self.obs_size
            obs["pixels"] = {self.camera: self.sim.render(w, h, self.camera)}
        return obs

    def pinch_distance(self) -> float:
        """Distance (m) between the task's fingertip and the thumb tip."""
        if self._pair is None:
            raise ValueError(f"task {self.task!r} is not a pinch task")
        tips = self.sim.tips()
        return float(np.linalg.norm(tips[self._pair[0]] - tips[self._pair[1]]))

    def other_distances(self) -> np.ndarray:
        """Distances (m) from the thumb tip to the fingertips that must stay out of the pinch."""
        if self._pair is None:
            raise ValueError(f"task {self.task!r} is not a pinch task")
        tips = self.sim.tips()
        return np.linalg.norm(tips[self._others] - tips[self._pair[1]], axis=1)

    def cube_drift(self) -> float:
        """Distance (m) of the cube (the object) from where the episode put it."""
        return float(np.linalg.norm(self._cube_pose()[0] - self._cube_start))

    def _cube_contacts(self) -> int:
        """Number of chains (fingers and thumb) touching the cube (the object)."""
        if self.objects is not None:
            return len(self.objects.touching())
        d, m = self.sim.data, self.sim.model
        touching = set()
        for k in range(d.ncon):
            g1, g2 = d.contact[k].geom1, d.contact[k].geom2
            if self._cube_geom in (g1, g2):
                other = m.geom(g2 if g1 == self._cube_geom else g1).name
                touching.add(other.split("_")[0])
        return len(touching & {c.name for c in self.hand.chains})

    def _evaluate(self) -> tuple[float, bool]:
        """(reward, condition met this step)."""
        threshold = self.task_spec.success_m
        if self._pair is not None:
            dist = self.pinch_distance()
            wrong = bool(np.any(self.other_distances() <= threshold))
            reward = float(1.0 - np.tanh(dist / 0.05)) - 0.5 * wrong
            return reward, dist <= threshold and not wrong
        drift = self.cube_drift()
        kept = 0.5 * float(1.0 - np.tanh(drift / 0.05))
        if self.objects is None:  # hold_cube: the cube of the env's own scene
            turned = self._turn_fraction() >= 1.0
            contact = self._cube_contacts() / len(self.hand.chains)
            return 0.5 * contact + kept, turned and drift <= threshold
        touching = self.objects.touching()
        met = task_met(self.scene_object, self._steps, drift, touching, threshold)
        if self.task_spec.scene == "pinch":
            pinched = {self.scene_object.finger, THUMB}
            return kept + 0.25 * len(touching & pinched) - 0.25 * len(touching - pinched), met
        return 0.5 * len(touching) / len(self.hand.chains) + kept, met

    # -- gym API

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        noise = self.np_random.uniform(-1.0, 1.0, self.n_joints) * self.init_noise_deg
        q0 = np.clip(noise, self.lower_deg, self.upper_deg)
        self._steps = 0
        self._held = 0
        self._set_gravity()
        self.sim.reset(np.radians(q0))
        if self.objects is not None:
            # The scene's own seed: the episode's seed, or drawn from the env's generator.
            scene_seed = seed if seed is not None else int(self.np_random.integers(2**31 - 1))
            self.scene_object = sample_object(self.task_spec.scene, scene_seed)
            self.objects.place(self.scene_object)
            self._cube_start = self.objects.start
        if self._cube_body >= 0:
            jitter = self.np_random.uniform(-0.004, 0.004, 2)
            adr = self.sim.model.joint(CUBE).qposadr[0]
            self.sim.data.qpos[adr : adr + 3] = [CUBE_X, jitter[0], CUBE_Z + jitter[1]]
            self.sim.data.qpos[adr + 3 : adr + 7] = [1.0, 0.0, 0.0, 0.0]
            mujoco.mj_forward(self.sim.model, self.sim.data)
            self._cube_start = self._cube_pose()[0]
        return self._obs(), {"is_success": False, "task": self.task}

    def _reference_deg(self) -> np.ndarray:
        """The step limit's reference (``step_reference``), degrees."""
        if self.step_reference == "present_position":
            return np.degrees(self.sim.q)
        return np.degrees(self.sim.target)

    def step(self, action: np.ndarray):
        action = np.asarray(action, dtype=float).reshape(-1)
        if action.shape != (self.n_joints,):
            raise ValueError(
                f"expected an action of {self.n_joints} joint targets, got {action.shape}"
            )
        check_finite(action, self.joint_names)
        sent = safe_command(
            action, self._reference_deg(), self.lower_deg, self.upper_deg, self.max_relative_target
        )
        self.sim.set_target(np.radians(sent))
        self._steps += 1
        self._set_gravity()
        self.sim.tick()
        reward, met = self._evaluate()
        self._held = self._held + 1 if met else 0
        success = self._held >= self.task_spec.hold_steps
        terminated = bool(success and self.terminate_on_success)
        info = {"is_success": bool(success), "task": self.task}
        return self._obs(), reward, terminated, False, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        w, h = self.vis_size
        return self.sim.render(w, h, DEFAULT_CAMERA)

    def close(self) -> None:
        self.sim.close()


def register_gym_envs() -> None:
    """Register ``DexHand/<task>-v0`` for every task (idempotent)."""
    for task in TASKS:
        if gym_id(task) not in registry:
            register(
                id=gym_id(task),
                entry_point=f"{__name__}:DexHandEnv",
                max_episode_steps=EPISODE_STEPS,
                kwargs={"task": task},
            )
