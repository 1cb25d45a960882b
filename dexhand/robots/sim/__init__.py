"""The MuJoCo twin as the ``dexhand_sim`` LeRobot robot, and the scene around the hand."""

from dexhand.robots import lazy_export

__getattr__ = lazy_export(__name__, "DexHandSim", "dexhand.robots.sim.sim_robot")
