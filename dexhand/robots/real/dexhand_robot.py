"""The ``dexhand`` LeRobot robot: 16 bus servos (Feetech STS/SCS or Dynamixel) as one hand.

Joint angles are degrees in the hand's convention (``configs/hand``), in servo-ID order, under
the keys ``<joint>.pos``. The bus is lerobot's own, with checked transactions
(:mod:`dexhand.robots.bus.checked_bus`); ticks are mapped to degrees by DexHand's calibration
(:mod:`dexhand.robots.real.calibration`), not by lerobot's normalisation, whose degree mode ignores
the drive direction and centres every joint on its range instead of its zero.

Safety, in ``send_action``: the contract of :mod:`dexhand.robots.safety` (joint limits,
``max_relative_target`` degrees per call counted from the previous goal by default, an action
with NaN/inf in any joint rejected whole), and the returned action is exactly what was written
(after tick quantisation, which rounds inward). Torque limits are written in ``configure``; on
``disconnect`` the hand holds its pose or goes limp (``disconnect_behavior``).
"""

from __future__ import annotations

import logging
import sys
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from lerobot.cameras import make_cameras_from_configs
from lerobot.motors import Motor, MotorCalibration, MotorNormMode
from lerobot.robots import Robot
from lerobot.utils.decorators import check_if_already_connected, check_if_not_connected
from lerobot.utils.utils import enter_pressed

from dexhand.robots import record_hook
from dexhand.robots.bus.checked_bus import BusOptions
from dexhand.robots.bus.dynamixel import CheckedDynamixelBus
from dexhand.robots.bus.factory import make_bus
from dexhand.robots.bus.feetech import CheckedFeetechBus
from dexhand.robots.bus.protocol import ticks_per_degree
from dexhand.robots.model.hand_config import HandConfig, load_hand_config
from dexhand.robots.real.calibration import (
    CalibrationError,
    JointMap,
    TickMaps,
    load_calibration,
    make_joint_maps,
    save_calibration,
    validate_calibration,
)
from dexhand.robots.real.calibration_procedure import record_calibration
from dexhand.robots.real.config_dexhand import DexHandConfig
from dexhand.robots.real.operator_outcome import OperatorOutcome
from dexhand.robots.real.reconnect import PortKeeper, recheck_servos
from dexhand.robots.real.relax import Relaxer
from dexhand.robots.real.servo_settings import extra_register, to_unit, write_limits
from dexhand.robots.safety import action_targets, step_window

logger = logging.getLogger(__name__)


class DexHand(OperatorOutcome, Robot):
    """The hand on lerobot's Feetech or Dynamixel bus (see the module docstring)."""

    config_class = DexHandConfig
    name = "dexhand"

    def __init__(self, config: DexHandConfig):
        self.config = config
        self.hand: HandConfig = load_hand_config(config.hand_config)
        self.protocol = config.protocol
        family = "dynamixel" if config.protocol == "dynamixel" else "feetech"
        self.family = family
        self.model = config.model or self.hand.servos[config.protocol].model
        motors = {
            name: Motor(sid, self.model, MotorNormMode.DEGREES)
            for name, sid in zip(self.hand.joint_names, self.hand.servo_ids, strict=True)
        }
        options = BusOptions(
            timeout_margin_ms=config.timeout_margin_ms,
            retries=config.retries,
            on_servo_error="keep" if config.relax else config.on_servo_error,  # relax.py
        )
        self.bus: CheckedFeetechBus | CheckedDynamixelBus = make_bus(
            config.protocol, config.port, motors, options
        )
        self.bus.port_handler.baudrate = config.baudrate
        self.resolution = self.bus.model_resolution_table[self.model]
        self.ticks_per_deg = ticks_per_degree(self.model, self.resolution)
        self.joints: list[JointMap] = []
        self._goal_deg = np.zeros(0)  # the goals last written, degrees, in self.joints order
        self._current_limit_raw: dict[int, int] = {}
        # Interactive hooks; tests and scripts replace them to calibrate without a person.
        self.prompt = input
        self.sweep_done = enter_pressed
        super().__init__(config)  # loads calibration_dir/<id>.json when present
        if config.calibration_file is not None and not self.calibration:
            self._load_calibration()
        self.bus.calibration = self.calibration
        self.cameras = make_cameras_from_configs(config.cameras)
        self.relaxer = Relaxer(self)
        self.keeper = PortKeeper(
            self.bus, config.reconnect_s, config.reconnect_backoff_s, lambda: recheck_servos(self)
        )

    # -- features -------------------------------------------------------------------------------
    @cached_property
    def _extras(self) -> list[str]:
        c = self.config
        return [
            s
            for s, on in (
                ("vel", c.use_velocity),
                ("load", c.use_load),
                ("temp", c.use_temperature),
            )
            if on
        ]

    @cached_property
    def observation_features(self) -> dict[str, Any]:
        feats: dict[str, Any] = {f"{j}.pos": float for j in self.hand.joint_names}
        for suffix in self._extras:
            feats.update({f"{j}.{suffix}": float for j in self.hand.joint_names})
        feats.update(self.relaxer.features(self.hand.joint_names))
        for key, cam in self.config.cameras.items():
            feats[key] = (cam.height, cam.width, 3)
        return feats

    @cached_property
    def action_features(self) -> dict[str, type]:
        return {f"{j}.pos": float for j in self.hand.joint_names}

    # -- calibration ----------------------------------------------------------------------------
    def _load_calibration(self, fpath: Path | None = None) -> None:
        """Load and validate; errors name the file and the joint."""
        if fpath is None:  # an explicit calibration_file wins over calibration_dir/<id>.json
            fpath = Path(self.config.calibration_file or self.calibration_fpath)
        cal = load_calibration(fpath)
        self._validate(cal, str(fpath))
        self.calibration = cal
        self._set_joint_maps()

    def _validate(self, cal: dict[str, MotorCalibration], source: str) -> None:
        validate_calibration(
            cal,
            self.hand,
            self.protocol,
            self.resolution,
            self.ticks_per_deg,
            self.config.calibration_tolerance_deg,
            source,
        )

    def _set_joint_maps(self) -> None:
        self.joints = make_joint_maps(
            self.calibration, self.hand, self.protocol, self.resolution, self.ticks_per_deg
        )
        # The calibrated limits, once (send_action needs them on every call).
        self._lower_deg = np.array([j.lower_deg for j in self.joints])
        self._upper_deg = np.array([j.upper_deg for j in self.joints])
        self._tick_maps = TickMaps(self.joints)
        self._joint_ids = [j.id for j in self.joints]
        self._joint_names = [j.name for j in self.joints]
        self._action_keys = [f"{n}.pos" for n in self._joint_names]

    @property
    def is_calibrated(self) -> bool:
        """A calibration is loaded and the servos hold its offsets and limits."""
        if not self.calibration or not self.bus.is_connected:
            return bool(self.calibration)
        on_servos = self.bus.read_calibration()
        for name, c in self.calibration.items():
            s = on_servos[name]
            if (s.range_min, s.range_max) != (c.range_min, c.range_max):
                return False
            if self.protocol != "feetech-scs" and s.homing_offset != c.homing_offset:
                return False
        return True

    def _apply_calibration(self) -> None:
        """Write the loaded calibration to the servos unless they already hold it."""
        if self.is_calibrated:
            return
        self.bus.disable_torque()
        self.bus.write_calibration(self.calibration)

    def calibrate(self) -> None:
        """Plain-terminal calibration (``lerobot-calibrate --robot.type=dexhand``).

        With ``calibration_file`` set it just applies and saves that file; otherwise it asks for
        the homing pose, a positive pose and a sweep through every joint's range
        (:mod:`dexhand.robots.real.calibration_procedure`).
        """
        if self.config.calibration_file is not None:
            self._apply_calibration()
            self._save_calibration()
            print(f"Applied {self.config.calibration_file}; saved to {self.calibration_fpath}")
            return
        cal = record_calibration(
            self.bus,
            self.hand,
            self.protocol,
            self.resolution,
            self.ticks_per_deg,
            self._read_raw,
            self.prompt,
            self.sweep_done,
        )
        self._validate(cal, "calibration just recorded")
        self.calibration = cal
        self._set_joint_maps()
        self.bus.write_calibration(cal)
        self._save_calibration()
        print(f"Calibration saved to {self.calibration_fpath}")

    def _save_calibration(self, fpath: Path | None = None) -> None:
        save_calibration(self.calibration_fpath if fpath is None else Path(fpath), self.calibration)

    # -- connection -----------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self.bus.is_connected and all(c.is_connected for c in self.cameras.values())

    @check_if_already_connected
    def connect(self, calibrate: bool = True) -> None:
        self.bus.connect()
        try:
            if self.calibration:
                self._apply_calibration()
            elif calibrate:
                if not sys.stdin.isatty():
                    raise CalibrationError(
                        f"no calibration for robot id {self.id!r} (looked for "
                        f"{self.calibration_fpath}) and no terminal to calibrate in: run "
                        "`lerobot-calibrate --robot.type=dexhand ...` or pass "
                        "--robot.calibration_file=FILE"
                    )
                self.calibrate()
            if self.calibration:
                self.configure()
        except BaseException:
            self.bus.disconnect(disable_torque=False)
            raise
        for cam in self.cameras.values():
            cam.connect()
        self.keeper.connected()
        record_hook.install()  # lerobot-record's loops reach bind_record_loop
        logger.info("%s connected on %s (%s)", self, self.config.port, self.protocol)

    def bind_record_loop(self, events: dict | None, recording: bool) -> None:
        """lerobot-record starts a loop (:mod:`dexhand.robots.record_hook`): a lost port during
        an episode has it re-recorded (:mod:`dexhand.robots.real.reconnect`)."""
        self.keeper.bind_record_loop(events, recording)

    def configure(self) -> None:
        """Servo settings, torque/current limits, then hold the present pose with torque on."""
        bus, c = self.bus, self.config
        bus.disable_torque()
        bus.configure_motors()
        self._current_limit_raw.update(
            write_limits(bus, self.family, self.protocol, c.torque_limit_pct, c.current_limit)
        )
        present = self._read_registers(["Present_Position"])["Present_Position"]
        self._write_goal_ticks(present)
        self._goal_deg = np.array([j.to_deg(present[j.id]) for j in self.joints])
        bus.enable_torque()

    def setup_motors(self) -> None:
        """``lerobot-setup-motors``: give each servo its ID and the bus baud rate, one by one."""
        for motor in reversed(self.bus.motors):
            self.prompt(f"Connect the controller board to the '{motor}' servo only, press ENTER.")
            self.bus.setup_motor(motor)
            print(f"'{motor}' servo ID set to {self.bus.motors[motor].id}")

    @check_if_not_connected
    def disconnect(self) -> None:
        """Release the port whatever state the bus is in (the bus logs a failed torque off)."""
        hold = self.config.disconnect_behavior == "hold"
        self.bus.disconnect(disable_torque=not hold)
        for cam in self.cameras.values():
            cam.disconnect()
        logger.info("%s disconnected (%s)", self, self.config.disconnect_behavior)

    # -- reading --------------------------------------------------------------------------------
    def _read_registers(self, names: list[str]) -> dict[str, dict[int, int]]:
        return self.keeper.call(lambda: self.bus.read_registers(names))

    def _read_raw(self) -> dict[str, int]:
        ticks = self._read_registers(["Present_Position"])["Present_Position"]
        return {self.bus.name_of(i): t for i, t in ticks.items()}

    def _require_calibration(self) -> None:
        if not self.joints:
            raise CalibrationError(
                f"{self} is not calibrated: run `lerobot-calibrate --robot.type=dexhand` or pass "
                "--robot.calibration_file"
            )

    @check_if_not_connected
    def get_observation(self) -> dict[str, Any]:
        self._require_calibration()
        names = ["Present_Position"]
        regs = {s: extra_register(self.family, s) for s in self._extras}
        reading = names + list(regs.values())
        values = self._read_registers(reading + self.relaxer.watch(reading))
        obs: dict[str, Any] = {}
        pos = values["Present_Position"]
        for j in self.joints:
            obs[f"{j.name}.pos"] = j.to_deg(pos[j.id])
        for suffix, reg in regs.items():
            for j in self.joints:
                raw = values[reg][j.id]
                obs[f"{j.name}.{suffix}"] = to_unit(
                    self.family, suffix, j, raw, self._current_limit_raw
                )
        obs.update(self.keeper.call(lambda: self.relaxer.check(values)))
        for key, cam in self.cameras.items():
            obs[key] = cam.read_latest()
        return obs

    # -- writing --------------------------------------------------------------------------------
    @check_if_not_connected
    def send_action(self, action: dict[str, Any]) -> dict[str, float]:
        """Clamp, step-limit, quantise and write; returns the goals exactly as written."""
        self._require_calibration()
        previous = self._goal_deg
        wanted = self._parse_action(action, previous)
        if self.config.step_reference == "present_position":
            present = self._read_registers(["Present_Position"])["Present_Position"]
            reference = np.array([j.to_deg(present[j.id]) for j in self.joints])
        else:
            reference = previous
        los, his = step_window(
            reference, self._lower_deg, self._upper_deg, self.config.max_relative_target
        )
        goals = np.clip(wanted, los, his)
        ticks = self._tick_maps.to_ticks(goals, los, his, reference)  # inside [lo, hi]
        degs = self._tick_maps.to_deg(ticks)
        self._write_goal_ticks(dict(zip(self._joint_ids, ticks.astype(int).tolist(), strict=True)))
        self._goal_deg = degs
        return dict(zip(self._action_keys, degs.tolist(), strict=True))

    def _parse_action(self, action: dict[str, Any], previous: np.ndarray) -> np.ndarray:
        """Targets in ``self.joints`` order; missing joints keep ``previous`` (their goals)."""
        return action_targets(action, self._joint_names, previous, who=str(self))

    def _write_goal_ticks(self, ticks: dict[int, int]) -> None:
        self.keeper.call(lambda: self.bus.write_goal_ticks(ticks))
