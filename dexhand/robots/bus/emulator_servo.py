"""One emulated servo: a register file laid out like the real model, and its motion model.

The addresses, sizes and sign encodings come from lerobot's control tables; the motion is a
first-order lag toward the goal, within the mechanical end stops of the servo's mounting. The
load is the position error's, capped by the torque limit; with ``heat_c_per_s`` set the servo
heats under load and cools toward ambient (a finger pressed on an object in a long grasp),
flagging overheat at its temperature limit.
"""

from __future__ import annotations

import math
import time

from lerobot.motors.dynamixel import tables as dxl_tables
from lerobot.motors.feetech import tables as ft_tables

from dexhand.robots.bus.protocol import (
    DXL_ERR_ACCESS,
    DYNAMIXEL_HW_ERROR_BITS,
    FEETECH_ERROR_BITS,
    ticks_per_degree,
)

AMBIENT_C = 32.0


class RegisterLayout:
    """Register addresses, sizes, byte order and sign encodings of one servo model."""

    def __init__(self, protocol: str, model: str):
        self.protocol = protocol
        if protocol == "dynamixel":
            self.table = dxl_tables.MODEL_CONTROL_TABLE[model]
            self.resolution = dxl_tables.MODEL_RESOLUTION[model]
            self.model_number = dxl_tables.MODEL_NUMBER_TABLE[model]
            self.signed = {
                k: ("twos", n) for k, n in dxl_tables.MODEL_ENCODING_TABLE[model].items()
            }
            self.big_endian = False
        else:
            self.table = ft_tables.MODEL_CONTROL_TABLE[model]
            self.resolution = ft_tables.MODEL_RESOLUTION[model]
            self.model_number = ft_tables.MODEL_NUMBER_TABLE[model]
            enc = ft_tables.MODEL_ENCODING_TABLE[model]
            self.signed = {k: ("signmag", b) for k, b in enc.items()}
            self.big_endian = protocol == "feetech-scs"
            if ft_tables.MODEL_PROTOCOL[model] != (1 if self.big_endian else 0):
                raise ValueError(f"model {model!r} does not speak {protocol}")
        self.size = 256
        self.ticks_per_deg = ticks_per_degree(model, self.resolution)
        # name -> (address, size, encoding, sign bit): what get/set need, looked up once
        # (the emulator answers every request in Python: this keeps a register access cheap).
        self.codec = {
            name: (addr, n, *self._encoding(name)) for name, (addr, n) in self.table.items()
        }
        self.byteorder = "big" if self.big_endian else "little"

    def _encoding(self, name: str) -> tuple[str, int]:
        kind = self.signed.get(name)
        return (kind[0], kind[1]) if kind else ("unsigned", 0)

    def has(self, name: str) -> bool:
        return name in self.table

    def encode(self, name: str, value: int) -> bytes:
        _, n, kind, bit = self.codec[name]
        value = int(value)
        if kind == "signmag":
            mag = min(abs(value), (1 << bit) - 1)
            value = mag | ((1 << bit) if value < 0 else 0)
        elif kind == "twos":
            value &= (1 << (8 * n)) - 1
        else:
            value = max(0, min(value, (1 << (8 * n)) - 1))
        return value.to_bytes(n, self.byteorder)

    def decode(self, name: str, raw: bytes) -> int:
        _, n, kind, bit = self.codec[name]
        value = int.from_bytes(raw, self.byteorder)
        if kind == "signmag":
            mag = value & ((1 << bit) - 1)
            return -mag if (value >> bit) & 1 else mag
        if kind == "twos" and value & (1 << (8 * n - 1)):
            return value - (1 << (8 * n))
        return value


class EmulatedServo:
    """One servo: a register file plus a first-order motion model in encoder ticks.

    ``actual`` is the mechanical encoder position (before any homing offset) as a float.
    The hand's joint angle is ``direction * (actual - zero_actual) * 360 / resolution``.
    """

    def __init__(
        self,
        sid: int,
        layout: RegisterLayout,
        zero_actual: float,
        direction: int,
        stops: tuple[float, float],
        tau_s: float,
    ):
        self.id = sid
        self.lay = layout
        self.mem = bytearray(layout.size)
        self.zero_actual = zero_actual
        self.direction = direction
        self.stops = stops  # mechanical end stops in actual ticks (lo, hi)
        self.tau_s = tau_s
        self.actual = zero_actual
        self.velocity = 0.0  # ticks/s
        self.t_last = time.monotonic()
        self.heat_c_per_s = 0.0  # heating at 100 % load (0: the temperature follows the load)
        self.cool_tau_s = 0.5  # time constant of cooling toward ambient
        self.temp_c = AMBIENT_C
        self.load = 0  # 0.1 % of maximum torque, signed
        self._factory_defaults()

    # -- registers ---------------------------------------------------------------------------
    def get(self, name: str) -> int:
        addr, n = self.lay.codec[name][:2]
        return self.lay.decode(name, self.mem[addr : addr + n])

    def set(self, name: str, value: int) -> None:
        codec = self.lay.codec.get(name)
        if codec is not None:
            self.mem[codec[0] : codec[0] + codec[1]] = self.lay.encode(name, value)

    def _factory_defaults(self) -> None:
        dyn = self.lay.protocol == "dynamixel"
        res = self.lay.resolution
        self.set("Model_Number", self.lay.model_number)
        self.set("ID", self.id)
        if dyn:
            for name, value in (
                ("Firmware_Version", 52),
                ("Baud_Rate", 3),
                ("Operating_Mode", 3),
                ("Return_Delay_Time", 250),
                ("Temperature_Limit", 70),
                ("Max_Voltage_Limit", 70),
                ("Min_Voltage_Limit", 35),
                ("PWM_Limit", 885),
                ("Goal_PWM", 885),  # the PWM_Limit at boot
                ("Current_Limit", 1750),
                ("Velocity_Limit", 445),
                ("Status_Return_Level", 2),
                ("Position_P_Gain", 400),
                ("Present_Input_Voltage", 50),
            ):
                self.set(name, value)
        else:
            for name, value in (
                ("Firmware_Major_Version", 3),
                ("Firmware_Minor_Version", 10),
                ("Return_Delay_Time", 250),
                ("Max_Temperature_Limit", 70),
                ("Max_Voltage_Limit", 140),
                ("Min_Voltage_Limit", 40),
                ("Max_Torque_Limit", 1000),
                ("Torque_Limit", 1000),
                ("P_Coefficient", 32),
                ("D_Coefficient", 32),
                ("Protection_Current", 500),
                ("Present_Voltage", 120),
            ):
                self.set(name, value)
        self.set("Min_Position_Limit", 0)
        self.set("Max_Position_Limit", res - 1)
        self.set("Present_Temperature", 32)
        self.set("Goal_Position", self.present_from_actual(self.actual))
        self.refresh()

    # -- position spaces ---------------------------------------------------------------------
    def _offset(self) -> int:
        return self.get("Homing_Offset") if self.lay.has("Homing_Offset") else 0

    def present_from_actual(self, actual: float) -> int:
        """Encoder ticks as the servo reports them (after its homing offset)."""
        res = self.lay.resolution
        tick = int(round(actual))
        if self.lay.protocol == "dynamixel":  # Present = Actual + Homing_Offset
            return tick + self._offset()
        if self.lay.protocol == "feetech-sts":  # Present = Actual - Homing_Offset, wrapped
            return (tick - self._offset()) % res
        return max(0, min(res - 1, tick))

    def actual_from_present(self, present: int) -> float:
        if self.lay.protocol == "dynamixel":
            return float(present - self._offset())
        if self.lay.protocol == "feetech-sts":
            return float((present + self._offset()) % self.lay.resolution)
        return float(present)

    def goal_actual(self) -> float:
        goal = self.get("Goal_Position")
        lo, hi = self.get("Min_Position_Limit"), self.get("Max_Position_Limit")
        if hi > lo:  # the servo refuses to go beyond its position limits
            goal = max(lo, min(hi, goal))
        return self.actual_from_present(goal)

    # -- motion model ------------------------------------------------------------------------
    def update(self, now: float | None = None) -> None:
        """Integrate the first-order model up to ``now`` and refresh the Present_* registers."""
        self.refresh(self._integrate(now))

    def _integrate(self, now: float | None = None) -> float:
        """Move ``actual`` up to ``now``; returns the goal (actual ticks) it moved toward."""
        now = time.monotonic() if now is None else now
        dt = max(0.0, now - self.t_last)
        self.t_last = now
        goal = self.goal_actual()
        if dt > 0 and self.get("Torque_Enable"):
            target = min(max(goal, self.stops[0]), self.stops[1])
            before = self.actual
            self.actual += (target - self.actual) * (1.0 - math.exp(-dt / self.tau_s))
            self.velocity = (self.actual - before) / dt
        elif dt > 0:
            self.velocity = 0.0
        if dt > 0 and self.heat_c_per_s:
            rise = (
                self.heat_c_per_s * abs(self.load) / 1000
                - (self.temp_c - AMBIENT_C) / self.cool_tau_s
            )
            self.temp_c += dt * rise
        return goal

    def refresh(self, goal: float | None = None) -> None:
        """Write the Present_* registers from the motion state (``goal``: goal_actual())."""
        res = self.lay.resolution
        torque = bool(self.get("Torque_Enable"))
        if goal is None:
            goal = self.goal_actual()
        error = (goal - self.actual) if torque else 0.0
        cap = self.get("Torque_Limit") if self.lay.has("Torque_Limit") else 1000
        self.load = load = max(-cap, min(cap, int(round(error * 4.0))))  # 0.1 % of max torque
        self.set("Present_Position", self.present_from_actual(self.actual))
        if self.lay.protocol == "dynamixel":
            self.set("Present_Velocity", int(round(self.velocity * 60.0 / res / 0.229)))
            self.set("Present_Current", int(round(load * 1.75)))  # mA, 1750 mA at 100 %
            self.set("Moving", int(abs(self.velocity) > 5))
        else:
            self.set("Present_Velocity", int(round(self.velocity)))  # steps/s
            self.set("Present_Load", load)
            self.set("Moving", int(abs(self.velocity) > 5))
        heated = round(self.temp_c) if self.heat_c_per_s else AMBIENT_C + abs(load) // 100
        self.set("Present_Temperature", int(heated))

    def own_error_bits(self) -> int:
        """The status error bits the servo raises itself: overheat at its temperature limit."""
        name = "Temperature_Limit" if self.lay.protocol == "dynamixel" else "Max_Temperature_Limit"
        if self.get("Present_Temperature") < self.get(name):
            return 0
        if self.lay.protocol == "dynamixel":
            self.set("Hardware_Error_Status", DYNAMIXEL_HW_ERROR_BITS["overheat"])
            return 0x80  # the alert bit: the reason is in Hardware_Error_Status
        return FEETECH_ERROR_BITS["overheat"]

    def write_bytes(self, addr: int, data: bytes) -> int:
        """Apply a register write; returns a Dynamixel error number (0 = accepted).

        The motion is integrated up to the write (under the old goal); the Present_* registers
        are written when they are next read (every read refreshes them first), so a sync write
        of 16 goals costs 16 integrations, not 32 refreshes."""
        if self.lay.protocol == "dynamixel" and addr < 64 and self.get("Torque_Enable"):
            return DXL_ERR_ACCESS  # the EEPROM area (0..63) is locked while torque is on
        self._integrate()
        torque_addr = self.lay.table["Torque_Enable"][0]
        was_on = self.get("Torque_Enable")
        self.mem[addr : addr + len(data)] = data
        if addr <= torque_addr < addr + len(data) and self.get("Torque_Enable") and not was_on:
            # Enabling torque holds the present position instead of jumping to a stale goal.
            goal_addr = self.lay.table["Goal_Position"][0]
            if not addr <= goal_addr < addr + len(data):
                self.set("Goal_Position", self.present_from_actual(self.actual))
        return 0

    def read_bytes(self, addr: int, length: int) -> bytes:
        self.update()
        return bytes(self.mem[addr : addr + length])

    # -- joint-space helpers for tests ---------------------------------------------------------
    def joint_deg(self) -> float:
        return self.direction * (self.actual - self.zero_actual) / self.lay.ticks_per_deg

    def set_joint_deg(self, deg: float) -> None:
        """Move the joint by hand (meaningful with torque off), within its end stops."""
        self.update()
        actual = self.zero_actual + self.direction * deg * self.lay.ticks_per_deg
        self.actual = min(max(actual, self.stops[0]), self.stops[1])
        self.refresh()
