"""``dexhand``: the simulated task suite, a gymnasium env on MuJoCo registered for lerobot-eval.

Importing this package registers ``DexHand/<task>-v0`` for every task of
:mod:`dexhand.tasks` and the ``--env.type=dexhand`` LeRobot config (lerobot imports
it by :attr:`DexHandEnvConfig.package_name` when a gym id is missing).

* :mod:`.hand_env`: ``DexHandEnv``, observations, reward, success, the gym registration;
* :mod:`.config`: ``DexHandEnvConfig``, the LeRobot ``EnvConfig``;
* :mod:`.experts`: scripted target poses (pinch IK, caging grasp); :mod:`.object_experts`:
  the object tasks' plans; :mod:`.scripted_expert`: the ``ScriptedExpert`` of every task.
"""

from dexhand.envs.config import DexHandEnvConfig
from dexhand.envs.experts import (
    expert_trajectory,
    grasp_pose,
    pinch_pose,
    task_goal,
    thumb_gaps,
)
from dexhand.envs.hand_env import (
    ENV_STATE_DIM,
    ENV_STATE_LAYOUT,
    GYM_NAMESPACE,
    DexHandEnv,
    gym_id,
    register_gym_envs,
)
from dexhand.envs.scripted_expert import ScriptedExpert
from dexhand.tasks import PINCH_TASKS, TASK_DESCRIPTIONS, TASKS

register_gym_envs()

__all__ = [
    "ENV_STATE_DIM",
    "ENV_STATE_LAYOUT",
    "GYM_NAMESPACE",
    "PINCH_TASKS",
    "TASKS",
    "TASK_DESCRIPTIONS",
    "DexHandEnv",
    "DexHandEnvConfig",
    "ScriptedExpert",
    "expert_trajectory",
    "grasp_pose",
    "gym_id",
    "pinch_pose",
    "register_gym_envs",
    "task_goal",
    "thumb_gaps",
]
