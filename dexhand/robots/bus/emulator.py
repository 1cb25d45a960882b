"""A stateful servo-bus emulator on a pseudo-terminal: Feetech STS/SCS and Dynamixel 2.0.

The unmodified lerobot buses (and the ``scservo_sdk`` / ``dynamixel_sdk`` they use) talk to it
byte for byte. Each of the 16 servos has a register file laid out like the real model (the
addresses come from lerobot's control tables), a first-order motion model and a mechanical
mounting (where joint angle 0 sits on its encoder, and its direction), so a calibration can be
checked against the truth. Faults are injected per status reply, by name, from a seeded RNG.
Replies go out as fast as the pty takes them: the emulator adds no wire time, and no delay
except the one a "late" fault asks for (that reply then leaves ``delay_ms`` after its request,
and the replies behind it on the bus wait for it).

This module is the pty server; the servo model is in :mod:`dexhand.robots.bus.emulator_servo`,
the packet codecs in :mod:`dexhand.robots.bus.emulator_packets`, the faults in
:mod:`dexhand.robots.bus.emulator_faults`, the port and its resets in
:mod:`dexhand.robots.bus.emulator_port`. Usage: ``with ServoEmulator("feetech-sts") as emu:``
a bus on ``emu.port``; ``emu.present_ticks(3)`` is what a correct read of servo 3 returns now.
"""

from __future__ import annotations

import math
import os
import random
import select
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dexhand.robots.bus.emulator_faults import (
    FaultSpec,
    check_faults,
    draw_error_bit_faults,
    draw_reply_faults,
    is_missing,
)
from dexhand.robots.bus.emulator_packets import (
    addr_data,
    addr_len,
    ping_params,
    status_packet,
    take_packet,
)
from dexhand.robots.bus.emulator_port import open_pty, point_link, remove_link
from dexhand.robots.bus.emulator_servo import EmulatedServo, RegisterLayout
from dexhand.robots.bus.protocol import (
    BROADCAST,
    DXL_ALERT,
    DYNAMIXEL_HW_ERROR_BITS,
    FEETECH_ERROR_BITS,
    PING,
    PROTOCOLS,
    READ,
    REG_WRITE,
    SYNC_READ,
    SYNC_WRITE,
    WRITE,
)

DEFAULT_MODELS = {"feetech-sts": "sts3215", "feetech-scs": "scs0009", "dynamixel": "xl330-m288"}


@dataclass
class EmuStats:
    """Counters for tests and benchmarks."""

    requests: int = 0
    replies: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    bad_packets: int = 0
    faults: dict[str, int] = field(default_factory=dict)
    held_s: float = 0.0  # how long late replies held the line (nothing else is sent meanwhile)
    port_losses: int = 0  # adapter resets (lose_port)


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
        link: str | Path | None = None,
    ):
        if protocol not in PROTOCOLS:
            raise ValueError(f"unknown protocol {protocol!r}; choose from {', '.join(PROTOCOLS)}")
        if hand is None:
            from dexhand.robots.model.hand_config import load_hand_config

            hand = load_hand_config()
        self.protocol = protocol
        self.model = model or DEFAULT_MODELS[protocol]
        self.layout = RegisterLayout(protocol, self.model)
        self.hand = hand
        self.joint_names = list(hand.joint_names)
        self.faults = list(faults or [])
        check_faults(self.faults, protocol, list(hand.servo_ids))  # no fault that hits nothing
        self.stats = EmuStats()
        self._rng = random.Random(seed)
        self.servos = self._build_servos(np.random.default_rng(seed), tau_s, stop_margin_deg)
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._master: int | None = None
        self._slave: int | None = None
        self.link = Path(link) if link is not None else None  # a by-id link: emulator_port.py
        self.port: str = ""  # what a client opens: the link if there is one, else the pty
        self.pty: str = ""
        self._gone = threading.Event()  # stopped for good: a port lost does not come back
        self.connected = False
        self._t_request = 0.0  # when the request being answered arrived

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
        self._gone.clear()
        self._open()
        return self

    def _open(self) -> None:
        self._master, self._slave, self.pty = open_pty()
        self.port = str(self.link) if self.link is not None else self.pty
        if self.link is not None:
            point_link(self.link, self.pty)
        self.connected = True
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, name="servo-emulator", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._gone.set()
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._close_fds()
        remove_link(self.link)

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
        """Pull the USB cable: the port stops working for the client (the link goes too)."""
        with self._lock:
            self._stop.set()
            self._close_fds()
            remove_link(self.link)

    def lose_port(self, outage_s: float) -> None:
        """The adapter resets: the port goes now and, after ``outage_s`` (inf: never), comes
        back as a new pty, the link moved to it; the servos keep their goals meanwhile."""
        with self._lock:
            self.stats.port_losses += 1
            self.disconnect()
        if math.isfinite(outage_s):
            threading.Thread(target=self._come_back, args=(outage_s,), daemon=True).start()

    def _come_back(self, outage_s: float) -> None:
        if self._gone.wait(outage_s):
            return
        old = self._thread
        if old is not None and old is not threading.current_thread():
            old.join(timeout=2.0)
        with self._lock:
            if not self._gone.is_set() and not self.connected:
                self._open()

    def __enter__(self) -> ServoEmulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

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
                packet = take_packet(buf, self.protocol == "dynamixel", self._count_bad_packet)
                if packet is None:
                    break
                with self._lock:
                    self._t_request = time.monotonic()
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

    def _count_bad_packet(self) -> None:
        self.stats.bad_packets += 1

    # -- instructions ------------------------------------------------------------------------
    def _present(self, sid: int) -> bool:
        """A servo that exists and is not faulted as missing (a missing one hears nothing)."""
        if sid not in self.servos:
            return False
        return not is_missing(self.faults, sid)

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
            addr, length, ids = addr_len(self.protocol == "dynamixel", params)
            for t in ids:
                if self._present(t):
                    self._reply(t, self.servos[t].read_bytes(addr, length))
        elif inst == SYNC_WRITE and sid == BROADCAST:
            addr, length, rest = addr_len(self.protocol == "dynamixel", params)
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
        addr, data = addr_data(self.protocol == "dynamixel", params)
        err = servo.write_bytes(addr, data)
        new_id = servo.get("ID")
        if new_id != sid and not err:
            self.servos[new_id] = self.servos.pop(sid)
            servo.id = new_id
        return err

    def _ping_params(self) -> bytes:
        return ping_params(self.protocol == "dynamixel", self.layout.model_number)

    def _single(self, sid: int, inst: int, params: bytes) -> None:
        servo = self.servos[sid]
        if inst == READ:
            addr, length, _ = addr_len(self.protocol == "dynamixel", params)
            self._reply(sid, servo.read_bytes(addr, length))
            return
        err = self._write_register(sid, params)
        self._reply(sid, b"", extra_error=err)

    # -- replies with faults -----------------------------------------------------------------
    def _error_byte(self, sid: int, extra: int) -> int:
        bits = self.servos[sid].own_error_bits()
        for f in draw_error_bit_faults(self.faults, self._rng, sid):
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
        kinds = draw_reply_faults(self.faults, self._rng, sid)
        if kinds is None:
            self._count("missing")
            return  # a missing servo never answers
        error = self._error_byte(sid, extra_error)
        pkt = status_packet(self.protocol == "dynamixel", sid, error, params)
        self.stats.replies += 1
        for f in kinds:
            self._count(f.kind)
            if f.kind == "drop":
                return
            if f.kind == "disconnect":
                self.disconnect()
                return
            if f.kind == "reopen":
                self.lose_port(f.outage_s)
                return
            if f.kind == "corrupt":
                pkt = pkt[:-1] + bytes([pkt[-1] ^ 0x5A])
            elif f.kind == "truncate":
                pkt = pkt[: max(1, len(pkt) // 2)]
            elif f.kind == "late":  # D after its request: late replies of one request overlap
                wait = self._t_request + f.delay_ms / 1000.0 - time.monotonic()
                if wait > 0:
                    self.stats.held_s += wait
                    time.sleep(wait)
        self._send(pkt)
