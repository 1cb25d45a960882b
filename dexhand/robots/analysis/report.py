"""Reports of the workspace analysis: ``workspace.json``, ``workspace.md`` and the figures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dexhand.robots.analysis.workspace import (
    PAPER,
    ChainWorkspace,
    WorkspaceParams,
    thumb_sensitivity,
)
from dexhand.robots.model.hand_config import HandConfig
from dexhand.robots.model.kinematics import ChainKinematics

LABELS = {"finger": "finger", "thumb": "thumb", "c_hand_finger": "C-Hand finger*"}


def workspace_json(results: dict[str, ChainWorkspace], params: WorkspaceParams, table: str) -> dict:
    """The schema tools outside the project read (issue 2), plus the method parameters."""
    return {
        "samples": params.samples,
        "seed": params.seed,
        "table": table,
        "chains": {name: r.to_json() for name, r in results.items()},
        "methods": {
            "convex_hull": "scipy ConvexHull (Qhull) of all samples",
            f"alpha_shape_{params.alpha_mm:g}mm": (
                f"alpha shape, circumradius < {params.alpha_mm:g} mm, on "
                f"{params.alpha_points} random samples"
            ),
            f"voxel_{params.voxel_mm:g}mm": (
                f"occupied {params.voxel_mm:g} mm voxels after one 3x3x3 binary closing"
            ),
            "void_fraction": (
                f"share of the convex hull's {params.voxel_mm:g} mm voxels left empty by the "
                "voxel envelope"
            ),
            "link_sum_mm": "sum(|a_i| + |d_i|) over the 5 DH rows",
        },
    }


def _paper_cell(name: str, key: str, fmt: str) -> str:
    paper = PAPER.get(name)
    return format(paper[key], fmt) if paper else "n/a"


def workspace_markdown(
    results: dict[str, ChainWorkspace], data: dict, thumb_variants: dict[str, float] | None = None
) -> str:
    """Our numbers beside the paper's, one row per chain and volume method."""
    lines = [
        f"# Workspace analysis ({data['samples']:,} samples, seed {data['seed']}, "
        f"{data['table']} table)",
        "",
        "| chain | method | V (cm^3) | paper V | L (cm) | paper L | Q_L | paper Q_L | void |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, r in results.items():
        for method, vol in r.volume_cm3.items():
            paper_v = _paper_cell(name, "volume_cm3", ".2f") if method == "convex_hull" else ""
            paper_l = _paper_cell(name, "link_sum_cm", ".3f") if method == "convex_hull" else ""
            paper_q = _paper_cell(name, "sli", ".4f") if method == "convex_hull" else ""
            lines.append(
                f"| {LABELS[name]} | {method} | {vol:.1f} | {paper_v} | "
                f"{r.link_sum_mm / 10:.3f} | {paper_l} | {r.sli[method]:.4f} | {paper_q} | "
                f"{r.void_fraction:.1%} |"
            )
    thumb = results.get("thumb")
    lines += [
        "",
        "L = sum(|a_i| + |d_i|) of the DH table. Void = share of the convex hull that the",
        "fingertip cannot reach (voxel method). *The paper gives no DH table for the C-Hand",
        "finger: it is the finger's table with the C-Hand joint limits.",
    ]
    if thumb is not None:
        signed = thumb.spec.signed_link_sum_mm / 10
        hull = thumb.volume_cm3["convex_hull"]
        paper = PAPER["thumb"]
        lines += [
            "",
            f"Thumb: the table gives L = {thumb.link_sum_mm / 10:.3f} cm with |d_i| "
            f"({signed:.3f} cm with d_2 signed); the paper prints {paper['link_sum_cm']} cm. "
            f"Its convex-hull volume is {hull:.1f} cm^3, "
            f"{(hull / paper['volume_cm3'] - 1):+.1%} from the paper's {paper['volume_cm3']}; "
            f"with the paper's L and our hull volume Q_L would be "
            f"{paper['link_sum_cm'] / hull ** (1 / 3):.4f} (paper {paper['sli']}).",
        ]
    if thumb_variants:
        n = data.get("thumb_variant_samples", 0)
        lines += [
            "",
            f"Readings of the thumb's limits tried (convex hull, {n:,} samples; the hull grows",
            "slightly with the sample count). The method is unchanged; none is adopted:",
            "",
            "| thumb reading | V (cm^3) | vs paper |",
            "|---|---:|---:|",
        ]
        for label, vol in thumb_variants.items():
            ratio = vol / PAPER["thumb"]["volume_cm3"] - 1
            lines.append(f"| {label} | {vol:.1f} | {ratio:+.1%} |")
    return "\n".join(lines) + "\n"


def _subsample(points: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    if len(points) <= n:
        return points
    return points[np.random.default_rng(seed).choice(len(points), n, replace=False)]


def plot_point_clouds(
    config: HandConfig, results: dict[str, ChainWorkspace], path: Path, seed: int
) -> None:
    """Fig. 4 of the paper: the whole hand's clouds, the finger's and the C-Hand finger's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(seed)
    fig = plt.figure(figsize=(15, 5))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    colours = {"index": "tab:blue", "middle": "tab:green", "ring": "tab:purple", "thumb": "tab:red"}
    for chain in config.chains:
        q = rng.uniform(chain.lower, chain.upper, size=(6000, 4))
        p = ChainKinematics(chain).tip_fast(q) * 1000
        ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=0.3, alpha=0.3, color=colours.get(chain.name))
    ax.set_title("whole hand (palm frame)")
    for i, name in enumerate(("finger", "c_hand_finger"), start=2):
        r = results[name]
        p = _subsample(r.points, 30000) * 1000
        ax = fig.add_subplot(1, 3, i, projection="3d")
        ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=0.2, alpha=0.25, c=p[:, 2], cmap="viridis")
        ax.set_title(f"{LABELS[name]}: {r.void_fraction:.1%} of hull unreachable")
    for ax in fig.axes:
        _label_axes(ax)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _label_axes(ax) -> None:
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")


def plot_envelopes(results: dict[str, ChainWorkspace], path: Path) -> None:
    """Fig. 5 of the paper: the alpha-shape envelopes of the three chains."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = plt.figure(figsize=(15, 5))
    for i, (name, r) in enumerate(results.items(), start=1):
        ax = fig.add_subplot(1, 3, i, projection="3d")
        faces = r.alpha_faces * 1000 if r.alpha_faces is not None else np.zeros((0, 3, 3))
        ax.add_collection3d(
            Poly3DCollection(faces, facecolor="tab:orange", edgecolor="none", alpha=0.35)
        )
        lo, hi = r.points.min(axis=0) * 1000, r.points.max(axis=0) * 1000
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        alpha_key = next(k for k in r.volume_cm3 if k.startswith("alpha"))
        ax.set_title(f"{LABELS[name]}: {r.volume_cm3[alpha_key]:.0f} cm^3 ({alpha_key})")
        _label_axes(ax)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_reports(
    config: HandConfig,
    results: dict[str, ChainWorkspace],
    params: WorkspaceParams,
    out: Path,
    plots: bool = True,
) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    data = workspace_json(results, params, config.convention)
    variants = None
    if "thumb" in results:
        n = min(params.samples, 200_000)
        variants = thumb_sensitivity(config, n, params.seed)
        data["thumb_variant_samples"] = n
        data["thumb_variants_cm3"] = {k: round(v, 2) for k, v in variants.items()}
    (out / "workspace.json").write_text(json.dumps(data, indent=2))
    (out / "workspace.md").write_text(workspace_markdown(results, data, variants))
    if plots:
        plot_point_clouds(config, results, out / "fig4_point_clouds.png", params.seed)
        plot_envelopes(results, out / "fig5_envelopes.png")
    return data
