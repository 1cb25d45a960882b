"""Configuration of the scripted expert teleoperator (``--teleop.type=dexhand_expert``).

Kept apart from :mod:`dexhand.people.expert_teleop` (LeRobot's ``config_<name>.py`` layout:
its plugin factory finds ``DexHandExpert`` by dropping ``config_`` from this module's name).
"""

from dataclasses import dataclass

from lerobot.teleoperators import TeleoperatorConfig

from dexhand.tasks import OBJECT_TASKS


@TeleoperatorConfig.register_subclass("dexhand_expert")
@dataclass(kw_only=True)
class DexHandExpertConfig(TeleoperatorConfig):
    """The env's scripted expert of an object task, driving ``dexhand_sim`` under lerobot-record."""

    # The object task whose expert drives; None: the robot's ``--robot.task``.
    task: str | None = None

    def __post_init__(self) -> None:
        if self.task is not None and self.task not in OBJECT_TASKS:
            raise ValueError(
                f"teleop.task {self.task!r} has no scripted expert; use one of {list(OBJECT_TASKS)}"
            )
