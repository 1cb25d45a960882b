"""Episodes that know how they ended: dexhand_sim records the env's success rule per frame
(``next.success``), it survives a resumed recording, and ``dexhand keep-successful`` keeps
exactly the successful episodes, by lerobot-edit-dataset, into a dataset that trains."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dexhand.errors import DexHandUserError
from dexhand.lerobot_ext.commands.keep_successful import episode_outcomes, keep_successful
from dexhand.lerobot_ext.learning import stages
from dexhand.robots.sim.outcome import SUCCESS

TASK, SEED = "pinch_object", 60


def _columns(root: Path) -> dict[str, np.ndarray]:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(f"local/{root.name}", root=root)
    rows = ds.hf_dataset.select_columns(["episode_index", "action", SUCCESS]).with_format("numpy")
    return {k: np.stack(rows[k]) for k in ("episode_index", "action", SUCCESS)}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """Two whole expert episodes (5 s: the hand turns over and holds the pinch), then, resumed,
    one of 1 s (it ends before the turn: a failure)."""
    root = tmp_path_factory.mktemp("outcome") / "pinch"
    stages.record_demos(root, TASK, "expert", 2, "palm", 5.0, SEED)
    stages.record_demos(root, TASK, "expert", 3, "palm", 1.0, SEED)
    return root


def test_the_recorded_outcome_is_the_envs_success_rule_on_every_frame(recorded):
    from dexhand.envs.hand_env import DexHandEnv

    cols = _columns(recorded)
    assert episode_outcomes(recorded) == {0: True, 1: True, 2: False}
    env = DexHandEnv(TASK, terminate_on_success=False)
    for e in range(3):
        rows = cols["episode_index"] == e
        env.reset(seed=SEED + e)  # the episode's scene, replayed open loop
        replayed = [env.step(a)[4]["is_success"] for a in cols["action"][rows]]
        assert np.array_equal(cols[SUCCESS][rows].reshape(-1), replayed), e
    assert cols[SUCCESS][cols["episode_index"] < 2].sum() > 5  # held, not a one-frame touch


def test_keep_successful_keeps_exactly_the_successful_episodes_and_the_result_trains(
    recorded, tmp_path
):
    from dexhand.lerobot_ext.commands.train import train

    out = tmp_path / "pinch_ok"
    result = keep_successful(recorded, out)
    assert (result["kept"], result["removed"]) == ([0, 1], [2])
    source, kept = _columns(recorded), _columns(out)
    assert np.array_equal(kept["action"], source["action"][source["episode_index"] < 2])
    assert np.array_equal(np.unique(kept["episode_index"]), [0, 1])
    assert episode_outcomes(out) == {0: True, 1: True}
    assert episode_outcomes(recorded) == {0: True, 1: True, 2: False}  # the source untouched
    policy = train(out, "dexbc", steps=2, output=tmp_path / "run", extra=["--save_freq=2"])
    assert (policy / "model.safetensors").is_file()
    with pytest.raises(FileExistsError, match="--overwrite"):
        keep_successful(recorded, out)


def test_a_dataset_without_outcomes_or_without_a_success_is_refused_by_name(tmp_path):
    from toy_dataset import make_toy_dataset

    toy = tmp_path / "toy"
    make_toy_dataset(toy, episodes_per_task=1, n_frames=10)
    with pytest.raises(DexHandUserError, match=SUCCESS):
        keep_successful(toy, tmp_path / "out")
    failed = tmp_path / "failed"
    stages.record_demos(failed, TASK, "expert", 1, "palm", 0.5, SEED)
    with pytest.raises(DexHandUserError, match="none of its 1 episodes succeeded"):
        keep_successful(failed, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_the_operators_key_marks_the_real_hands_episode_successful_until_the_next_episode():
    """On the real hand the operator's ``s`` (inside lerobot-record's key listener, beside n / r /
    q) sets next.success on the episode's frames from then on; each episode starts unmarked."""
    from dexhand import lerobot_compat as compat
    from dexhand.robots.real.dexhand_robot import DexHand

    started = {}

    def listener(dispatch, *, controls_help=""):  # lerobot's create_key_listener, faked
        started.update(dispatch=dispatch, help=controls_help)
        return "listener"

    forwarded: list[str] = []
    assert compat._outcome_key(listener)(forwarded.append, controls_help="n=next") == "listener"
    assert started["help"] == "n=next, s=success"
    hand = DexHand.__new__(DexHand)  # no bus: only its recorded features are read
    assert SUCCESS in hand.recorded_features

    def record_loop(**kwargs):  # one episode of lerobot-record, faked: the key mid-episode
        frames = [hand.recorded_frame()[SUCCESS][0]]
        started["dispatch"]("n")
        frames.append(hand.recorded_frame()[SUCCESS][0])
        started["dispatch"]("S")
        frames += [hand.recorded_frame()[SUCCESS][0] for _ in range(2)]
        return frames

    class Dataset:
        def add_frame(self, frame: dict) -> None: ...

    loop = compat._teleop_record_loop(record_loop)
    assert loop(robot=hand, dataset=Dataset(), teleop=None) == [False, False, True, True]
    assert forwarded == ["n"]  # lerobot's own keys still reach it; the outcome key does not
    assert not loop(robot=hand, dataset=Dataset(), teleop=None)[0]  # the next starts unmarked
