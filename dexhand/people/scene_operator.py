"""A synthetic person at a webcam who looks at the scene and forms the hand pose that does the task.

``SceneOperator`` (``--teleop.source=operator`` or ``operator:SEED`` of
``--teleop.type=dexhand_gesture``) is a hand-pose source for demonstrations of the object tasks
(``grasp_hold``, ``pinch_object``) on ``dexhand_sim``, so that what records is the real path
human keypoints -> filter -> retargeting -> robot, as with a person. Like the expert teleoperator
it is handed the robot (``bind_robot``: lerobot-record's recording patch binds the teleoperator,
which passes the robot on). At each new robot episode (its ``episode_index`` changed: the sim
drew a new object) it

1. reads the scene the expert reads (the joint state and ``robot.scene_object``, the object of
   ``environment_state()``) and plans the robot's motion with the env's
   :class:`~dexhand.envs.object_experts.ObjectExpert`;
2. draws a new person: a human hand of its own size and proportions
   (:class:`~dexhand.people.synthetic_hand.HandShape`, seeded by ``(seed, episode)``), a camera
   pose, a slow wrist wobble and the tracker noise, as :class:`~dexhand.teleop.sources.
   SyntheticSource` does;
3. turns the plan into that hand's poses, corrected until the retargeted robot follows it
   (:class:`~dexhand.people.operator_hand.OperatorHand`, with the teleoperator's retargeter
   settings), and rehearses exactly what the teleoperator will send for them (its filter and
   retargeter on this episode's tracker noise) in a private copy of the scene; when the object
   would not hold, it tries again, as a person who watches the robot does: the same plan's
   hand corrected by what the robot did through the whole hold, then the expert's other
   plans (and each aimed a little short); for a pinch, first the expert's pinches of the
   cube near the robot pose its own first try ended in (a person keeps their way of pinching
   and moves it onto the cube). Once per episode (cached).

Planning runs in ``bind_robot``, which lerobot-record calls after the new object is drawn and
before the episode's clock starts, so a recorded episode loses no frame to it (when nothing
binds it first, the first ``read`` of an episode plans, and lerobot-record's wall-clock loop
drops the frames that take). Each ``read`` then gives the hand pose for the robot's next tick
(``robot.episode_step``, ``lead`` ticks ahead: a person anticipates the filter's lag).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from dexhand.people.operator_hand import (
    OperatorHand,
    PlanHand,
    deadline_free,
    interpolate,
    plan_keyframes,
)
from dexhand.people.synthetic_hand import HandAngles, HandShape, hand_points
from dexhand.tasks import EPISODE_STEPS, THUMB
from dexhand.teleop.hand_pose import HandPose, check_hand

# How far the operator aims along a plan from the start: as planned, then short of it (measured
# on grasp_hold: aiming 20 % beyond the plan dropped the object in most rehearsals).
AIMS = (1.0, 0.85)
# A person reaching to pinch opens the grip first and closes it on the object (the grip
# aperture of reach-to-grasp): the aimed pinch's tips this many full-pinch distances apart, at
# this share of the way (rehearsal: 3 of 12 aimed pinches held, 0 of 12 closing straight on).
PRESHAPE_GAP, PRESHAPE_AT = 3.0, 0.6
SETTLE_TICKS = 10  # the last keyframe is judged this long after it, once the hand is still
_NAN_KP = np.full((21, 3), np.nan)
SCENE_HELP = "--robot.type=dexhand_sim with --robot.task=grasp_hold|pinch_object"


@dataclass
class OperatorEpisode:
    """What the operator prepared for one robot episode."""

    index: int  # the robot's episode_index
    shape: HandShape
    plan_deg: np.ndarray  # (T, 16) the expert's joint targets
    hand: PlanHand  # a human pose per tick and the simulated robot's answer
    camera: np.ndarray  # (4, 4) camera_from_palm at rest
    phase: np.ndarray  # (6,) the wobble's phases
    noise: np.ndarray  # (T, 21, 3) the tracker's noise per episode tick (m)
    lost: np.ndarray  # (T,) the ticks whose frame the tracker loses
    plan_s: float  # seconds spent planning and solving
    tries: int = 1  # hands rehearsed until one held
    drifts: list[float] | None = None  # the object's drift (m) in each try's rehearsal


def check_robot(robot: Any) -> None:
    """A clear error unless ``robot`` is a ``dexhand_sim`` with an object scene."""
    if not callable(getattr(robot, "environment_state", None)):
        raise ValueError(
            f"teleop.source=operator looks at an object scene: it needs {SCENE_HELP} "
            f"(got a {type(robot).__name__})"
        )
    task = getattr(getattr(robot, "config", None), "task", None)
    if task is None:
        raise ValueError(f"teleop.source=operator has no scene to look at: it needs {SCENE_HELP}")


class SceneOperator:
    """Hand-pose source of a synthetic person doing an object task; see the module docstring.

    ``motion`` scales the wrist wobble (1.0: about 15 deg and 4 cm), ``noise_m`` the tracker's
    Gaussian keypoint noise, ``dropout`` the probability that a frame is reported lost;
    ``steps`` is the number of correction rounds of a plan's hand, ``tries`` the most plans
    rehearsed per episode (a grasp's each with two hands), ``lead`` the ticks the hand runs
    ahead of the robot; ``filter``, ``retarget`` and ``hand_config`` are the teleoperator's
    (default: the packaged ones).
    """

    def __init__(
        self,
        seed: int = 0,
        hand: str = "right",
        fps: float = 30.0,
        motion: float = 0.3,
        noise_m: float = 0.001,
        dropout: float = 0.0,
        lead: int = 2,
        steps: int = 4,
        tries: int = 10,
        realtime: bool = False,
        filter: str = "one_euro:min_cutoff=2,beta=40",
        retarget: Any = None,
        hand_config: Any = None,
    ) -> None:
        from dexhand.robots.model.hand_config import load_hand_config
        from dexhand.teleop.retarget.config import load_retarget_config

        self.seed = int(seed)
        self.hand = check_hand(hand)
        if not fps > 0:
            raise ValueError(f"operator fps must be > 0, got {fps}")
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"operator dropout must be in [0, 1), got {dropout}")
        if motion < 0 or noise_m < 0 or lead < 0 or steps < 0:
            raise ValueError("operator motion, noise_m, lead and steps must be >= 0")
        self.fps, self.motion, self.noise_m = float(fps), float(motion), float(noise_m)
        self.dropout, self.lead, self.steps = float(dropout), int(lead), int(steps)
        self.realtime = realtime
        self.filter = filter  # the teleoperator's, for the rehearsal of its output
        self.retarget = retarget if retarget is not None else load_retarget_config()
        self.hand_config = hand_config if hand_config is not None else load_hand_config()
        self.robot: Any = None
        self.current: OperatorEpisode | None = None
        self._expert: Any = None
        self._rehearsal: Any = None
        self.tries = max(1, int(tries))
        self._frame = 0
        self._t0 = 0.0

    @property
    def episode(self) -> int | None:
        """The robot episode the current person and plan are for (None before the first):
        the teleoperator starts afresh (hand size, filter) when it changes."""
        return None if self.current is None else self.current.index

    # -- the robot -----------------------------------------------------------------------
    def bind_robot(self, robot: Any) -> None:
        """The ``dexhand_sim`` robot whose scene to look at; plans its episode if new."""
        check_robot(robot)
        task = robot.config.task
        if self._expert is None or self._expert.task != task or self.robot is not robot:
            from dexhand.envs.object_experts import ObjectExpert

            self._expert = ObjectExpert(task, hand=robot.hand)
            self.current = None
        self.robot = robot
        if robot.is_connected:
            self._prepare()

    def _prepare(self) -> OperatorEpisode:
        """The current robot episode's plan and hand: made at its first call, then cached."""
        robot = self.robot
        if self.current is not None and self.current.index == robot.episode_index:
            return self.current
        if robot.scene_object is None:
            raise ValueError(f"the robot has no object in its scene: {SCENE_HELP}")
        start = time.perf_counter()
        index = int(robot.episode_index)
        rng = np.random.default_rng([self.seed, index, 0x0BE7])
        shape = HandShape.sample(rng)
        camera = np.eye(4)
        camera[:3, :3] = Rotation.random(random_state=int(rng.integers(2**31))).as_matrix()
        camera[:3, 3] = np.array([0.0, 0.0, 0.45]) + rng.normal(0, 0.05, 3)
        phase = rng.uniform(0, 2 * np.pi, 6)
        noise = rng.normal(0.0, self.noise_m, (EPISODE_STEPS, 21, 3))
        lost = rng.random(EPISODE_STEPS) < self.dropout
        q0 = np.degrees(robot.sim.q)
        self._expert.reset()
        plan = self._expert.plan(q0, robot.scene_object)
        solver = OperatorHand(shape, self.retarget, self.hand_config, steps=self.steps)
        ep = OperatorEpisode(index, shape, plan, None, camera, phase, noise, lost, 0.0)  # type: ignore[arg-type]
        ep.plan_deg, ep.hand, ep.tries = self._rehearse(solver, ep, q0, robot.scene_object)
        ep.plan_s = time.perf_counter() - start
        self.current = ep
        return ep

    def _candidates(self, q0: np.ndarray, obj: Any) -> Any:
        """The expert's other plans for this object (its grasp candidates, or its pinches)."""
        from dexhand.envs import object_experts as oe

        n = EPISODE_STEPS
        if self._expert.kind == "pinch":
            finger = oe.nearest_pinch_finger(np.asarray(obj.pos))
            for goal in oe.pinch_object_poses(self._expert.hand, obj, finger):
                yield oe.pinch_trajectory(q0, goal, n)
        else:
            for pre, goal in oe.grasp_candidates(self._expert.hand, obj):
                yield oe.grasp_trajectory(q0, pre, goal, n)

    def _rehearse(
        self, solver: OperatorHand, ep: OperatorEpisode, q0: np.ndarray, obj: Any
    ) -> tuple[np.ndarray, PlanHand, int]:
        """The plan whose retargeted motion holds the object, as a person finds by trying.

        The hands for the robot's own pinch at the cube (:meth:`_robot_pinch`) and for the
        expert's plan are tried first (the retargeted robot, noise-free, in a private copy of
        the scene: the expert's rehearsal); when the object would drift more than the expert
        allows, the same plan's hand watched through the hold (a grasp), then the expert's
        other plans in turn, up to ``tries`` plans; the least drift wins."""
        from dexhand.envs.object_experts import Rehearsal

        if self._rehearsal is None:
            self._rehearsal = Rehearsal(self._expert.hand)
        pinch = None
        if self._expert.kind == "pinch":
            pinch = {obj.finger, THUMB}
        best, best_drift, tries = None, np.inf, 0
        ep.drifts = []
        first: list[np.ndarray] = []  # what the first plan's hand made of the robot
        others = (p for p in self._candidates(q0, obj) if not np.array_equal(p, ep.plan_deg))
        if pinch is not None:  # pinches near where this person's pinch put the robot, first
            others = itertools.chain(self._near_own(q0, obj, first), others)
        plans = itertools.chain([ep.plan_deg], others)
        # A grasp's hand is watched once settled, then (a second try) through the whole hold:
        # its failures are the retargeter leaving the held pose late; a pinch's are in the
        # approach (in rehearsal, a pinch's hold frozen after closing drops as it did).
        watch = (False,) if pinch is not None else (False, True)
        aimed = ((q0 + aim * (p - q0), end) for p in plans for aim in AIMS for end in watch)
        own = self._robot_pinch(solver, ep, q0, obj)
        hands = itertools.chain(own, aimed)
        for candidate in itertools.islice(hands, self.tries * len(watch)):
            tries += 1
            if isinstance(candidate[1], PlanHand):  # the robot's own pinch, aimed
                candidate, hand = candidate
            else:
                candidate, end = candidate
                keys = plan_keyframes(candidate)
                hand = solver.follow(
                    candidate, keys, SETTLE_TICKS, lambda f: self.live_actions(ep, f), end
                )
            ep.hand = hand
            live = hand.robot_deg  # the live replica's answer to the kept hand
            first.append(live[-1])
            drift = self._rehearsal.drift(q0, obj, live, pinch)
            ep.drifts.append(drift)
            if best is None or drift < best_drift:
                best, best_drift = (candidate, hand), drift
            if drift <= self._expert.drift_goal:
                break
        assert best is not None
        return best[0], best[1], tries

    def _robot_pinch(
        self, solver: OperatorHand, ep: OperatorEpisode, q0: np.ndarray, obj: Any
    ) -> Any:
        """For a pinch, first (plan, hand) of the retargeter's own pinch (its pinch postures)
        moved onto the cube: a person who has watched this robot pinch knows the shape their
        pinch takes, pinches and aims it at the object (OperatorHand.aim_pinch); their hand
        goes there from the relaxed pose as the plan does, through the same pinch opened wide
        (PRESHAPE_GAP). Nothing for a grasp or without postures."""
        post = solver.retargeter.postures
        if self._expert.kind != "pinch" or post is None or obj.finger not in post.grids:
            return
        from dexhand.envs.object_experts import pinch_trajectory

        r = solver.retargeter
        offset = 1000.0 * np.asarray(obj.pos) - np.asarray(r.anchors[obj.finger][0])
        pose = post.pose_deg(obj.finger, offset.tolist())
        goal = np.zeros(len(self.hand_config.joint_names))
        goal[r.slices[obj.finger]], goal[r.slices[THUMB]] = pose[:4], pose[4:]
        plan = pinch_trajectory(q0, goal, EPISODE_STEPS)
        last = plan_keyframes(plan)[-1]
        start = solver.relaxed()
        opened = solver.aim_pinch(obj.finger, offset, start, PRESHAPE_GAP)
        closed = solver.aim_pinch(obj.finger, offset, opened)
        keys = [0, int(PRESHAPE_AT * last), last]
        frames = interpolate([start, opened, closed], keys, len(plan))
        robot = self.live_actions(ep, frames)
        error = solver.points_error(robot[min(len(plan) - 1, last + SETTLE_TICKS)], goal)
        yield plan, PlanHand(frames, robot, [error], 2 * error)

    def _near_own(self, q0: np.ndarray, obj: Any, first: list[np.ndarray]) -> Any:
        """Pinches of the cube near the robot pose the person's first try ended in: a person
        who sees the robot's fingers miss keeps their own way of pinching and moves it onto
        the object (the expert's inverse kinematics, started there)."""
        from dexhand.envs import object_experts as oe

        finger = oe.nearest_pinch_finger(np.asarray(obj.pos))
        for goal in oe.pinch_object_poses(self._expert.hand, obj, finger, near_deg=first[0]):
            yield oe.pinch_trajectory(q0, goal, EPISODE_STEPS)

    # -- HandPoseSource ---------------------------------------------------------------------
    def connect(self) -> None:
        self._frame = 0
        self._t0 = time.monotonic()

    def _camera_pose(self, ep: OperatorEpisode, t: float) -> np.ndarray:
        """camera_from_palm at time ``t``: the rest pose and a slow wobble (SyntheticSource's)."""
        pose = ep.camera.copy()
        if self.motion > 0:
            w = 2 * np.pi * np.array([0.13, 0.21, 0.17, 0.11, 0.19, 0.23])
            wave = np.sin(w * t + ep.phase)
            rot = Rotation.from_rotvec(self.motion * np.radians(15.0) * wave[:3]).as_matrix()
            pose[:3, :3] = ep.camera[:3, :3] @ rot
            pose[:3, 3] += self.motion * 0.04 * wave[3:]
        return pose

    def observe(
        self, ep: OperatorEpisode, k: int, frames: list[HandAngles] | None = None
    ) -> np.ndarray | None:
        """The tracked keypoints (21, 3) m, camera frame, at episode tick ``k`` (None: lost) of
        the episode's hand (or of ``frames``, a pose per tick)."""
        n = len(ep.noise)
        if ep.lost[k % n]:
            return None
        frames = ep.hand.frames if frames is None else frames
        local = hand_points(ep.shape, frames[min(k + self.lead, len(frames) - 1)])
        if self.hand == "left":
            local[:, 1] *= -1.0
        pose = self._camera_pose(ep, k / self.fps)
        return local @ pose[:3, :3].T + pose[:3, 3] + ep.noise[k % n]

    def live_actions(
        self, ep: OperatorEpisode, frames: list[HandAngles] | None = None
    ) -> np.ndarray:
        """(T, 16) degrees: what the gesture teleoperator will send for this episode's frames
        (its filter and retargeter, started afresh as it does for a new person; a lost frame
        holds the last action): the operator rehearses exactly what will record."""
        from dexhand.teleop.filters import make_filter
        from dexhand.teleop.palm_frame import to_palm
        from dexhand.teleop.retarget.retargeter import Retargeter

        filt = make_filter(self.filter)
        retargeter = Retargeter(deadline_free(self.retarget), self.hand_config)
        q = np.zeros(len(self.hand_config.joint_names))
        retargeter.reset(q)
        out = []
        for k in range(len(ep.noise)):
            kp = self.observe(ep, k, frames)
            if kp is not None:
                palm = filt(to_palm(kp, self.hand), k / self.fps)
                q = retargeter.retarget(palm, "right")
            out.append(np.degrees(q))
        return np.array(out)

    def read(self) -> HandPose | None:
        if self.robot is None:
            raise RuntimeError(
                "teleop.source=operator has no robot to look at: lerobot-record binds it "
                "(the teleoperator's bind_robot); call bind_robot(robot) first"
            )
        ep = self._prepare()
        if self.realtime:
            from dexhand.teleop.streaming import pace

            pace(self._t0, self._frame, self.fps)
        stamp = self._frame / self.fps
        self._frame += 1
        kp = self.observe(ep, int(self.robot.episode_step))
        if kp is None:
            return HandPose(_NAN_KP.copy(), self.hand, 0.0, stamp, detected=False)
        return HandPose(kp, self.hand, 1.0, stamp, timings_ms={"tracking": 0.0})

    def close(self) -> None:
        """Nothing to release; the plan of the current episode stays cached."""
