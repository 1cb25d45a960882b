"""One learning-benchmark run: every stage of a preset, in order, resumable.

Layout of ``out``: ``datasets/<task>_<teleop>`` (LeRobot datasets), ``train/<run>`` (lerobot-train
folders), ``eval/<run>`` (lerobot-eval), ``logs/`` (lerobot's console output), ``results.json``
(every number so far: a rerun skips what is done, so an interrupted run continues), then
``learning.json``, ``learning.md`` and the plots (:mod:`.report`).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from dexhand.lerobot_ext.learning import stages
from dexhand.lerobot_ext.learning.presets import LearningPreset, PolicyRun

Say = Callable[[str], None]


class Results:
    """``results.json``: each finished measurement under its key, written as soon as it exists."""

    def __init__(self, path: Path):
        self.path = path
        self.data: dict[str, Any] = json.loads(path.read_text()) if path.is_file() else {}

    def get(self, key: str, compute: Callable[[], Any]) -> Any:
        if key not in self.data:
            self.data[key] = compute()
            tmp = self.path.with_suffix(".partial")
            tmp.write_text(json.dumps(self.data, indent=2))
            tmp.replace(self.path)
        return self.data[key]


def _logged(out: Path, name: str):
    from dexhand.lerobot_ext.commands.pipeline_common import logged

    return logged(out / "logs" / f"{name}.log")


def plan(preset: LearningPreset) -> list[tuple[str, str]]:
    """The stages of a run as (kind, label), for the progress display and the budget."""
    steps: list[tuple[str, str]] = []
    for task in preset.tasks:
        steps.append(("record", f"{task}: {preset.demos} {preset.teleop} demonstrations"))
    if preset.gesture_demos and preset.teleop != "gesture":
        steps.append(("record", f"{preset.curve_task}: {preset.gesture_demos} gesture demos"))
    for task in preset.tasks:
        steps.append(("reference", f"{task}: expert and blind baseline"))
    for run in preset.policies:
        for task in preset.policy_tasks(run):
            steps.append(("policy", f"{task}: {run.name} ({run.steps} steps)"))
    curve_run = preset.curve_run
    for n in preset.curve_demos:
        if n != preset.demos:
            label = f"{preset.curve_policy} on {n} demos ({preset.train_steps(curve_run, n)} steps)"
            steps.append(("policy", f"{preset.curve_task}: {label}"))
    if preset.gesture_demos and preset.teleop != "gesture":
        n = preset.gesture_demos
        for which in ("gesture", "gesture_filtered"):
            label = (
                f"{preset.curve_policy} on {which} demos ({preset.train_steps(curve_run, n)} steps)"
            )
            steps.append(("policy", f"{preset.curve_task}: {label}"))
    return steps


class Run:
    """Executes a preset into ``out``; ``say`` reports each stage as it starts and ends."""

    def __init__(self, preset: LearningPreset, out: Path, say: Say = print):
        self.preset, self.out, self.say = preset, Path(out), say
        self.out.mkdir(parents=True, exist_ok=True)
        self.results = Results(self.out / "results.json")
        self.stage, self.total = 0, len(plan(preset))

    def _announce(self, label: str) -> float:
        self.stage += 1
        self.say(f"[{self.stage}/{self.total}] {label}")
        return time.perf_counter()

    def dataset(self, task: str, teleop: str) -> Path:
        return self.out / "datasets" / f"{task}_{teleop}"

    def record(self, task: str, teleop: str, episodes: int) -> dict[str, Any]:
        p = self.preset
        t0 = self._announce(f"{task}: {episodes} {teleop} demonstrations (lerobot-record)")

        def compute() -> dict[str, Any]:
            root = self.dataset(task, teleop)
            with _logged(self.out, f"record_{task}_{teleop}"):
                info = stages.record_demos(
                    root, task, teleop, episodes, p.camera, p.episode_s, p.record_seed,
                    p.record_workers,
                )  # fmt: skip
            info["demo_success_rate"] = stages.demonstration_success(root, task, p.record_seed)
            return info

        info = self.results.get(f"record/{task}/{teleop}", compute)
        self.say(
            f"      {info['episodes']} episodes, {100 * info['demo_success_rate']:.0f} % "
            f"succeed when replayed in the env ({time.perf_counter() - t0:.0f} s)"
        )
        return info

    def keep_successful(self, task: str, teleop: str) -> dict[str, Any]:
        """``<teleop>_filtered``: the recording's successful episodes (dexhand keep-successful,
        by lerobot-edit-dataset), and their count."""

        def compute() -> dict[str, Any]:
            with _logged(self.out, f"filter_{task}_{teleop}"):
                return stages.successful_demos(
                    self.dataset(task, teleop), self.dataset(task, f"{teleop}_filtered")
                )

        info = self.results.get(f"record/{task}/{teleop}_filtered", compute)
        self.say(f"      {info['episodes']} successful {teleop} episodes kept")
        return info

    def references(self, task: str) -> dict[str, Any]:
        t0 = self._announce(f"{task}: scripted expert and blind baseline in the env")
        p = self.preset
        rates = self.results.get(
            f"reference/{task}",
            lambda: stages.reference_rates(
                task, self.dataset(task, p.teleop), p.eval_episodes, p.eval_seed
            ),
        )
        self.say(
            f"      expert {100 * rates['expert']['success_rate']:.0f} %, blind "
            f"{100 * rates['blind']['success_rate']:.0f} % ({time.perf_counter() - t0:.0f} s)"
        )
        return rates

    def policy(
        self, run: PolicyRun, task: str, teleop: str = "expert", demos: int | None = None
    ) -> dict[str, Any]:
        """Train ``run`` on the first ``demos`` episodes (None: all) of a dataset, then evaluate."""
        p = self.preset
        name = f"{run.name}_{task}_{teleop}" + (f"_{demos}demos" if demos else "")
        what = f"{teleop} demos" if demos is None else f"{demos} {teleop} demos"
        steps = p.train_steps(run, p.recorded_demos(teleop) if demos is None else demos)
        t0 = self._announce(f"{task}: {run.name}, {steps} steps on {what}")

        def compute() -> dict[str, Any]:
            with _logged(self.out, f"train_{name}"):
                policy, train_s = stages.train_policy(
                    self.dataset(task, teleop),
                    run.preset,
                    steps,
                    run.batch_size,
                    self.out / "train" / name,
                    [f"--policy.device={p.device}", *run.options, *p.extra_train],
                    demos,
                )
            with _logged(self.out, f"eval_{name}"):
                rate = stages.evaluate_policy(
                    policy, task, p.eval_episodes, p.eval_seed, self.out / "eval" / name, p.device
                )
            return {**rate, "train_steps": steps, "train_s": round(train_s, 1)}

        row = self.results.get(f"policy/{name}", compute)
        self.say(
            f"      {100 * row['success_rate']:.0f} % of {row['episodes']} episodes "
            f"(trained {row['train_s']:.0f} s; {time.perf_counter() - t0:.0f} s in all)"
        )
        return row


def run_benchmark(preset: LearningPreset, out: Path, say: Say = print) -> dict[str, Any]:
    """Run every stage of ``preset`` into ``out``; returns the ``learning.json`` content."""
    from dexhand.lerobot_ext.learning.report import write_report

    start = time.perf_counter()
    run = Run(preset, out, say)
    teleop = preset.teleop
    curve_run = preset.curve_run
    # The most telling numbers first, so that an interrupted run already has them: the curve
    # task's demonstrations, references and main policy, its curve and the teleop comparison;
    # then the other tasks; then the other policies.
    order = sorted(preset.tasks, key=lambda t: t != preset.curve_task)
    records: dict[str, Any] = {}
    rows: dict[str, dict[str, Any]] = {}
    for task in order:
        records[f"{task}/{teleop}"] = run.record(task, teleop, preset.demos)
        rows[task] = dict(run.references(task))
        if task in preset.policy_tasks(curve_run):
            rows[task][curve_run.name] = run.policy(curve_run, task, teleop)
        if task != preset.curve_task:
            continue
        curve = {}
        for n in preset.curve_demos:
            row = rows[task][curve_run.name] if n == preset.demos else None
            curve[n] = row or run.policy(curve_run, task, teleop, demos=n)
        points = [{"demos": n, "success_rate": r["success_rate"]} for n, r in curve.items()]
        curve_steps = {str(n): r["train_steps"] for n, r in curve.items()}
        if preset.gesture_demos and teleop != "gesture":
            records[f"{task}/gesture"] = run.record(task, "gesture", preset.gesture_demos)
            comparison = {  # as many demonstrations from each teleoperator, the same training
                "task": task,
                "policy": curve_run.name,
                "demos": preset.gesture_demos,
                "expert": curve[preset.gesture_demos],
                "gesture": run.policy(curve_run, task, teleop="gesture"),
            }
            # only the episodes that succeeded, trained on the whole set's step budget
            kept = run.keep_successful(task, "gesture")
            comparison["gesture_filtered"] = run.policy(curve_run, task, "gesture_filtered")
            comparison["gesture_filtered_demos"] = kept["episodes"]
    for policy_run in preset.policies:
        if policy_run is not curve_run:
            for task in preset.policy_tasks(policy_run):
                rows[task][policy_run.name] = run.policy(policy_run, task, teleop)
    result: dict[str, Any] = {
        "preset": preset.name,
        "tasks": {task: rows[task] for task in preset.tasks},
        "demos_curve": {"task": preset.curve_task, "policy": curve_run.name, "points": points},
        "demos_curve_train_steps": curve_steps,  # beside the curve: its documented shape stays
        "demonstrations": records,
    }
    if preset.gesture_demos and teleop != "gesture":
        result["teleop_comparison"] = comparison
    result["budget"] = budget(preset)
    result["wall_s"] = round(time.perf_counter() - start, 1)
    write_report(result, Path(out))
    return result


def budget(preset: LearningPreset) -> dict[str, Any]:
    """What the preset spends, stated in the results (demos, steps, episodes, device)."""
    return {
        "demos_per_task": preset.demos,
        "gesture_demos": preset.gesture_demos,
        "eval_episodes": preset.eval_episodes,
        "eval_seeds": [preset.eval_seed, preset.eval_seed + preset.eval_episodes - 1],
        "record_seeds": [preset.record_seed, preset.record_seed + preset.demos - 1],
        "device": preset.device,
        "policies": {
            r.name: {
                "steps": r.steps,
                "steps_follow_demos": r.steps_follow_demos,
                "batch_size": r.batch_size,
                "tasks": list(preset.policy_tasks(r)),
            }
            for r in preset.policies
        },
    }


def rollout_video(policy: Path, task: str, out: Path) -> str | None:
    """One rendered lerobot-eval episode of ``policy`` on ``task``: ``out/rollout_<task>.mp4``."""
    import shutil

    from dexhand.lerobot_ext.commands.evaluate import evaluate

    with _logged(out, f"video_{task}"):
        result = evaluate(
            policy, (task,), episodes=1, batch_size=1, videos=1, output=out / "video" / task,
            extra=["--env.obs_type=pixels_agent_pos", "--env.terminate_on_success=false"],
        )  # fmt: skip
    clips = [p for paths in result["videos"].values() for p in paths]
    if not clips:
        return None
    target = out / f"rollout_{task}.mp4"
    shutil.copy(clips[0], target)
    return str(target)
