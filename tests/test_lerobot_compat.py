"""The private lerobot API that dexhand.lerobot_compat relies on is still there."""

from __future__ import annotations

import inspect

from dexhand import lerobot_compat as compat


def test_pinned_lerobot_version_is_installed():
    assert compat.installed_lerobot_version() == "0.6.1"


def test_every_private_name_still_exists():
    assert compat.missing_private_names() == []


def test_bus_overrides_are_real_overrides():
    """Each listed hook exists on lerobot's MotorsBus and our checked bus replaces it."""
    from lerobot.motors.motors_bus import MotorsBus

    from dexhand.robots.bus.dynamixel import CheckedDynamixelBus
    from dexhand.robots.bus.feetech import CheckedFeetechBus

    for name in compat.BUS_OVERRIDES:
        base = inspect.signature(getattr(MotorsBus, name))
        for bus in (CheckedFeetechBus, CheckedDynamixelBus):
            ours = getattr(bus, name)
            assert ours is not getattr(MotorsBus, name), f"{bus.__name__}.{name} not overridden"
            assert list(inspect.signature(ours).parameters)[:1] == list(base.parameters)[:1]


def test_robot_and_commands_use_no_private_lerobot_name_directly():
    """Private lerobot calls go through compat only (grep of the runtime modules)."""
    import re
    from pathlib import Path

    import dexhand

    root = Path(dexhand.__file__).parent
    private_call = re.compile(r"\.(_encode_sign|_decode_sign|_id_to_name|_setup_sync_reader)\(")
    offenders = [
        str(p.relative_to(root))
        for p in root.rglob("*.py")
        if p.name != "lerobot_compat.py" and private_call.search(p.read_text())
    ]
    assert offenders == []
