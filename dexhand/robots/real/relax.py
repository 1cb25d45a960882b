"""A hot or overloaded servo relaxes instead of ending the session (``robot.relax``).

Real hands hit this in long grasps: a finger pressed on an object draws its torque limit for
minutes, heats and flags overload or overheat; without relax the persistent flag raises
``ServoStatusError`` and the recording ends. With ``relax`` on, after each observation:

* a servo whose reply keeps an overload or overheat flag (the bus re-asked it: the flag is
  persistent), or whose temperature is at or above ``relax_temperature_c``, is *relaxed*: its
  torque limit drops to ``relax_torque_pct`` (STS: ``Torque_Limit``, Dynamixel: ``Goal_PWM``, both
  RAM), or its torque goes off when that is 0 or the servo has no such register (SCS);
* the other joints hold; the relaxed joint is marked ``<joint>.relaxed = 1`` in the observation
  and said once in the log and on the terminal;
* it is restored (the configured torque limit; from torque off, holding its present pose) once
  its flag has cleared and it is ``relax_cooling_c`` below the limit.

Within the one safety contract (:mod:`dexhand.robots.safety`): relaxing only ever lowers a
torque limit, and a goal it writes is the servo's own present position. Other flags (voltage,
angle sensor, ...) still raise ``ServoStatusError``: no torque limit fixes them.
"""

from __future__ import annotations

import logging
import sys
from typing import Any

from dexhand.robots.bus.errors import ServoStatusError
from dexhand.robots.real.servo_settings import DXL_PWM_MAX

logger = logging.getLogger(__name__)
HOT_FLAGS = frozenset({"overload", "overheat"})  # what lowering the torque answers
TEMPERATURE = "Present_Temperature"


class Relaxer:
    """Which joints are relaxed, and the writes that relax and restore them."""

    def __init__(self, robot: Any):
        self.robot = robot
        c = robot.config
        self.on = bool(c.relax)
        self.limit_c, self.cooling_c = c.relax_temperature_c, c.relax_cooling_c
        self.register = {"feetech-sts": "Torque_Limit", "dynamixel": "Goal_PWM"}.get(c.protocol)
        self.torque_off = c.relax_torque_pct == 0 or self.register is None
        self.relaxed: dict[int, str] = {}  # servo ID -> why
        self.log: list[tuple[str, str, str]] = []  # (joint, "relaxed" | "restored", why)

    def features(self, joint_names: list[str]) -> dict[str, type]:
        return {f"{j}.relaxed": float for j in joint_names} if self.on else {}

    def watch(self, reading: list[str]) -> list[str]:
        """Registers to add to an observation's read (the temperature, if not read anyway)."""
        return [TEMPERATURE] if self.on and TEMPERATURE not in reading else []

    def torque_off_ids(self) -> set[int]:
        return set(self.relaxed) if self.torque_off else set()

    def check(self, values: dict[str, dict[int, int]]) -> dict[str, float]:
        """Relax or restore after a read; the observation's ``<joint>.relaxed`` marks."""
        if not self.on:
            return {}
        flags = self.robot.bus.stats.servo_errors
        temps = values[TEMPERATURE]
        for j in self.robot.joints:
            raised = set(flags.get(j.id, ()))
            if raised - HOT_FLAGS:
                label = f"motor {j.id} ({j.name})"
                msg = f"{label} reports {', '.join(sorted(raised))}: relaxing cannot fix that"
                raise ServoStatusError(msg, j.id, sorted(raised))
            hot = sorted(raised & HOT_FLAGS)
            if temps[j.id] >= self.limit_c:
                hot.append(f"{temps[j.id]} C >= {self.limit_c:g} C")
            if hot and j.id not in self.relaxed:
                self._relax(j, ", ".join(hot))
            elif (
                j.id in self.relaxed and not raised and temps[j.id] <= self.limit_c - self.cooling_c
            ):
                self._restore(j, f"{temps[j.id]} C, no flag")
        return {f"{j.name}.relaxed": float(j.id in self.relaxed) for j in self.robot.joints}

    def reapply(self) -> None:
        """After a reconnection (a servo that restarted forgot its RAM limit)."""
        for j in self.robot.joints:
            if j.id in self.relaxed:
                self._write_relaxed(j.name)

    def _write_relaxed(self, name: str) -> None:
        bus, c = self.robot.bus, self.robot.config
        if self.torque_off:
            bus.disable_torque(name)
        else:
            bus.write(self.register, name, self._raw(c.relax_torque_pct), normalize=False)

    def _raw(self, pct: float) -> int:
        return round((DXL_PWM_MAX if self.register == "Goal_PWM" else 1000) * pct / 100)

    def _relax(self, j: Any, why: str) -> None:
        self._write_relaxed(j.name)
        self.relaxed[j.id] = why
        pct = 0 if self.torque_off else self.robot.config.relax_torque_pct
        self._say(j.name, "relaxed", f"{why}: torque limit {pct:g} %, the other joints hold")

    def _restore(self, j: Any, why: str) -> None:
        robot = self.robot
        if self.torque_off:  # hold where it is: the goal it had may be far from there now
            present = robot.bus.read_registers(["Present_Position"])["Present_Position"][j.id]
            robot.bus.write_goal_ticks({j.id: present})
            robot._goal_deg[robot.joints.index(j)] = j.to_deg(present)
            robot.bus.enable_torque(j.name)
        else:
            pct = robot.config.torque_limit_pct
            robot.bus.write(self.register, j.name, self._raw(pct), normalize=False)
        del self.relaxed[j.id]
        self._say(j.name, "restored", why)

    def _say(self, joint: str, what: str, why: str) -> None:
        self.log.append((joint, what, why))
        message = f"{joint} {what} ({why})"
        logger.warning(message)
        print(f"dexhand: {message}", file=sys.stderr, flush=True)
