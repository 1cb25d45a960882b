"""``dexhand``: the simulated task suite, a gymnasium env on MuJoCo registered for lerobot-eval.

Tasks (``--env.task=``; several may be given comma-separated, one lerobot-eval suite each):

* ``pinch_index``, ``pinch_middle``, ``pinch_ring``: from an open hand, bring that fingertip and
  the thumb tip together and hold. The pinch is "made" when the two tip sites (the end points
  of the distal links, whose capsules end one radius short of them) are within
  ``PINCH_THRESHOLD_M`` (20 mm, a little more than one capsule diameter, so a side-by-side
  touch counts) and no other fingertip is that close to the thumb tip (a pinch that also
  takes a neighbouring finger is the paper's ambiguous-gesture error and does not count).
  Success: made for ``HOLD_STEPS`` consecutive steps.
* ``hold_cube``: a 40 mm cube rests on the upturned palm; after ``FLIP_START`` steps the hand is
  turned over (gravity rotates by 180 degrees about the palm's y axis over ``FLIP_STEPS``,
  through fingers-down, to palm-down). Success: the cube is still in the hand (within
  ``HOLD_RADIUS_M`` of the palm point it started at) for ``HOLD_STEPS`` steps after the turn.
  An open hand drops it; curled fingers cage it.

Observations: ``agent_pos`` (16 joint positions, degrees, servo-ID order: the same numbers as
``observation.state`` recorded from ``dexhand_sim``), ``environment_state`` (24 numbers, see
:data:`ENV_STATE_LAYOUT`), and ``pixels`` = ``{"front": (H, W, 3) uint8}`` with
``obs_type="pixels_agent_pos"`` (maps to ``observation.images.front``, the key a ``dexhand_sim``
recording with ``--robot.camera=front`` has). Actions: 16 joint targets in degrees, made safe
exactly as ``dexhand_sim`` does (limits, per-step maximum change, NaN/inf rejected). Episodes
time out after ``max_episode_steps`` (gymnasium's TimeLimit; default 150 steps = 5 s at 30 Hz).
"""

from __future__ import annotations

import os

if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; an explicit choice wins

from dataclasses import dataclass, field, replace  # noqa: E402
from functools import lru_cache  # noqa: E402
from typing import Any  # noqa: E402

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from gymnasium import spaces  # noqa: E402
from gymnasium.envs.registration import register, registry  # noqa: E402
from lerobot.configs import FeatureType, PolicyFeature  # noqa: E402
from lerobot.envs.configs import EnvConfig  # noqa: E402
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

from dexhand.robots.hand_config import HandConfig, load_hand_config  # noqa: E402
from dexhand.robots.kinematics import HandKinematics  # noqa: E402
from dexhand.robots.sim_robot import (  # noqa: E402
    DEFAULT_CAMERA,
    HandSim,
    build_scene_spec,
    check_finite,
    safe_command,
)

PINCH_TASKS = {"pinch_index": "index", "pinch_middle": "middle", "pinch_ring": "ring"}
TASKS = (*PINCH_TASKS, "hold_cube")
TASK_DESCRIPTIONS = {
    "pinch_index": "Pinch the index fingertip and the thumb tip together and hold.",
    "pinch_middle": "Pinch the middle fingertip and the thumb tip together and hold.",
    "pinch_ring": "Pinch the ring fingertip and the thumb tip together and hold.",
    "hold_cube": "Grasp the cube on the palm and keep holding it while the hand turns over.",
}
GYM_NAMESPACE = "DexHand"
FPS = 30
EPISODE_STEPS = 150
PINCH_THRESHOLD_M = 0.020
HOLD_STEPS = 10
FLIP_START = 45
FLIP_STEPS = 15
HOLD_RADIUS_M = 0.04
CUBE_HALF = 0.02
CUBE_X = 0.012 + CUBE_HALF  # resting on the palm face (the palm box is 12 mm half-thick)
CUBE_Z = 0.06  # over the upper palm, under the curled fingers
ENV_STATE_DIM = 24
ENV_STATE_LAYOUT = {
    "fingertips": (0, 12),  # index, middle, ring, thumb tip positions, metres, palm frame
    "task_onehot": (12, 16),  # order of TASKS
    "object_pos": (16, 19),  # cube centre (zeros without an object)
    "object_quat": (19, 23),  # cube orientation wxyz (1, 0, 0, 0 without an object)
    "turn": (23, 24),  # fraction of the hand's turn done (hold_cube), 0..1
}
N_JOINTS = 16


def gym_id(task: str) -> str:
    return f"{GYM_NAMESPACE}/{task}-v0"


def _check_task(task: str) -> None:
    if task not in TASKS:
        raise ValueError(f"unknown dexhand task {task!r}; tasks are {list(TASKS)}")


# ------------------------------------------------------------------------ scripted experts


@lru_cache(maxsize=16)
def _pinch_pose_cached(source: str, convention: str, finger: str) -> tuple[float, ...]:
    hand = load_hand_config(source, convention)
    return tuple(_solve_pinch(hand, finger))


def _solve_pinch(hand: HandConfig, finger: str, gap_m: float = 0.002) -> np.ndarray:
    """Joint angles (16, degrees) that bring ``finger``'s tip to within ``gap_m`` of the thumb's.

    Among the touching poses, the one closest to the open hand (weighted, abduction counted
    four times) is chosen: SLSQP from seeded random starts, the gap as an inequality constraint.
    """
    kin = HandKinematics(hand)
    names = [c.name for c in hand.chains]
    fi, ti = names.index(finger), names.index("thumb")
    f, t = kin.chains[fi], kin.chains[ti]
    lo = np.concatenate([f.lower, t.lower])
    hi = np.concatenate([f.upper, t.upper])
    weight = np.array([1.0, 4.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0])

    def gap(x: np.ndarray) -> tuple[float, np.ndarray]:
        ff, tf = f.frames(x[:4]), t.frames(x[4:])
        d = ff[4, :3, 3] - tf[4, :3, 3]
        grad = np.concatenate(
            [2 * d @ f.jacobian_from_frames(ff), -2 * d @ t.jacobian_from_frames(tf)]
        )
        return float(d @ d), grad

    tol = gap_m**2
    constraint = {"type": "ineq", "fun": lambda x: tol - gap(x)[0], "jac": lambda x: -gap(x)[1]}
    rng = np.random.default_rng(0)
    best = None
    for _ in range(12):
        res = minimize(
            lambda x: (float(weight @ (x * x)), 2 * weight * x),
            rng.uniform(lo, hi),
            jac=True,
            bounds=list(zip(lo, hi, strict=True)),
            constraints=[constraint],
            method="SLSQP",
        )
        if gap(res.x)[0] <= tol * 1.05 and (best is None or res.fun < best.fun):
            best = res
    if best is None:
        raise RuntimeError(f"no pose brings the {finger} tip to the thumb tip (check the palm)")
    q = np.zeros(N_JOINTS)
    q[4 * fi : 4 * fi + 4] = best.x[:4]
    q[4 * ti : 4 * ti + 4] = best.x[4:]
    return np.degrees(q)


def pinch_pose(hand: HandConfig, finger: str) -> np.ndarray:
    """The scripted pinch target (16 joint angles, degrees), other fingers open."""
    if finger not in ("index", "middle", "ring"):
        raise ValueError(f"finger must be index, middle or ring, got {finger!r}")
    return np.array(_pinch_pose_cached(hand.source, hand.convention, finger))


def thumb_gaps(q_deg: np.ndarray, hand: HandConfig | None = None) -> dict[str, float]:
    """Kinematic thumb-tip-to-fingertip distances (m) of a pose (16 degrees), per finger.

    The commanded-pose counterpart of the env's pinch test (``PINCH_THRESHOLD_M``): useful to
    check that a teleoperated or retargeted pose would count, without running the physics.
    """
    hand = hand or load_hand_config()
    q = np.radians(np.asarray(q_deg, dtype=float))
    if q.shape != (N_JOINTS,):
        raise ValueError(f"expected {N_JOINTS} joint angles, got shape {q.shape}")
    kin = HandKinematics(hand)
    tips = {c.spec.name: c.frames(q[4 * i : 4 * i + 4])[4, :3, 3] for i, c in enumerate(kin.chains)}
    return {f: float(np.linalg.norm(tips[f] - tips["thumb"])) for f in PINCH_TASKS.values()}


# Caging grasp over the cube (degrees per chain: mcp_flex, mcp_abd, pip, dip; thumb: cmc_abd,
# cmc_rot, mcp, ip). Chosen by a grid search in this scene over finger (mcp 40-80, pip 60-90,
# dip 30-90) and three thumb poses: this one kept the cube within 11 mm of its start through
# the turn (the thumb barely matters: the three fingers and the palm form the cage).
GRASP_FINGER = (60.0, 0.0, 90.0, 60.0)
GRASP_THUMB = (60.0, 20.0, 40.0, 30.0)


def grasp_pose(hand: HandConfig) -> np.ndarray:
    """The scripted hold_cube target (16 joint angles, degrees)."""
    q = np.concatenate([GRASP_FINGER if c.type == "finger" else GRASP_THUMB for c in hand.chains])
    return np.clip(q, np.degrees(hand.lower), np.degrees(hand.upper))


def task_goal(task: str, hand: HandConfig | None = None) -> np.ndarray:
    """The scripted target pose of a task (16 joint angles, degrees, servo-ID order)."""
    _check_task(task)
    hand = hand or load_hand_config()
    if task in PINCH_TASKS:
        return pinch_pose(hand, PINCH_TASKS[task])
    return grasp_pose(hand)


def expert_trajectory(
    task: str,
    n_steps: int = EPISODE_STEPS,
    start_deg: np.ndarray | None = None,
    ramp_steps: int = 20,
    hand: HandConfig | None = None,
) -> np.ndarray:
    """Joint targets (n_steps, 16), degrees: a smooth ramp from ``start_deg`` (default: the open
    hand) to the task's goal over ``ramp_steps`` steps, then the goal held."""
    if n_steps < 1 or ramp_steps < 1:
        raise ValueError(f"n_steps and ramp_steps must be >= 1, got {n_steps}, {ramp_steps}")
    goal = task_goal(task, hand)
    start = np.zeros(N_JOINTS) if start_deg is None else np.asarray(start_deg, dtype=float)
    if start.shape != (N_JOINTS,):
        raise ValueError(f"start_deg must have {N_JOINTS} joint angles, got shape {start.shape}")
    s = np.clip(np.arange(1, n_steps + 1) / ramp_steps, 0.0, 1.0)
    s = 0.5 - 0.5 * np.cos(np.pi * s)  # smooth start and stop
    return (1 - s)[:, None] * start + s[:, None] * goal


class ScriptedExpert:
    """A demonstrator: ramps from the first observed pose to the task's target pose, then holds.

    ``expert(obs) -> action`` (16 degrees, float32); call ``reset()`` at each episode start.
    """

    def __init__(self, task: str, hand: HandConfig | None = None, ramp_steps: int = 20):
        self.task = task
        self.hand = hand or load_hand_config()
        self.ramp_steps = max(1, ramp_steps)
        self.goal = task_goal(task, self.hand)
        self.reset()

    def reset(self) -> None:
        self._plan: np.ndarray | None = None
        self._step = 0

    def __call__(self, obs: dict[str, Any]) -> np.ndarray:
        if self._plan is None:
            start = np.asarray(obs["agent_pos"], dtype=float)
            self._plan = expert_trajectory(
                self.task, self.ramp_steps, start, self.ramp_steps, self.hand
            )
        action = self._plan[min(self._step, len(self._plan) - 1)]
        self._step += 1
        return action.astype(np.float32)


# ------------------------------------------------------------------------------------- env


def _add_cube(spec: mujoco.MjSpec) -> None:
    body = spec.worldbody.add_body(name="cube", pos=[CUBE_X, 0.0, CUBE_Z])
    body.add_freejoint(name="cube")
    body.add_geom(
        name="cube",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[CUBE_HALF] * 3,
        density=300.0,
        rgba=[0.9, 0.5, 0.1, 1.0],
        contype=1,
        conaffinity=1,
        condim=4,
        friction=[1.0, 0.01, 0.001],
    )
    body.add_site(name="cube", size=[0.003] * 3)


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
        hand_config: str | None = None,
        max_relative_target: float | None = 20.0,
        init_noise_deg: float = 2.0,
        terminate_on_success: bool = True,
    ):
        _check_task(task)
        if obs_type not in ("state", "pixels_agent_pos"):
            raise ValueError(f"obs_type must be 'state' or 'pixels_agent_pos', got {obs_type!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        if max_relative_target is not None and not max_relative_target > 0:
            raise ValueError(f"max_relative_target must be > 0 or None, got {max_relative_target}")
        if not init_noise_deg >= 0:
            raise ValueError(f"init_noise_deg must be >= 0, got {init_noise_deg}")
        sizes = (observation_width, observation_height, visualization_width, visualization_height)
        if min(sizes) < 1:
            raise ValueError(f"image sizes must be positive, got {sizes}")
        self.task = task
        self.task_description = TASK_DESCRIPTIONS[task]
        self.obs_type = obs_type
        self.render_mode = render_mode
        self.obs_size = (observation_width, observation_height)
        self.vis_size = (visualization_width, visualization_height)
        self.max_relative_target = max_relative_target
        self.init_noise_deg = init_noise_deg
        self.terminate_on_success = terminate_on_success
        self.hand = load_hand_config(hand_config)
        self.joint_names = self.hand.joint_names
        self.lower_deg = np.degrees(self.hand.lower)
        self.upper_deg = np.degrees(self.hand.upper)
        customize = _add_cube if task == "hold_cube" else None
        spec = build_scene_spec(self.hand, gravity="palm_up", customize=customize)
        self.sim = HandSim(self.hand, control_hz=FPS, spec=spec)
        m = self.sim.model
        self._cube_body = m.body("cube").id if task == "hold_cube" else -1
        self._cube_geom = m.geom("cube").id if task == "hold_cube" else -1
        self._onehot = np.eye(len(TASKS))[TASKS.index(task)]
        self._pair = None
        self._others: list[int] = []
        if task in PINCH_TASKS:
            names = [c.name for c in self.hand.chains]
            self._pair = (names.index(PINCH_TASKS[task]), names.index("thumb"))
            self._others = [names.index(f) for f in PINCH_TASKS.values() if f != PINCH_TASKS[task]]

        lo = self.lower_deg.astype(np.float32)
        hi = self.upper_deg.astype(np.float32)
        self.action_space = spaces.Box(lo, hi, (N_JOINTS,), np.float32)
        obs_spaces: dict[str, spaces.Space] = {
            "agent_pos": spaces.Box(lo, hi, (N_JOINTS,), np.float32),
            "environment_state": spaces.Box(-np.inf, np.inf, (ENV_STATE_DIM,), np.float32),
        }
        if obs_type == "pixels_agent_pos":
            w, h = self.obs_size
            obs_spaces["pixels"] = spaces.Dict(
                {DEFAULT_CAMERA: spaces.Box(0, 255, (h, w, 3), np.uint8)}
            )
        self.observation_space = spaces.Dict(obs_spaces)
        self._steps = 0
        self._held = 0
        self._cube_start = np.zeros(3)

    # -- state

    def _cube_pose(self) -> tuple[np.ndarray, np.ndarray]:
        if self._cube_body < 0:
            return np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
        d = self.sim.data
        return d.xpos[self._cube_body].copy(), d.xquat[self._cube_body].copy()

    def _turn_fraction(self) -> float:
        if self.task != "hold_cube":
            return 0.0
        return float(np.clip((self._steps - FLIP_START) / FLIP_STEPS, 0.0, 1.0))

    def _set_gravity(self) -> None:
        # Palm up -> fingers down -> palm down: the cube slides toward the curled fingers, not
        # out through the open wrist side of the hand.
        theta = np.pi * self._turn_fraction()
        self.sim.model.opt.gravity[:] = 9.81 * np.array([-np.cos(theta), 0.0, np.sin(theta)])

    def _env_state(self) -> np.ndarray:
        pos, quat = self._cube_pose()
        parts = [self.sim.tips().ravel(), self._onehot, pos, quat, [self._turn_fraction()]]
        return np.concatenate(parts).astype(np.float32)

    def _obs(self) -> dict[str, Any]:
        obs: dict[str, Any] = {
            "agent_pos": np.degrees(self.sim.q).astype(np.float32),
            "environment_state": self._env_state(),
        }
        if self.obs_type == "pixels_agent_pos":
            w, h = self.obs_size
            obs["pixels"] = {DEFAULT_CAMERA: self.sim.render(w, h, DEFAULT_CAMERA)}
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
        """Distance (m) of the cube from where it started on the palm."""
        return float(np.linalg.norm(self._cube_pose()[0] - self._cube_start))

    def _cube_contacts(self) -> int:
        """Number of chains (fingers and thumb) touching the cube."""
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
        if self._pair is not None:
            dist = self.pinch_distance()
            wrong = bool(np.any(self.other_distances() <= PINCH_THRESHOLD_M))
            reward = float(1.0 - np.tanh(dist / 0.05)) - 0.5 * wrong
            return reward, dist <= PINCH_THRESHOLD_M and not wrong
        drift = self.cube_drift()
        contact = self._cube_contacts() / len(self.hand.chains)
        reward = 0.5 * contact + 0.5 * float(1.0 - np.tanh(drift / 0.05))
        turned = self._turn_fraction() >= 1.0
        return reward, turned and drift <= HOLD_RADIUS_M

    # -- gym API

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        noise = self.np_random.uniform(-1.0, 1.0, N_JOINTS) * self.init_noise_deg
        q0 = np.clip(noise, self.lower_deg, self.upper_deg)
        self._steps = 0
        self._held = 0
        self._set_gravity()
        self.sim.reset(np.radians(q0))
        if self._cube_body >= 0:
            jitter = self.np_random.uniform(-0.004, 0.004, 2)
            adr = self.sim.model.joint("cube").qposadr[0]
            self.sim.data.qpos[adr : adr + 3] = [CUBE_X, jitter[0], CUBE_Z + jitter[1]]
            self.sim.data.qpos[adr + 3 : adr + 7] = [1.0, 0.0, 0.0, 0.0]
            mujoco.mj_forward(self.sim.model, self.sim.data)
            self._cube_start = self._cube_pose()[0]
        return self._obs(), {"is_success": False, "task": self.task}

    def step(self, action: np.ndarray):
        action = np.asarray(action, dtype=float).reshape(-1)
        if action.shape != (N_JOINTS,):
            raise ValueError(f"expected an action of {N_JOINTS} joint targets, got {action.shape}")
        check_finite(action, self.joint_names)
        present = np.degrees(self.sim.q)
        sent = safe_command(
            action, present, self.lower_deg, self.upper_deg, self.max_relative_target
        )
        self.sim.set_target(np.radians(sent))
        self._steps += 1
        self._set_gravity()
        self.sim.tick()
        reward, met = self._evaluate()
        self._held = self._held + 1 if met else 0
        success = self._held >= HOLD_STEPS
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
                entry_point="dexhand.lerobot_ext.env:DexHandEnv",
                max_episode_steps=EPISODE_STEPS,
                kwargs={"task": task},
            )


register_gym_envs()


# ------------------------------------------------------------------------- lerobot config


@EnvConfig.register_subclass("dexhand")
@dataclass
class DexHandEnvConfig(EnvConfig):
    """``--env.type=dexhand --env.task=pinch_index`` (or several tasks, comma-separated)."""

    task: str | None = "pinch_index"
    fps: int = FPS
    episode_length: int = EPISODE_STEPS
    obs_type: str = "state"
    render_mode: str = "rgb_array"
    observation_width: int = 128
    observation_height: int = 96
    visualization_width: int = 320
    visualization_height: int = 240
    hand_config: str | None = None
    max_relative_target: float | None = 20.0
    init_noise_deg: float = 2.0
    terminate_on_success: bool = True
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(N_JOINTS,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(N_JOINTS,)),
            "environment_state": PolicyFeature(type=FeatureType.ENV, shape=(ENV_STATE_DIM,)),
        }
    )
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            "environment_state": OBS_ENV_STATE,
            f"pixels/{DEFAULT_CAMERA}": f"{OBS_IMAGES}.{DEFAULT_CAMERA}",
        }
    )

    def __post_init__(self):
        if not self.tasks:
            raise ValueError(f"--env.task is required; tasks are {list(TASKS)}")
        for task in self.tasks:
            _check_task(task)
        if self.fps != FPS:
            raise ValueError(f"the dexhand env runs at {FPS} Hz (its control rate), got {self.fps}")
        if self.episode_length < 1:
            raise ValueError(f"episode_length must be >= 1 step, got {self.episode_length}")
        if self.obs_type == "pixels_agent_pos":
            self.features[f"pixels/{DEFAULT_CAMERA}"] = PolicyFeature(
                type=FeatureType.VISUAL,
                shape=(self.observation_height, self.observation_width, 3),
            )
        elif self.obs_type != "state":
            raise ValueError(f"obs_type must be 'state' or 'pixels_agent_pos', got {self.obs_type}")

    @property
    def tasks(self) -> list[str]:
        return [t.strip() for t in (self.task or "").split(",") if t.strip()]

    @property
    def package_name(self) -> str:
        return "dexhand.lerobot_ext.env"

    @property
    def gym_id(self) -> str:
        return gym_id(self.tasks[0])

    @property
    def gym_kwargs(self) -> dict:
        return {
            "obs_type": self.obs_type,
            "render_mode": self.render_mode,
            "observation_width": self.observation_width,
            "observation_height": self.observation_height,
            "visualization_width": self.visualization_width,
            "visualization_height": self.visualization_height,
            "hand_config": self.hand_config,
            "max_relative_target": self.max_relative_target,
            "init_noise_deg": self.init_noise_deg,
            "terminate_on_success": self.terminate_on_success,
            "max_episode_steps": self.episode_length,
        }

    def create_envs(
        self, n_envs: int, use_async_envs: bool = False
    ) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        """One suite per task, so lerobot-eval reports the success rate of each task."""
        out: dict[str, dict[int, gym.vector.VectorEnv]] = {}
        for task in self.tasks:
            single = replace(self, task=task, features=dict(self.features))
            out[task] = EnvConfig.create_envs(single, n_envs, use_async_envs)[single.type]
        return out
