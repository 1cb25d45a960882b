"""``learning.json``, ``learning.md`` and the plots of a learning-benchmark run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

COLUMNS = ("expert", "blind", "dexbc", "act", "diffusion")


def _pct(row: dict[str, Any] | None) -> str:
    if row is None:
        return "-"
    return f"{100 * row['success_rate']:.0f} %"


def markdown(result: dict[str, Any]) -> str:
    """The tables of ``learning.md``: success per task and policy, the demonstrations, the curve."""
    cols = [c for c in COLUMNS if any(c in t for t in result["tasks"].values())]
    lines = [
        f"# Learning benchmark (preset `{result['preset']}`)",
        "",
        "Success rate in the `dexhand` env over held-out seeds "
        f"{result['budget']['eval_seeds'][0]}-{result['budget']['eval_seeds'][1]} "
        "(policies: `lerobot-eval`; expert: the scripted expert; blind: the mean recorded "
        "demonstration replayed open loop).",
        "",
        "| task | " + " | ".join(cols) + " |",
        "|---|" + "---|" * len(cols),
    ]
    for task, row in result["tasks"].items():
        lines.append(f"| {task} | " + " | ".join(_pct(row.get(c)) for c in cols) + " |")
    lines += ["", "Training budget (lerobot-train):", "", "| task | policy | steps | train s |"]
    lines.append("|---|---|---|---|")
    for task, row in result["tasks"].items():
        for c in cols:
            if c in row and "train_steps" in row[c]:
                lines.append(
                    f"| {task} | {c} | {row[c]['train_steps']} | {row[c]['train_s']:.0f} |"
                )
    lines += ["", "Demonstrations (replayed open loop in the env on their own scenes):", ""]
    lines += ["| dataset | episodes | succeed | record s |", "|---|---|---|---|"]
    for name, info in result["demonstrations"].items():
        lines.append(
            f"| {name} | {info['episodes']} | {100 * info['demo_success_rate']:.0f} % "
            f"| {info['record_s']:.0f} |"
        )
    comparison = result.get("teleop_comparison")
    if comparison:
        lines += [
            "",
            f"{comparison['policy']} on {comparison['task']}, trained on "
            f"{comparison.get('demos', '')} demonstrations from:",
            "",
            "| teleoperator | train steps | success |",
            "|---|---|---|",
            f"| scripted expert (dexhand_expert) | {comparison['expert'].get('train_steps', '-')} "
            f"| {_pct(comparison['expert'])} |",
            "| gesture teleop + synthetic operator (dexhand_gesture) | "
            f"{comparison['gesture'].get('train_steps', '-')} | {_pct(comparison['gesture'])} |",
        ]
        filtered = comparison.get("gesture_filtered")
        if filtered:  # dexhand keep-successful: the gesture episodes whose next.success is set
            lines.append(
                f"| the same, its {comparison['gesture_filtered_demos']} successful episodes only "
                f"| {filtered.get('train_steps', '-')} | {_pct(filtered)} |"
            )
    curve = result["demos_curve"]
    lines += ["", f"{curve['policy']} on {curve['task']} against the number of demonstrations:", ""]
    steps = result.get("demos_curve_train_steps", {})
    lines += ["| demos | train steps | success |", "|---|---|---|"]
    lines += [
        f"| {p['demos']} | {steps.get(str(p['demos']), '-')} | {100 * p['success_rate']:.0f} % |"
        for p in curve["points"]
    ]
    lines += ["", f"Wall time: {result.get('wall_s', 0) / 60:.1f} min."]
    return "\n".join(lines) + "\n"


def plot(result: dict[str, Any], out: Path) -> list[str]:
    """``success.png`` (task x policy bars) and ``demos_curve.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    paths = []
    tasks = list(result["tasks"])
    cols = [c for c in COLUMNS if any(c in t for t in result["tasks"].values())]
    fig, ax = plt.subplots(figsize=(1.8 + 1.6 * len(tasks) * len(cols) / 4, 3.4))
    width = 0.8 / len(cols)
    for j, col in enumerate(cols):
        rates = [
            100 * result["tasks"][t][col]["success_rate"] if col in result["tasks"][t] else np.nan
            for t in tasks
        ]
        x = np.arange(len(tasks)) + (j - (len(cols) - 1) / 2) * width
        ax.bar(x, rates, width, label=col, color=f"C{j}")
        for xi, r in zip(x, rates, strict=True):
            if np.isfinite(r):
                ax.text(xi, r + 1, f"{r:.0f}", ha="center", fontsize=7)
    ax.set_xticks(np.arange(len(tasks)), tasks)
    ax.set_ylim(0, 108)
    ax.set_ylabel("success (%)")
    episodes = result["budget"]["eval_episodes"]
    ax.set_title(f"learning benchmark ({result['preset']}): {episodes} episodes each")
    ax.legend(fontsize=7, ncol=len(cols), loc="upper center", bbox_to_anchor=(0.5, -0.12))
    fig.tight_layout()
    fig.savefig(out / "success.png", dpi=120)
    plt.close(fig)
    paths.append(str(out / "success.png"))

    curve = result["demos_curve"]
    fig, ax = plt.subplots(figsize=(4.2, 3.2))
    xs = [p["demos"] for p in curve["points"]]
    ys = [100 * p["success_rate"] for p in curve["points"]]
    ax.plot(xs, ys, "o-", color="C2", label=curve["policy"])
    ref = result["tasks"][curve["task"]]
    for key, style in (("expert", "k--"), ("blind", "k:")):
        ax.axhline(100 * ref[key]["success_rate"], color="k", ls=style[1:], lw=1, label=key)
    ax.set_xlabel("demonstrations")
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 105)
    ax.set_title(f"{curve['task']}: success vs demonstrations")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "demos_curve.png", dpi=120)
    plt.close(fig)
    paths.append(str(out / "demos_curve.png"))
    return paths


def write_report(result: dict[str, Any], out: Path) -> None:
    """Write the plots, ``learning.md`` and ``learning.json`` (last: its presence means done)."""
    result["plots"] = plot(result, out)
    (out / "learning.md").write_text(markdown(result))
    (out / "learning.json").write_text(json.dumps(result, indent=2))
