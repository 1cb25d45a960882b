"""``--robot.type=dexhand``: the configuration of the real hand (LeRobot's config-per-robot file).

Kept apart from :mod:`dexhand.robots.real.dexhand_robot` as lerobot keeps ``config_<robot>.py``
beside ``<robot>.py``: the options are readable without the bus and its SDKs being touched.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from lerobot.cameras import CameraConfig
from lerobot.robots import RobotConfig

from dexhand.robots.bus.protocol import PROTOCOLS
from dexhand.robots.safety import validate_options

DISCONNECT_BEHAVIORS = ("torque_off", "hold")


@RobotConfig.register_subclass("dexhand")
@dataclass
class DexHandConfig(RobotConfig):
    """``--robot.type=dexhand``: the real hand on a serial bus."""

    # Serial port of the USB-to-TTL adapter (``lerobot-find-port``), or a ``dexhand emulate`` pty.
    port: str
    # "feetech-sts" (protocol 0, sync read), "feetech-scs" (protocol 1) or "dynamixel" (2.0).
    protocol: str = "feetech-sts"
    # Servo model name as lerobot knows it; default: the hand config's model for the protocol.
    model: str | None = None
    # Hand description YAML (default: the packaged configs/hand/dexhand.yaml).
    hand_config: Path | None = None
    baudrate: int = 1_000_000
    # A calibration file to use instead of calibration_dir/<id>.json (non-interactive use).
    calibration_file: Path | None = None
    # How far a calibrated range may fall short of a joint limit (degrees).
    calibration_tolerance_deg: float = 5.0
    # Bus robustness (see dexhand.robots.bus.checked_bus): a reply is waited for during the
    # transaction's wire time plus this margin (USB latency; 2-5 ms is enough with a low-latency
    # adapter); each servo gets 1 + retries attempts per transaction.
    timeout_margin_ms: float = 20.0
    retries: int = 5
    on_servo_error: str = "raise"
    # Safety (dexhand.robots.safety): degrees per send_action (None: no step limit), counted
    # from the previous goal by default ("present_position" costs one bus read per command).
    max_relative_target: float | None = 10.0
    step_reference: str = "previous_goal"
    torque_limit_pct: float = 60.0  # of the servo's maximum torque (PWM for Dynamixel)
    current_limit: int | None = None  # raw Protection_Current / Current_Limit, if set
    disconnect_behavior: str = "torque_off"  # or "hold"
    # Extra observation features.
    use_velocity: bool = False  # <joint>.vel, deg/s
    use_load: bool = False  # <joint>.load, % of maximum torque (Dynamixel: of current limit)
    use_temperature: bool = False  # <joint>.temp, deg C
    # A lost port (an adapter that resets): retry it for this long, holding the last goal,
    # then go on; 0: the loss ends the session (dexhand.robots.real.reconnect).
    reconnect_s: float = 0.0
    reconnect_backoff_s: float = 0.05  # first wait between tries; doubles up to 1 s
    # A hot or overloaded servo relaxes instead of ending the session (dexhand.robots.real.relax):
    # a persistent overload/overheat flag or relax_temperature_c lowers that joint's torque
    # limit to relax_torque_pct (0: torque off) until it clears and is relax_cooling_c cooler.
    relax: bool = False
    relax_temperature_c: float = 60.0
    relax_torque_pct: float = 20.0
    relax_cooling_c: float = 5.0
    cameras: dict[str, CameraConfig] = field(default_factory=dict)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"robot.protocol {self.protocol!r} is not one of {PROTOCOLS}")
        if self.disconnect_behavior not in DISCONNECT_BEHAVIORS:
            raise ValueError(
                f"robot.disconnect_behavior {self.disconnect_behavior!r} is not one of "
                f"{DISCONNECT_BEHAVIORS}"
            )
        validate_options(self.max_relative_target, self.step_reference, "robot")
        if not 0 < self.torque_limit_pct <= 100:
            raise ValueError(
                f"robot.torque_limit_pct must be in (0, 100], got {self.torque_limit_pct}"
            )
        if self.reconnect_s < 0 or self.reconnect_backoff_s <= 0:
            raise ValueError("robot.reconnect_s must be >= 0 and reconnect_backoff_s > 0")
        if self.relax and not 0 <= self.relax_torque_pct < self.torque_limit_pct:
            raise ValueError("robot.relax_torque_pct must be in [0, torque_limit_pct)")
        if self.on_servo_error not in ("raise", "warn"):
            raise ValueError(
                f"robot.on_servo_error must be 'raise' or 'warn', got {self.on_servo_error!r}"
            )
