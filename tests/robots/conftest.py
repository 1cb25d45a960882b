"""The bus fixtures every robot test may request: an emulator factory, the protocol parameter,
a robot factory (tests/robots/bus_fixtures.py)."""

from bus_fixtures import emulator_factory, protocol, robot_factory  # noqa: F401
