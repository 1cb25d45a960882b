"""Design optimisation of the hand from human motion: the design space, objectives, report."""
