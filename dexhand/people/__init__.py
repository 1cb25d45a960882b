"""Stand-ins for a person, for tests, benchmarks and the demo: the synthetic hand and its
handshapes, the scene operator (a synthetic person doing an object task at a webcam), the
operator's hand solver and the scripted-expert teleoperator. Not on the product path: the
gesture teleoperator in ``dexhand/teleop/`` drives the robot from any hand-pose source."""

from typing import Any

from dexhand.people.synthetic_source import SyntheticSource
from dexhand.teleop.sources import register_source


def _scene_operator(**options: Any) -> Any:
    from dexhand.people.scene_operator import SceneOperator  # the retargeter: on first use

    return SceneOperator(**options)


register_source("synthetic", SyntheticSource)
register_source("operator", _scene_operator)
