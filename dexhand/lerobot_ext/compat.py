"""Every use of lerobot's private API, and every patch of a lerobot script, in one place.

All of it is tied to the pinned lerobot version (``LEROBOT_VERSION``, see ``constraints.txt``);
``tests/test_compat.py`` checks that each private name still exists there, so an upgrade fails
in one test that names what moved instead of deep inside a recording.
"""

from __future__ import annotations

import importlib.metadata
import inspect
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import ModuleType
from typing import Any

LEROBOT_VERSION = "0.6.1"

# MotorsBus template methods that dexhand.robots.bus.lerobot_hooks overrides, with why (the checked
# bus verifies every reply and maps SDK failures onto the project's errors at these points).
BUS_OVERRIDES: dict[str, str] = {
    "_connect": "open the port, set the baud rate and check the servos with our own errors",
    "_assert_motors_exist": "name a missing or wrong-model servo by joint",
    "_read": "a single register read through the checked transaction",
    "_write": "a single register write through the checked transaction",
    "_sync_read": "a sync read whose replies are each checked (id, length, checksum)",
    "_sync_write": "a sync write that drains stray bytes first",
}

# MotorsBus private helpers that the project calls, with why.
BUS_HELPERS: dict[str, str] = {
    "_encode_sign": "goal ticks -> the servo's sign-magnitude encoding, as lerobot does",
    "_decode_sign": "raw register bytes -> signed ticks, as lerobot does",
    "_id_to_name": "servo ID -> motor name from the bus's own table",
    "_setup_sync_reader": "the SDK's sync-read packet for (ids, address, length)",
}


def installed_lerobot_version() -> str:
    return importlib.metadata.version("lerobot")


def encode_sign(bus: Any, register: str, ticks: dict[int, int]) -> dict[int, int]:
    return bus._encode_sign(register, dict(ticks))


def decode_sign(bus: Any, register: str, raw: dict[int, int]) -> dict[int, int]:
    return bus._decode_sign(register, raw)


def id_to_name(bus: Any, motor_id: int) -> str:
    return bus._id_to_name(motor_id)


def setup_sync_reader(bus: Any, motor_ids: list[int], addr: int, length: int) -> None:
    bus._setup_sync_reader(motor_ids, addr, length)


@contextmanager
def wrapped_robot_factory(script: ModuleType, wrap: Callable[[Any], Any]) -> Iterator[None]:
    """Inside, the robot a lerobot script module builds passes through ``wrap`` first.

    Why: lerobot-replay/-record offer no hook to observe the robot they drive; the replay
    report needs every action sent and every observation read.
    """
    make = script.make_robot_from_config
    script.make_robot_from_config = lambda cfg: wrap(make(cfg))
    try:
        yield
    finally:
        script.make_robot_from_config = make


@contextmanager
def rendered_episodes(n: int) -> Iterator[None]:
    """Inside, lerobot-eval renders at most ``n`` episodes per task instead of 10.

    Why: lerobot-eval has no option for it, and each rendered episode costs CPU time.
    """
    import lerobot.scripts.lerobot_eval as script

    original = script.eval_policy_all
    n = max(0, int(n))

    def eval_policy_all(*args: Any, **kwargs: Any) -> Any:
        if kwargs.get("max_episodes_rendered"):
            kwargs["max_episodes_rendered"] = n
        return original(*args, **kwargs)

    script.eval_policy_all = eval_policy_all
    try:
        yield
    finally:
        script.eval_policy_all = original


def missing_private_names() -> list[str]:
    """Private lerobot names used above that the installed lerobot no longer has."""
    from lerobot.motors.motors_bus import MotorsBus
    from lerobot.scripts import lerobot_eval, lerobot_replay

    missing = [
        f"MotorsBus.{name}"
        for name in (*BUS_OVERRIDES, *BUS_HELPERS)
        if not inspect.isfunction(getattr(MotorsBus, name, None))
    ]
    for module, name in (
        (lerobot_replay, "make_robot_from_config"),
        (lerobot_eval, "eval_policy_all"),
    ):
        if not callable(getattr(module, name, None)):
            missing.append(f"{module.__name__}.{name}")
    return missing
