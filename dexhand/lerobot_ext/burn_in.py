"""The burn-in's measurements: what hours on the hand do to reads, rate, memory and episodes.

:class:`Tally` watches a robot (every observation, checked against the emulator's registers
when emulated) and keeps what ``dexhand burn-in`` reports: observations, wrong values, errors
raised by kind, the loop rate per minute, RSS, port losses and reconnects, relaxed joints,
each servo's peak temperature and load. :func:`drive` is the loop without a recording: seeded
poses and the synthetic teleoperator in turns; :func:`watched` wraps a robot that
``lerobot-record`` drives, so the same tally holds for a recording.
"""

from __future__ import annotations

import resource
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dexhand.robots.bus.errors import BusError, ServoStatusError
from dexhand.robots.real.reconnect import PortGoneError

PHASE_S = 10.0  # poses, then teleop, then poses ...
POSE_HOLD_S = 1.0  # one seeded pose each second in the pose phase


def rss_mb() -> float:
    """Resident memory of this process now (Linux /proc; elsewhere the peak)."""
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
        return pages * resource.getpagesize() / 2**20
    except (OSError, ValueError, IndexError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


@dataclass
class Tally:
    """Counters of one burn-in (see the module docstring); ``summary()`` is its JSON."""

    emulator: Any = None  # the truth for ``wrong`` when emulated
    tick_deg: float = 0.0
    start: float = field(default_factory=time.monotonic)
    observations: int = 0
    wrong: int = 0
    raised: Counter = field(default_factory=Counter)
    per_minute: list[int] = field(default_factory=list)
    rss_per_minute: list[float] = field(default_factory=list)
    rss_start: float = field(default_factory=rss_mb)
    peaks: dict[str, dict[str, float]] = field(default_factory=dict)
    episodes_said_saved: int = 0
    episodes_rerecorded: int = 0
    _goal: np.ndarray = field(default_factory=lambda: np.zeros(0))  # the one before it
    progress: Callable[[], None] = lambda: None  # the progress bar's tick, after each read

    def minute(self) -> int:
        return int((time.monotonic() - self.start) // 60)

    def count_observation(self, obs: dict[str, Any], joints: list[str]) -> None:
        m = self.minute()
        while len(self.per_minute) <= m:
            self.per_minute.append(0)
            self.rss_per_minute.append(round(rss_mb(), 1))
        self.per_minute[m] += 1
        self.observations += 1
        self.progress()
        for j in joints:
            peak = self.peaks.setdefault(j, {})
            for key, name in (("temp", "peak_temperature_c"), ("load", "peak_load_pct")):
                if f"{j}.{key}" in obs:
                    value = abs(float(obs[f"{j}.{key}"]))
                    peak[name] = max(peak.get(name, value), value)

    def observe(self, robot: Any, read: Callable[[], dict[str, Any]]) -> dict[str, Any]:
        """``read()``; when emulated, each position must be one the servo held during the read:
        between its true positions before and after it, widened to the goal before the last
        write and the goal after it (a sync write has no reply: the emulator may apply it
        during the read, and the servo then turns toward the new goal)."""
        before = self.emulator.joint_angles_deg() if self.emulator is not None else None
        goal = np.array(robot._goal_deg, dtype=float)  # the last written
        obs = read()
        joints = robot.hand.joint_names
        if before is not None:
            after = self.emulator.joint_angles_deg()
            got = np.array([obs[f"{j}.pos"] for j in joints])
            held = np.stack([before, after])
            if len(self._goal) == len(goal):
                held = np.vstack([held, self._goal, goal])
            slack = 1.01 * self.tick_deg
            self.wrong += int(((got < held.min(0) - slack) | (got > held.max(0) + slack)).sum())
        self._goal = goal
        self.count_observation(obs, joints)
        return obs

    def summary(self, robot: Any, episodes_saved: int | None = None) -> dict[str, Any]:
        elapsed = time.monotonic() - self.start
        rates = [n / 60.0 for n in self.per_minute]
        if rates:  # the last minute is partial
            rates[-1] = self.per_minute[-1] / max(1e-9, elapsed - 60 * (len(rates) - 1))
        saved = self.episodes_said_saved if episodes_saved is None else episodes_saved
        emu = self.emulator
        return {
            "seconds": round(elapsed, 1),
            "observations": self.observations,
            "wrong": self.wrong if emu is not None else None,
            "raised": dict(self.raised),
            "rate_hz_per_minute": [round(r, 1) for r in rates],
            "rss_mb_start": round(self.rss_start, 1),
            "rss_mb_end": round(rss_mb(), 1),
            "rss_mb_per_minute": self.rss_per_minute,
            "port_losses": emu.stats.port_losses if emu is not None else len(robot.keeper.losses),
            "reconnects": len(robot.keeper.losses),
            "episodes_saved": saved,
            "episodes_lost": max(0, self.episodes_said_saved - saved),
            "episodes_rerecorded": self.episodes_rerecorded,
            "relaxed": [list(e) for e in robot.relaxer.log],
            "servos": self.peaks,
        }


def watched(robot: Any, tally: Tally) -> Any:
    """The robot with every observation tallied, and the episodes lerobot-record ends counted
    (a loop that recorded and was not cut by a lost port is an episode it saves)."""
    read = robot.get_observation
    bind = robot.bind_record_loop
    state = {"recording": False, "losses": 0}

    def get_observation() -> dict[str, Any]:
        return tally.observe(robot, read)

    def bind_record_loop(events: dict | None, recording: bool) -> None:
        if state["recording"]:  # the previous loop recorded: saved, or cut and re-recorded
            losses = robot.keeper.losses
            cut = len(losses) > state["losses"] and losses[-1].discarded_episode
            tally.episodes_rerecorded += int(cut)
            tally.episodes_said_saved += int(not cut)
        state["recording"], state["losses"] = recording, len(robot.keeper.losses)
        bind(events, recording)

    robot.get_observation = get_observation
    robot.bind_record_loop = bind_record_loop
    return robot


def drive(robot: Any, teleop: Any, tally: Tally, seconds: float, seed: int) -> None:
    """Seeded poses and the teleoperator in turns for ``seconds``.

    A bus error that escapes the robot (a read that failed all its retries) is counted by kind
    and the loop goes on; a lost port that did not come back ends it (it propagates).
    """
    rng = np.random.default_rng(seed)
    lower, upper = np.degrees(robot.hand.lower), np.degrees(robot.hand.upper)
    keys = [f"{j}.pos" for j in robot.hand.joint_names]
    pose = rng.uniform(lower, upper)
    next_pose = time.monotonic()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            tally.observe(robot, robot.get_observation)
            if (time.monotonic() - tally.start) % (2 * PHASE_S) < PHASE_S:
                if time.monotonic() >= next_pose:
                    pose, next_pose = rng.uniform(lower, upper), time.monotonic() + POSE_HOLD_S
                action = dict(zip(keys, pose.tolist(), strict=True))
            else:
                action = teleop.get_action()
            robot.send_action(action)
        except PortGoneError:
            raise
        except (BusError, ServoStatusError) as err:
            tally.raised[type(err).__name__] += 1
