"""LeRobot datasets that survive a killed session: atomic writes (``durable``) and the repair of
what an interrupted lerobot session left behind (``repair``)."""
