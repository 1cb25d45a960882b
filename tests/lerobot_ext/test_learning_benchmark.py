"""The learning benchmark (``dexhand benchmark learning``): its stages, presets and output.

The smoke preset runs every stage for real (lerobot-record on dexhand_sim in simulated time with
the scripted expert and a camera, lerobot-train of the image dexbc, lerobot-eval in the env, the
expert and the blind baseline) on 2 short episodes; the numbers it reports are checked against
independent computations here.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from pipeline_fixtures import require_lerobot_datasets

from dexhand.errors import OptionError

require_lerobot_datasets()

from dexhand.lerobot_ext.learning import stages  # noqa: E402
from dexhand.lerobot_ext.learning.presets import PRESETS, get_preset  # noqa: E402

SMOKE_EPISODES, SMOKE_S, FPS = 2, 3.0, 30  # the smoke preset, written out
EVAL_SEED = 1000


def test_blind_trajectory_holds_short_episodes_at_their_last_action():
    a = np.array([[0.0], [2.0], [4.0]])  # 3 steps
    b = np.array([[10.0]])  # 1 step, then held at 10
    blind = stages.blind_trajectory([a, b], steps=4)
    np.testing.assert_allclose(blind[:, 0], [5.0, 6.0, 7.0, 7.0])
    with pytest.raises(ValueError, match="no demonstrations"):
        stages.blind_trajectory([], 4)


def test_presets_refuse_inconsistent_budgets():
    cpu = get_preset("cpu")
    assert cpu.demos >= 50 and cpu.eval_episodes >= 50  # the minimum
    assert len(cpu.curve_demos) >= 3 and max(cpu.curve_demos) == cpu.demos
    with pytest.raises(ValueError, match="curve points"):
        cpu.with_overrides(curve_demos=(10, cpu.demos + 10))
    with pytest.raises(ValueError, match="must be a curve point"):  # the comparison's expert side
        cpu.with_overrides(gesture_demos=cpu.curve_demos[0] + 1)
    with pytest.raises(ValueError, match="overlap"):
        cpu.with_overrides(eval_seed=10)
    with pytest.raises(ValueError, match="presets are"):
        get_preset("laptop")
    assert {"cpu", "gpu"} <= set(PRESETS)


def test_a_policy_that_follows_its_demos_trains_in_proportion_on_every_stage(tmp_path, monkeypatch):
    from dexhand.lerobot_ext.learning.benchmark import Run, plan

    cpu = get_preset("cpu")
    dexbc, act = (next(r for r in cpu.policies if r.name == n) for n in ("dexbc", "act"))
    assert dexbc.steps_follow_demos and not act.steps_follow_demos
    trained: list[int] = []

    def train(root, preset, steps, *args):
        trained.append(steps)
        return tmp_path / "policy", 1.0

    monkeypatch.setattr(stages, "train_policy", train)
    monkeypatch.setattr(stages, "evaluate_policy", lambda *a: {"success_rate": 0.5, "episodes": 50})
    run = Run(cpu, tmp_path, say=lambda _: None)
    rows = [
        run.policy(dexbc, "grasp_hold"),  # all 100 demos
        run.policy(dexbc, "grasp_hold", demos=25),
        run.policy(dexbc, "grasp_hold", teleop="gesture"),  # the 50 gesture demos
        run.policy(act, "grasp_hold", demos=25),  # a fixed budget
    ]
    full = dexbc.steps
    assert trained == [full, full * 25 // 100, full * cpu.gesture_demos // 100, act.steps]
    assert [r["train_steps"] for r in rows] == trained
    assert f"dexbc on 25 demos ({full // 4} steps)" in " ".join(label for _, label in plan(cpu))


def test_record_options_continue_the_scene_seeds_and_refuse_unknown_teleops():
    opts = stages.record_options("grasp_hold", "expert", "front", 5.0, seed=7)
    assert "--robot.scene_seed=7" in opts["extra"] and opts["preset"] == "sim_expert"
    assert "--robot.task=grasp_hold" in opts["extra"] and "--robot.camera=front" in opts["extra"]
    with pytest.raises(ValueError, match="teleop"):
        stages.record_options("grasp_hold", "puppet", "front", 5.0, 0)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    from dexhand.lerobot_ext.cli import main

    out = tmp_path_factory.mktemp("bench") / "smoke"
    assert main(["benchmark", "learning", "--preset", "smoke", "--out", str(out)]) == 0
    return out


def test_smoke_run_writes_the_documented_learning_json(smoke):
    result = json.loads((smoke / "learning.json").read_text())
    assert result["preset"] == "smoke"
    row = result["tasks"]["grasp_hold"]
    assert set(row) == {"expert", "blind", "dexbc"}
    for name, r in row.items():
        assert 0.0 <= r["success_rate"] <= 1.0 and r["episodes"] == SMOKE_EPISODES
        trained = {"train_steps", "train_s"} <= set(r)
        assert trained == (name == "dexbc"), name
    assert row["dexbc"]["train_steps"] == 4 and row["dexbc"]["train_s"] > 0
    curve = result["demos_curve"]
    assert curve["task"] == "grasp_hold" and curve["policy"] == "dexbc"
    assert [p["demos"] for p in curve["points"]] == [1, 2]
    md = (smoke / "learning.md").read_text()
    assert "| grasp_hold |" in md and "| expert | blind | dexbc |" in md
    for name in ("success.png", "demos_curve.png"):
        assert (smoke / name).stat().st_size > 5000


def test_smoke_recording_is_whole_episodes_with_the_camera(smoke):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = smoke / "datasets" / "grasp_hold_expert"
    ds = LeRobotDataset(f"local/{root.name}", root=root)
    assert ds.meta.total_episodes == SMOKE_EPISODES
    # simulated time: every episode holds exactly ceil(T * fps) frames, planning or not
    assert list(ds.meta.episodes["length"]) == [math.ceil(SMOKE_S * FPS)] * SMOKE_EPISODES
    assert ds.features["observation.images.palm"]["shape"][:2] == (96, 128)
    assert ds.features["action"]["shape"] == (16,)


def test_smoke_reference_rates_match_an_independent_evaluation(smoke):
    from dexhand.envs import DexHandEnv, ScriptedExpert
    from dexhand.envs.baselines import OpenLoop, run_episode
    from dexhand.tasks import EPISODE_STEPS

    result = json.loads((smoke / "learning.json").read_text())["tasks"]["grasp_hold"]
    env = DexHandEnv("grasp_hold")
    seeds = range(EVAL_SEED, EVAL_SEED + SMOKE_EPISODES)
    expert = ScriptedExpert("grasp_hold", env.hand)
    assert result["expert"]["success_rate"] == np.mean(
        [run_episode(env, expert, s)[0] for s in seeds]
    )
    episodes = stages.demonstrated_actions(smoke / "datasets" / "grasp_hold_expert")
    mean = np.mean([np.asarray(e, float) for e in episodes], axis=0)  # equal lengths here
    mean = np.concatenate([mean, np.repeat(mean[-1:], EPISODE_STEPS - len(mean), 0)])
    blind = np.mean([run_episode(env, OpenLoop(mean), s)[0] for s in seeds])
    assert result["blind"]["success_rate"] == blind


def test_a_rerun_continues_instead_of_training_again(smoke):
    from dexhand.lerobot_ext.cli import main

    marker = smoke / "train" / "dexbc_grasp_hold_expert" / "train_s.json"
    before = marker.stat().st_mtime_ns
    results = json.loads((smoke / "results.json").read_text())
    assert main(["benchmark", "learning", "--preset", "smoke", "--out", str(smoke)]) == 0
    assert marker.stat().st_mtime_ns == before
    assert json.loads((smoke / "results.json").read_text()) == results


def test_sim_time_replaces_only_lerobot_records_clock_and_restores_it():
    import lerobot.scripts.lerobot_record as script

    from dexhand.lerobot_ext.sim_clock import PATCHED, SimClock, sim_time

    for target in PATCHED:  # the names still exist in the pinned lerobot
        module, name = target.split(":")
        assert module == script.__name__ and hasattr(script, name)
    saved = script.time, script.precise_sleep
    with sim_time(30) as clock:
        assert script.time is clock and clock.perf_counter() == 0.0
        for _ in range(45):
            script.precise_sleep(1 / 30)  # one control period each
        assert script.time.perf_counter() == pytest.approx(1.5, abs=1e-12)
        assert script.time.monotonic is not None  # the rest is the real time module
    assert (script.time, script.precise_sleep) == saved
    with pytest.raises(ValueError, match="fps"):
        SimClock(0)


def test_dexhand_eval_renders_the_camera_for_a_policy_that_sees(tmp_path):
    from dexhand.lerobot_ext.commands.evaluate import eval_args

    def args_for(features: dict) -> list[str]:
        folder = tmp_path / str(len(features))
        folder.mkdir()
        (folder / "config.json").write_text(json.dumps({"input_features": features}))
        return eval_args(folder, ["grasp_hold"], 2, 2, tmp_path / "out")

    state = {"observation.state": {"type": "STATE", "shape": [16]}}
    image = {"type": "VISUAL", "shape": [3, 96, 128]}
    camera = {**state, "observation.images.palm": image}
    assert {"--env.obs_type=pixels_agent_pos", "--env.camera=palm"} <= set(args_for(camera))
    assert not any(a.startswith(("--env.obs_type", "--env.camera")) for a in args_for(state))
    two = {**camera, "observation.images.front": image, "x": {}}
    with pytest.raises(OptionError, match="takes 2 cameras"):
        args_for(two)


def test_the_teleop_comparison_trains_on_as_many_demos_of_each_teleoperator(tmp_path, monkeypatch):
    """The stages faked (each policy's success rate encodes the demonstrations it trained on):
    the gesture policy is compared with the curve's point of as many expert demonstrations,
    not with the main policy trained on all of them."""
    from dexhand.lerobot_ext.learning import benchmark

    preset = get_preset("smoke").with_overrides(demos=4, curve_demos=(2, 4), gesture_demos=2)

    def record(root, task, teleop, episodes, *args):
        return {"episodes": episodes, "record_s": 0.0}

    def train(root, preset_name, steps, batch_size, output, options, demos=None):
        n = demos if demos is not None else (2 if root.name.endswith("gesture") else 4)
        return (root.name, n), 1.0

    def evaluate(policy, task, episodes, seed, output, device):
        name, n = policy
        return {"success_rate": n / 10 + (0.05 if name.endswith("gesture") else 0.0), "episodes": 1}

    monkeypatch.setattr(stages, "record_demos", record)
    monkeypatch.setattr(stages, "demonstration_success", lambda *a: 1.0)
    monkeypatch.setattr(stages, "successful_demos", lambda *a: {"episodes": 1, "removed": [1]})
    monkeypatch.setattr(stages, "train_policy", train)
    monkeypatch.setattr(stages, "evaluate_policy", evaluate)
    monkeypatch.setattr(
        stages,
        "reference_rates",
        lambda *a: {k: {"success_rate": 0.0, "episodes": 1} for k in ("expert", "blind")},
    )
    result = benchmark.run_benchmark(preset, tmp_path, say=lambda *_: None)
    comparison = result["teleop_comparison"]
    assert comparison["demos"] == 2
    assert comparison["expert"]["success_rate"] == pytest.approx(0.2)  # the 2-demo curve point
    assert comparison["gesture"]["success_rate"] == pytest.approx(0.25)
    # the successful gesture episodes only, on the whole gesture set's step budget
    assert comparison["gesture_filtered_demos"] == 1
    assert comparison["gesture_filtered"]["train_steps"] == comparison["gesture"]["train_steps"]
    assert result["tasks"]["grasp_hold"]["dexbc"]["success_rate"] == pytest.approx(0.4)
    assert [p["demos"] for p in result["demos_curve"]["points"]] == [2, 4]
