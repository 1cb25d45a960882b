"""A stateful servo-bus emulator on a pseudo-terminal: Feetech STS/SCS and Dynamixel 2.0.

The unmodified lerobot buses (and the ``scservo_sdk`` / ``dynamixel_sdk`` they use) talk to it
byte for byte. Each of the 16 servos has a register file laid out like the real model (the
addresses come from lerobot's control tables), a first-order motion model and a mechanical
mounting (where joint angle 0 sits on its encoder, and its direction), so a calibration can be
checked against the truth. Faults are injected per status reply, by name, from a seeded RNG.

Usage::

    with ServoEmulator("feetech-sts") as emu:
        bus = FeetechMotorsBus(emu.port, motors)
        ...
        emu.present_ticks(3)        # what a correct read of servo 3 returns right now
"""

from __future__ import annotations

import math
import os
import random
import select
import threading
import time
import tty
from dataclasses import dataclass, field

import numpy as np
from lerobot.motors.dynamixel import tables as dxl_tables
from lerobot.motors.feetech import tables as ft_tables

from dexhand.robots.bus.protocol import (
    BROADCAST,
    DXL_ALERT,
    DXL_ERR_ACCESS,
    DYNAMIXEL_HW_ERROR_BITS,
    FEETECH_ERROR_BITS,
    PING,
    PROTOCOLS,
    READ,
    REG_WRITE,
    SYNC_READ,
    SYNC_WRITE,
    WRITE,
    ticks_per_degree,
)

DEFAULT_MODELS = {"feetech-sts": "sts3215", "feetech-scs": "scs0009", "dynamixel": "xl330-m288"}
FAULT_KINDS = ("drop", "corrupt", "truncate", "late", "error_bits", "missing", "disconnect")


@dataclass
class FaultSpec:
    """One fault: ``kind`` from FAULT_KINDS; ``rate`` is the share of replies affected."""

    kind: str
    rate: float | None = None  # default: 1 for missing/error_bits, 0.1 otherwise
    delay_ms: float = 80.0  # for "late"
    motor: int | None = None  # restrict to one servo ID (required for "missing")
    bits: tuple[str, ...] = ("overload",)  # for "error_bits"

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault {self.kind!r}; choose from {', '.join(FAULT_KINDS)}")
        if self.rate is None:
            self.rate = 1.0 if self.kind in ("missing", "error_bits") else 0.1
        if not 0.0 <= self.rate <= 1.0:
            raise ValueError(f"fault rate must be in [0, 1], got {self.rate}")
        if self.kind == "missing" and self.motor is None:
            raise ValueError("fault 'missing' needs a motor ID")
        if self.delay_ms < 0:
            raise ValueError(f"delay_ms must be >= 0, got {self.delay_ms}")
        known = set(FEETECH_ERROR_BITS) | set(DYNAMIXEL_HW_ERROR_BITS)
        unknown = [b for b in self.bits if b not in known]
        if unknown:
            raise ValueError(f"unknown error bits {unknown}; choose from {sorted(known)}")


@dataclass
class EmuStats:
    """Counters for tests and benchmarks."""

    requests: int = 0
    replies: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    bad_packets: int = 0
    faults: dict[str, int] = field(default_factory=dict)


class _Layout:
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

    def has(self, name: str) -> bool:
        return name in self.table

    def encode(self, name: str, value: int) -> bytes:
        _, n = self.table[name]
        kind = self.signed.get(name)
        value = int(value)
        if kind and kind[0] == "signmag":
            bit = kind[1]
            mag = min(abs(value), (1 << bit) - 1)
            value = mag | ((1 << bit) if value < 0 else 0)
        elif kind:
            value &= (1 << (8 * n)) - 1
        else:
            value = max(0, min(value, (1 << (8 * n)) - 1))
        return value.to_bytes(n, "big" if self.big_endian else "little")

    def decode(self, name: str, raw: bytes) -> int:
        value = int.from_bytes(raw, "big" if self.big_endian else "little")
        kind = self.signed.get(name)
        n = len(raw)
        if kind and kind[0] == "signmag":
            bit = kind[1]
            mag = value & ((1 << bit) - 1)
            return -mag if (value >> bit) & 1 else mag
        if kind and value & (1 << (8 * n - 1)):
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
        layout: _Layout,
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
        self._factory_defaults()

    # -- registers ---------------------------------------------------------------------------
    def get(self, name: str) -> int:
        addr, n = self.lay.table[name]
        return self.lay.decode(name, bytes(self.mem[addr : addr + n]))

    def set(self, name: str, value: int) -> None:
        if not self.lay.has(name):
            return
        addr, n = self.lay.table[name]
        self.mem[addr : addr + n] = self.lay.encode(name, value)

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
        now = time.monotonic() if now is None else now
        dt = max(0.0, now - self.t_last)
        self.t_last = now
        if dt > 0 and self.get("Torque_Enable"):
            target = min(max(self.goal_actual(), self.stops[0]), self.stops[1])
            before = self.actual
            self.actual += (target - self.actual) * (1.0 - math.exp(-dt / self.tau_s))
            self.velocity = (self.actual - before) / dt
        elif dt > 0:
            self.velocity = 0.0
        self.refresh()

    def refresh(self) -> None:
        res = self.lay.resolution
        torque = bool(self.get("Torque_Enable"))
        error = (self.goal_actual() - self.actual) if torque else 0.0
        load = max(-1000, min(1000, int(round(error * 4.0))))  # 0.1 % of max torque
        self.set("Present_Position", self.present_from_actual(self.actual))
        if self.lay.protocol == "dynamixel":
            self.set("Present_Velocity", int(round(self.velocity * 60.0 / res / 0.229)))
            self.set("Present_Current", int(round(load * 1.75)))  # mA, 1750 mA at 100 %
            self.set("Moving", int(abs(self.velocity) > 5))
        else:
            self.set("Present_Velocity", int(round(self.velocity)))  # steps/s
            self.set("Present_Load", load)
            self.set("Moving", int(abs(self.velocity) > 5))
        self.set("Present_Temperature", 32 + abs(load) // 100)

    def write_bytes(self, addr: int, data: bytes) -> int:
        """Apply a register write; returns a Dynamixel error number (0 = accepted)."""
        if self.lay.protocol == "dynamixel" and addr < 64 and self.get("Torque_Enable"):
            return DXL_ERR_ACCESS  # the EEPROM area (0..63) is locked while torque is on
        self.update()
        torque_addr = self.lay.table["Torque_Enable"][0]
        was_on = self.get("Torque_Enable")
        self.mem[addr : addr + len(data)] = data
        if addr <= torque_addr < addr + len(data) and self.get("Torque_Enable") and not was_on:
            # Enabling torque holds the present position instead of jumping to a stale goal.
            goal_addr = self.lay.table["Goal_Position"][0]
            if not addr <= goal_addr < addr + len(data):
                self.set("Goal_Position", self.present_from_actual(self.actual))
        self.refresh()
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


class ServoEmulator:
    """16 emulated servos behind one pseudo-terminal, served by a background thread."""

    def __init__(
        self,
        protocol: str = "feetech-sts",
        *,
        model: str | None = None,
        hand=None,
        faults: list[FaultSpec] | None = None,
        seed: int = 0,
        tau_s: float = 0.03,
        stop_margin_deg: float = 3.0,
    ):
        if protocol not in PROTOCOLS:
            raise ValueError(f"unknown protocol {protocol!r}; choose from {', '.join(PROTOCOLS)}")
        if hand is None:
            from dexhand.robots.model.hand_config import load_hand_config

            hand = load_hand_config()
        self.protocol = protocol
        self.model = model or DEFAULT_MODELS[protocol]
        self.layout = _Layout(protocol, self.model)
        self.hand = hand
        self.joint_names = list(hand.joint_names)
        self.faults = list(faults or [])
        self.stats = EmuStats()
        self._rng = random.Random(seed)
        self.servos = self._build_servos(np.random.default_rng(seed), tau_s, stop_margin_deg)
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._master: int | None = None
        self._slave: int | None = None
        self.port: str = ""
        self.connected = False

    def _build_servos(
        self, rng: np.random.Generator, tau_s: float, margin: float
    ) -> dict[int, EmulatedServo]:
        res = self.layout.resolution
        tpd = self.layout.ticks_per_deg
        lower, upper = np.degrees(self.hand.lower), np.degrees(self.hand.upper)
        servos = {}
        for k, sid in enumerate(self.hand.servo_ids):
            # Mounting: joint zero within +-25 deg of the encoder's middle, direction seeded.
            zero = res / 2 + float(rng.uniform(-25, 25)) * tpd
            direction = 1 if rng.random() < 0.5 else -1
            ends = sorted(zero + direction * np.array([lower[k] - margin, upper[k] + margin]) * tpd)
            stops = (max(0.0, ends[0]), min(res - 1.0, ends[1]))
            servos[sid] = EmulatedServo(sid, self.layout, zero, direction, stops, tau_s)
        return servos

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> ServoEmulator:
        master, slave = os.openpty()
        tty.setraw(master)  # no echo, no line discipline: bytes pass through untouched
        tty.setraw(slave)
        self._master, self._slave = master, slave
        self.port = os.ttyname(slave)
        self.connected = True
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, name="servo-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._close_fds()

    def _close_fds(self) -> None:
        for attr in ("_master", "_slave"):
            fd = getattr(self, attr)
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
                setattr(self, attr, None)
        self.connected = False

    def disconnect(self) -> None:
        """Pull the USB cable: the port stops working for the client."""
        with self._lock:
            self._stop.set()
            self._close_fds()

    def __enter__(self) -> ServoEmulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def serve_forever(self) -> None:
        """Block until stopped (for ``dexhand emulate``)."""
        while not self._stop.wait(0.2):
            pass

    # -- truth for tests ---------------------------------------------------------------------
    def present_ticks(self, sid: int) -> int:
        """The Present_Position register value a correct read returns now."""
        with self._lock:
            s = self.servos[sid]
            s.update()
            return s.get("Present_Position")

    def register(self, sid: int, name: str) -> int:
        with self._lock:
            s = self.servos[sid]
            s.update()
            return s.get(name)

    def joint_angles_deg(self) -> np.ndarray:
        with self._lock:
            for s in self.servos.values():
                s.update()
            return np.array([self.servos[i].joint_deg() for i in self.hand.servo_ids])

    def set_joint_angles_deg(self, deg) -> None:
        """Move the hand by hand (joints in servo-ID order, degrees)."""
        deg = np.broadcast_to(np.asarray(deg, float), (len(self.servos),))
        with self._lock:
            for sid, d in zip(self.hand.servo_ids, deg, strict=True):
                self.servos[sid].set_joint_deg(float(d))

    def true_calibration(self) -> dict[str, dict[str, int]]:
        """The calibration that maps these servos onto the hand's joint angles.

        Same fields and meaning as lerobot's MotorCalibration and DexHand's calibration:
        homing_offset puts joint zero at half a turn (in software for SCS servos),
        drive_mode 1 means the servo counts against the joint, range is the joint limits.
        """
        res = self.layout.resolution
        half = (res - 1) // 2
        lower, upper = np.degrees(self.hand.lower), np.degrees(self.hand.upper)
        out = {}
        for k, (name, sid) in enumerate(zip(self.joint_names, self.hand.servo_ids, strict=True)):
            s = self.servos[sid]
            zero = int(round(s.zero_actual))
            offset = half - zero if self.protocol == "dynamixel" else zero - half
            # Joint zero reads half a turn; SCS servos report raw ticks (software offset).
            center = half + offset if self.protocol == "feetech-scs" else half
            limits = np.array([lower[k], upper[k]]) * self.layout.ticks_per_deg
            ends = sorted(center + s.direction * limits)
            out[name] = {
                "id": sid,
                "drive_mode": int(s.direction < 0),
                "homing_offset": offset,
                "range_min": int(math.floor(ends[0])),
                "range_max": int(math.ceil(ends[1])),
            }
        return out

    # -- serving -----------------------------------------------------------------------------
    def _serve(self) -> None:
        buf = bytearray()
        while not self._stop.is_set():
            master = self._master
            if master is None:
                return
            try:
                ready, _, _ = select.select([master], [], [], 0.05)
                if not ready:
                    continue
                chunk = os.read(master, 4096)
            except OSError:
                return
            if not chunk:
                continue
            self.stats.bytes_in += len(chunk)
            buf.extend(chunk)
            while True:
                packet = self._take_packet(buf)
                if packet is None:
                    break
                with self._lock:
                    self._handle(*packet)

    def _send(self, data: bytes) -> None:
        master = self._master
        if master is None:
            return
        try:
            os.write(master, data)
            self.stats.bytes_out += len(data)
        except OSError:
            pass

    # -- framing -----------------------------------------------------------------------------
    def _take_packet(self, buf: bytearray) -> tuple[int, int, bytes] | None:
        """Pop one valid instruction packet (id, instruction, params) from ``buf``."""
        dyn = self.protocol == "dynamixel"
        header = b"\xff\xff\xfd\x00" if dyn else b"\xff\xff"
        while True:
            start = buf.find(header)
            if start < 0:
                del buf[: max(0, len(buf) - len(header) + 1)]
                return None
            del buf[:start]
            if dyn:
                if len(buf) < 7:
                    return None
                total = 7 + int.from_bytes(buf[5:7], "little")
                if len(buf) < total:
                    return None
                pkt = bytes(buf[:total])
                del buf[:total]
                if _crc16(pkt[:-2]) != int.from_bytes(pkt[-2:], "little"):
                    self.stats.bad_packets += 1
                    continue
                body = pkt[7:-2].replace(b"\xff\xff\xfd\xfd", b"\xff\xff\xfd")
                return pkt[4], body[0], body[1:]
            if len(buf) < 4:
                return None
            total = 4 + buf[3]
            if len(buf) < total:
                return None
            pkt = bytes(buf[:total])
            if (~sum(pkt[2:-1])) & 0xFF != pkt[-1]:
                self.stats.bad_packets += 1
                del buf[:2]
                continue
            del buf[:total]
            return pkt[2], pkt[4], pkt[5:-1]

    def _status(self, sid: int, error: int, params: bytes) -> bytes:
        if self.protocol == "dynamixel":
            body = bytes([0x55, error]) + params
            body = body.replace(b"\xff\xff\xfd", b"\xff\xff\xfd\xfd")
            head = b"\xff\xff\xfd\x00" + bytes([sid]) + (len(body) + 2).to_bytes(2, "little")
            pkt = head + body
            return pkt + _crc16(pkt).to_bytes(2, "little")
        pkt = bytes([sid, len(params) + 2, error]) + params
        return b"\xff\xff" + pkt + bytes([(~sum(pkt)) & 0xFF])

    # -- instructions ------------------------------------------------------------------------
    def _u16(self, data: bytes) -> int:
        return int.from_bytes(data[:2], "little")

    def _addr_len(self, params: bytes) -> tuple[int, int, bytes]:
        if self.protocol == "dynamixel":
            return self._u16(params), self._u16(params[2:]), params[4:]
        return params[0], params[1], params[2:]

    def _present(self, sid: int) -> bool:
        """A servo that exists and is not faulted as missing (a missing one hears nothing)."""
        if sid not in self.servos:
            return False
        return not any(f.kind == "missing" and f.motor == sid for f in self.faults)

    def _handle(self, sid: int, inst: int, params: bytes) -> None:
        self.stats.requests += 1
        if inst == PING:
            targets = sorted(self.servos) if sid == BROADCAST else [sid]
            for t in targets:
                if self._present(t):
                    self._reply(t, self._ping_params())
        elif inst in (READ, WRITE, REG_WRITE) and self._present(sid):
            self._single(sid, inst, params)
        elif inst == SYNC_READ and sid == BROADCAST:
            addr, length, ids = self._addr_len(params)
            for t in ids:
                if self._present(t):
                    self._reply(t, self.servos[t].read_bytes(addr, length))
        elif inst == SYNC_WRITE and sid == BROADCAST:
            addr, length, rest = self._addr_len(params)
            for k in range(0, len(rest) - length, length + 1):
                t = rest[k]
                if self._present(t):
                    self.servos[t].write_bytes(addr, rest[k + 1 : k + 1 + length])
        elif inst in (WRITE, REG_WRITE) and sid == BROADCAST:
            for t in list(self.servos):
                if self._present(t):
                    self._write_register(t, params)

    def _write_register(self, sid: int, params: bytes) -> int:
        """Apply a single write; a write to the ID register renumbers the servo."""
        servo = self.servos[sid]
        addr = self._u16(params) if self.protocol == "dynamixel" else params[0]
        data = params[2:] if self.protocol == "dynamixel" else params[1:]
        err = servo.write_bytes(addr, data)
        new_id = servo.get("ID")
        if new_id != sid and not err:
            self.servos[new_id] = self.servos.pop(sid)
            servo.id = new_id
        return err

    def _ping_params(self) -> bytes:
        if self.protocol == "dynamixel":
            return self.layout.model_number.to_bytes(2, "little") + bytes([52])
        return b""

    def _single(self, sid: int, inst: int, params: bytes) -> None:
        servo = self.servos[sid]
        if inst == READ:
            addr, length, _ = self._addr_len(params)
            self._reply(sid, servo.read_bytes(addr, length))
            return
        err = self._write_register(sid, params)
        self._reply(sid, b"", extra_error=err)

    # -- replies with faults -----------------------------------------------------------------
    def _error_byte(self, sid: int, extra: int) -> int:
        bits = 0
        for f in self.faults:
            if f.kind == "error_bits" and f.motor in (None, sid) and self._rng.random() < f.rate:
                self._count("error_bits")
                if self.protocol == "dynamixel":
                    hw = sum(DYNAMIXEL_HW_ERROR_BITS.get(b, 0) for b in f.bits)
                    self.servos[sid].set("Hardware_Error_Status", hw)
                    bits |= DXL_ALERT
                else:
                    bits |= sum(FEETECH_ERROR_BITS.get(b, 0) for b in f.bits)
        return bits | extra

    def _count(self, kind: str) -> None:
        self.stats.faults[kind] = self.stats.faults.get(kind, 0) + 1

    def _reply(self, sid: int, params: bytes, extra_error: int = 0) -> None:
        kinds = []
        for f in self.faults:
            if f.kind == "missing" and f.motor == sid:
                self._count("missing")
                return  # a missing servo never answers
            if (
                f.kind in ("drop", "corrupt", "truncate", "late", "disconnect")
                and f.motor in (None, sid)
                and self._rng.random() < f.rate
            ):
                kinds.append(f)
        pkt = self._status(sid, self._error_byte(sid, extra_error), params)
        self.stats.replies += 1
        for f in kinds:
            self._count(f.kind)
            if f.kind == "drop":
                return
            if f.kind == "disconnect":
                self.disconnect()
                return
            if f.kind == "corrupt":
                pkt = pkt[:-1] + bytes([pkt[-1] ^ 0x5A])
            elif f.kind == "truncate":
                pkt = pkt[: max(1, len(pkt) // 2)]
            elif f.kind == "late":
                time.sleep(f.delay_ms / 1000.0)
        self._send(pkt)


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = (((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)) & 0xFFFF
        table.append(crc)
    return table


_CRC_TABLE = _crc_table()


def _crc16(data: bytes) -> int:
    """Dynamixel protocol 2.0 CRC-16 (polynomial 0x8005, no reflection, init 0)."""
    crc = 0
    for byte in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
    return crc
