"""Fixtures for the bus, robot and emulator tests: emulators, checked buses and robots."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from dexhand.robots.bus.emulator import ServoEmulator
from dexhand.robots.bus.protocol import PROTOCOLS

FAST_TIMEOUT_MS = 20.0  # short packet timeout keeps fault tests quick (loaded CI: not less)


@pytest.fixture
def emulator_factory() -> Iterator[Callable[..., ServoEmulator]]:
    """``make(protocol, **kwargs)`` -> a started emulator, stopped after the test."""
    started: list[ServoEmulator] = []

    def make(protocol: str = "feetech-sts", **kwargs) -> ServoEmulator:
        emu = ServoEmulator(protocol, **kwargs).start()
        started.append(emu)
        return emu

    yield make
    for emu in started:
        emu.stop()


@pytest.fixture(params=PROTOCOLS)
def protocol(request) -> str:
    return request.param


def write_true_calibration(emu: ServoEmulator, directory: Path, robot_id: str) -> Path:
    import json

    path = directory / f"{robot_id}.json"
    path.write_text(json.dumps(emu.true_calibration(), indent=4))
    return path


@pytest.fixture
def robot_factory(tmp_path: Path):
    """``make(emu, **config)`` -> a DexHand on the emulator, with its true calibration."""
    from dexhand.robots.real.dexhand_robot import DexHand, DexHandConfig

    robots = []

    def make(emu: ServoEmulator, calibrated: bool = True, **config) -> DexHand:
        robot_id = config.pop("id", "test")
        if calibrated:
            write_true_calibration(emu, tmp_path, robot_id)
        cfg = DexHandConfig(
            port=emu.port, protocol=emu.protocol, id=robot_id, calibration_dir=tmp_path, **config
        )
        robot = DexHand(cfg)
        robots.append(robot)
        return robot

    yield make
    for robot in robots:
        if robot.is_connected:
            try:
                robot.disconnect()
            except Exception:  # whatever the test left behind: at least release the fd
                robot.bus.port_handler.closePort()


def positions(obs: dict, robot) -> np.ndarray:
    """The joint positions of an observation, in the hand's joint order."""
    return np.array([obs[f"{j}.pos"] for j in robot.hand.joint_names])


def tick_deg(emu: ServoEmulator) -> float:
    """One encoder tick in degrees (the resolution of every comparison with the truth)."""
    return 1.0 / emu.layout.ticks_per_deg


def random_pose(hand, rng: np.random.Generator) -> np.ndarray:
    """Joint angles (deg) drawn inside the joint limits."""
    return rng.uniform(np.degrees(hand.lower), np.degrees(hand.upper))


def goal_deg_to_the_tick(emu: ServoEmulator) -> np.ndarray:
    """Joint angles (servo-ID order) of the goals the servos hold, from their mounting, with
    the encoder zero taken to the tick (as in the emulator's true calibration), so a goal is a
    whole number of ticks from it: the robot may round a goal inward by up to one tick, never
    outward."""
    out = []
    with emu._lock:
        for sid in emu.hand.servo_ids:
            s = emu.servos[sid]
            actual = s.actual_from_present(s.get("Goal_Position"))
            out.append(s.direction * (actual - round(s.zero_actual)) / emu.layout.ticks_per_deg)
    return np.array(out)


def true_goal_deg(emu: ServoEmulator) -> np.ndarray:
    """Every servo's Goal_Position register as a joint angle, through the emulator's mounting.

    Independent of DexHand's calibration code: it uses the emulator's own encoder model.
    """
    out = []
    for sid in emu.hand.servo_ids:
        goal = emu.register(sid, "Goal_Position")
        servo = emu.servos[sid]
        actual = servo.actual_from_present(goal)
        out.append(servo.direction * (actual - servo.zero_actual) / emu.layout.ticks_per_deg)
    return np.array(out)


def wait_for(predicate: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    """Poll ``predicate`` until it holds (a broadcast write has no reply to wait on)."""
    deadline = time.monotonic() + timeout_s
    while True:
        if predicate():
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.001)
