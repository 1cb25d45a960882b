"""``design report``: a design against the packaged default (design.json, design.md, plots).

Both hands are measured on the *evaluation* recordings (:func:`evaluation_motions`), not the
optimiser's: every frame of the shared video (its hand-labelled pinches and open hand) and
five fresh synthetic hands (other seeds than the search's, 0.85 to 1.15 times the mean size,
each gesture held 1 s). The paper's analysis runs on ``workspace_samples`` Monte Carlo
samples per chain. Figures: tip error per chain, limit saturation per thumb joint, pinch
closure, the palm layout, and the section through the first MCP joint's plane (ours beside
the C-Hand finger, :mod:`dexhand.design.section`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from dexhand.design.objectives import (
    CLEARANCE_MM,
    CLOSED_MM,
    LIMIT_MARGIN_DEG,
    OPEN_MM,
    Motion,
    chain_points_mm,
    evaluate,
    real_motion,
    synthetic_motions,
)
from dexhand.design.section import mcp_plane, plot_sections, workspace_section
from dexhand.robots.analysis.workspace import WorkspaceParams, analyze
from dexhand.robots.model.hand_config import HandConfig, load_hand_config

GOALS = {
    "thumb_error_real_mm": ("<=", 6.0),
    "saturation_pinch_pct": ("<=", 10.0),
}
EVAL_SCALES = (0.85, 0.92, 1.0, 1.08, 1.15)
EVAL_SEED = 100  # the search uses seeds 0..2


def evaluation_motions(keypoints: np.ndarray | None, labels: dict | None) -> list[Motion]:
    """The report's recordings (the module docstring): the whole video and 5 fresh hands."""
    motions = synthetic_motions(EVAL_SCALES, seed=EVAL_SEED, hold_s=1.0, transition_s=0.5)
    if keypoints is not None and labels is not None:
        motions.insert(0, real_motion(keypoints, labels, 1))
    return motions


def measure(hand: HandConfig, motions: list[Motion], workspace_samples: int) -> dict[str, Any]:
    """Every objective of ``hand`` plus the paper's analysis (volumes, SLI, voids)."""
    metrics = evaluate(hand, motions, workspace_samples=min(workspace_samples, 50_000))
    params = WorkspaceParams(samples=workspace_samples, alpha_points=min(workspace_samples, 20_000))
    metrics["analysis"] = {k: r.to_json() for k, r in analyze(hand, params).items()}
    return metrics


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def _mm(x: float) -> str:
    return f"{x:.2f}" if math.isfinite(x) else "n/a"


def table_rows(default: dict[str, Any], design: dict[str, Any]) -> list[tuple[str, str, str, str]]:
    """(quantity, default, design, goal) rows of the before/after table."""
    rows: list[tuple[str, str, str, str]] = []
    for group, label in (("real", "real video"), ("synthetic", "synthetic hands")):
        if group not in default:
            continue
        a, b = default[group], design[group]
        for chain in a["tip_error_mm"]:
            goal = "<= 6" if (group, chain) == ("real", "thumb") else ""
            rows.append(
                (
                    f"{chain} tip error, {label} (mm)",
                    _mm(a["tip_error_mm"][chain]),
                    _mm(b["tip_error_mm"][chain]),
                    goal,
                )
            )
        rows.append(
            (
                f"pinch frames with a thumb joint within {LIMIT_MARGIN_DEG:g} deg of a limit, "
                f"{label}",
                _pct(a["saturation"]),
                _pct(b["saturation"]),
                "<= 10 %",
            )
        )
        for joint in a["thumb_joint_saturation"]:
            rows.append(
                (
                    f"  {joint} near a limit, {label}",
                    _pct(a["thumb_joint_saturation"][joint]),
                    _pct(b["thumb_joint_saturation"][joint]),
                    "",
                )
            )
        rows.append(
            (
                f"  pinched finger's joint near a limit, {label}",
                _pct(a["finger_saturation"]),
                _pct(b["finger_saturation"]),
                "",
            )
        )
        for finger in a["pinch_closed"]:
            rows.append(
                (
                    f"{finger} pinch closed (< {CLOSED_MM:g} mm), {label}",
                    _pct(a["pinch_closed"][finger]),
                    _pct(b["pinch_closed"][finger]),
                    "no worse" if group == "real" else "",
                )
            )
        rows.append(
            (
                f"open hand, smallest thumb gap, {label} (mm)",
                _mm(a["open_min_gap_mm"]),
                _mm(b["open_min_gap_mm"]),
                f"> {OPEN_MM:g}",
            )
        )
    rows.append(
        (
            "open hand, smallest link clearance (mm)",
            _mm(default["clearance_mm"]),
            _mm(design["clearance_mm"]),
            f"> {CLEARANCE_MM:g}",
        )
    )
    for chain in ("finger", "thumb", "c_hand_finger"):
        a, b = default["analysis"][chain], design["analysis"][chain]
        for method in a["volume_cm3"]:
            rows.append(
                (
                    f"{chain} volume, {method} (cm^3)",
                    f"{a['volume_cm3'][method]:.0f}",
                    f"{b['volume_cm3'][method]:.0f}",
                    "",
                )
            )
        rows.append((f"{chain} L (mm)", f"{a['link_sum_mm']:.2f}", f"{b['link_sum_mm']:.2f}", ""))
        rows.append(
            (
                f"{chain} SLI (convex hull)",
                f"{a['sli']['convex_hull']:.4f}",
                f"{b['sli']['convex_hull']:.4f}",
                "",
            )
        )
        rows.append((f"{chain} void", _pct(a["void_fraction"]), _pct(b["void_fraction"]), ""))
    return rows


def goals_met(design: dict[str, Any], default: dict[str, Any]) -> dict[str, bool]:
    """The issue's goals for the design (only those whose recording is present)."""
    out: dict[str, bool] = {}
    if "real" in design:
        out["thumb_error_real_le_6mm"] = design["real"]["tip_error_mm"]["thumb"] <= 6.0
        out["real_pinch_closure_no_worse"] = all(
            design["real"]["pinch_closed"][f] >= default["real"]["pinch_closed"][f] - 1e-9
            for f in default["real"]["pinch_closed"]
        )
    groups = [g for g in ("real", "synthetic") if g in design]
    out["saturation_le_10pct"] = all(design[g]["saturation"] <= 0.10 for g in groups)
    out["clearance"] = design["clearance_mm"] > CLEARANCE_MM
    return out


def markdown(data: dict[str, Any]) -> str:
    lines = [
        f"# Design report: {data['design_config']} against the packaged default",
        "",
        f"Recordings: {', '.join(data['recordings'])}; the paper's analysis on "
        f"{data['workspace_samples']:,} samples per chain.",
        "",
        "| quantity | default | design | goal |",
        "|---|---:|---:|---|",
    ]
    lines += [f"| {q} | {a} | {b} | {g} |" for q, a, b, g in data["table"]]
    lines += ["", "Goals met: " + ", ".join(f"{k} {v}" for k, v in data["goals_met"].items())]
    lines += ["", "| design variable | default | design |", "|---|---:|---:|"]
    for name, value in data["variables"]["design"].items():
        lines.append(f"| {name} | {data['variables']['default'].get(name, '')} | {value} |")
    lines += ["", "Figures: " + ", ".join(Path(p).name for p in data["figures"])]
    return "\n".join(lines) + "\n"


def _bars(ax, labels: list[str], before: list[float], after: list[float], unit: str) -> None:
    x = np.arange(len(labels))
    ax.bar(x - 0.2, before, 0.4, label="default", color="tab:gray")
    ax.bar(x + 0.2, after, 0.4, label="design", color="tab:green")
    ax.set_xticks(x, labels, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel(unit)
    ax.legend(fontsize=8)


def plot_metrics(default: dict[str, Any], design: dict[str, Any], path: Path) -> None:
    """Tip error per chain, thumb-joint saturation and pinch closure, default beside design."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = [g for g in ("real", "synthetic") if g in default]
    fig, axes = plt.subplots(len(groups), 3, figsize=(14, 3.8 * len(groups)), squeeze=False)
    for row, g in zip(axes, groups, strict=True):
        a, b = default[g], design[g]
        chains = list(a["tip_error_mm"])
        _bars(row[0], chains, [a["tip_error_mm"][c] for c in chains],
              [b["tip_error_mm"][c] for c in chains], "tip error (mm)")  # fmt: skip
        row[0].set_title(f"{g}: fingertip error per chain")
        joints = list(a["thumb_joint_saturation"])
        _bars(row[1], ["any thumb joint", *joints],
              [100 * a["saturation"]] + [100 * a["thumb_joint_saturation"][j] for j in joints],
              [100 * b["saturation"]] + [100 * b["thumb_joint_saturation"][j] for j in joints],
              "% of pinch frames")  # fmt: skip
        row[1].axhline(10, color="k", ls="--", lw=1)
        row[1].set_title(f"{g}: within {LIMIT_MARGIN_DEG:g} deg of a limit during pinches")
        fingers = list(a["pinch_closed"])
        _bars(row[2], fingers, [100 * a["pinch_closed"][f] for f in fingers],
              [100 * b["pinch_closed"][f] for f in fingers], "% closed")  # fmt: skip
        row[2].set_ylim(0, 105)
        row[2].set_title(f"{g}: pinch closed (< {CLOSED_MM:g} mm)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_layout(default: HandConfig, design: HandConfig, path: Path) -> None:
    """The chains at q = 0, seen from the palm side (y-z) and from the side (x-z)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 5.5))
    for hand, style, label in ((default, "--", "default"), (design, "-", "design")):
        pts = chain_points_mm(hand, np.zeros(len(hand.joint_names)))
        for i, (name, p) in enumerate(pts.items()):
            colour = f"C{i}"
            tag = f"{label} {name}"
            axes[0].plot(p[:, 1], p[:, 2], style, color=colour, marker="o", ms=3, label=tag)
            axes[1].plot(p[:, 0], p[:, 2], style, color=colour, marker="o", ms=3)
    axes[0].set(xlabel="y (mm, toward the thumb)", ylabel="z (mm)", title="palm side, q = 0")
    axes[1].set(xlabel="x (mm, out of the palm)", ylabel="z (mm)", title="side view, q = 0")
    for ax in axes:
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figures(default: HandConfig, design: HandConfig, data: dict[str, Any], out: Path) -> list[str]:
    paths = [out / "design_metrics.png", out / "design_layout.png", out / "fig4_mcp_section.png"]
    plot_metrics(data["default"], data["design"], paths[0])
    plot_layout(default, design, paths[1])
    finger = design.representative("finger")
    plane = mcp_plane(finger)
    sections = {"ours (design)": workspace_section(finger, plane, samples=2_000_000)}
    if finger.dh != default.representative("finger").dh:
        base = default.representative("finger")
        sections["ours (default)"] = workspace_section(base, mcp_plane(base), samples=2_000_000)
    sections["C-Hand"] = workspace_section(design.c_hand_finger, plane, samples=2_000_000)
    data["mcp_section_void_share"] = {k: round(s.void_share, 4) for k, s in sections.items()}
    plot_sections(
        sections,
        paths[2],
        "finger workspace through the plane of the first MCP joint: reachable (blue), "
        "unreachable inside the section's hull (red)",
    )
    return [str(p) for p in paths]


def write_report(
    config_path: Path,
    out: Path,
    keypoints: np.ndarray | None,
    labels: dict | None,
    workspace_samples: int = 200_000,
    plots: bool = True,
    variables: dict[str, dict[str, float]] | None = None,
) -> dict[str, Any]:
    """Measure the design at ``config_path`` and the default; write design.json/.md (+ PNGs)."""
    default, design = load_hand_config(), load_hand_config(config_path)
    if design.joint_names != default.joint_names or design.servo_ids != default.servo_ids:
        raise ValueError(f"{config_path}: joint names or servo IDs differ from the default's")
    motions = evaluation_motions(keypoints, labels)
    data: dict[str, Any] = {
        "design_config": str(config_path),
        "recordings": [m.name for m in motions],
        "workspace_samples": workspace_samples,
        "default": measure(default, motions, workspace_samples),
        "design": measure(design, motions, workspace_samples),
    }
    data["table"] = table_rows(data["default"], data["design"])
    data["goals_met"] = goals_met(data["design"], data["default"])
    data["variables"] = variables or {"default": {}, "design": {}}
    out.mkdir(parents=True, exist_ok=True)
    data["figures"] = figures(default, design, data, out) if plots else []
    (out / "design.json").write_text(json.dumps(data, indent=1, default=float))
    (out / "design.md").write_text(markdown(data))
    return data
