"""The paper's Fig. 4 "vacuum" made visible: a section of a finger's workspace through its MCP.

The 3-D point cloud hides what the paper points at (the C-Hand finger cannot reach part of the
space its own workspace encloses). A planar section shows it: the plane through the first MCP
joint's centre (the origin of frame F0) perpendicular to that joint's axis (F0's z axis), the
plane the first joint swings the finger in. Monte Carlo fingertip samples within a thin slab
about the plane are binned on a grid in the plane; a cell is *reachable* when a sample falls
in it (after one binary closing that bridges the sampling gaps, as the 3-D voxel method), and
*unreachable* when it lies inside the convex hull of the section's reachable cells but no
sample reaches it. ``void_share`` is the unreachable share of that hull.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import Delaunay

from dexhand.robots.model.hand_config import ChainSpec
from dexhand.robots.model.kinematics import ChainKinematics


@dataclass
class Section:
    """A workspace section: grids over the plane's (u, v) coordinates, mm."""

    reachable: np.ndarray  # (nu, nv) bool
    unreachable: np.ndarray  # (nu, nv) bool: inside the hull, not reached
    extent: tuple[float, float, float, float]  # u_min, u_max, v_min, v_max (mm)
    void_share: float


def mcp_plane(spec: ChainSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Origin (m) and in-plane axes u, v of the plane through the first joint, normal to it."""
    f0 = ChainKinematics(spec).frames(np.zeros(4))[0]
    return f0[:3, 3], f0[:3, 0], f0[:3, 1]


def workspace_section(
    spec: ChainSpec,
    plane: tuple[np.ndarray, np.ndarray, np.ndarray],
    samples: int = 400_000,
    seed: int = 0,
    slab_mm: float = 2.0,
    cell_mm: float = 2.5,
) -> Section:
    """The section of the fingertip workspace by ``plane`` (origin, u, v): see the module."""
    origin, u, v = plane
    normal = np.cross(u, v)
    q = np.random.default_rng(seed).uniform(spec.lower, spec.upper, size=(samples, 4))
    p = (ChainKinematics(spec).tip_fast(q) - origin) * 1000.0
    near = np.abs(p @ normal) < slab_mm / 2
    uv = np.stack([p[near] @ u, p[near] @ v], axis=1)
    lo = uv.min(axis=0) - 2 * cell_mm
    idx = np.floor((uv - lo) / cell_mm).astype(int)
    shape = tuple(idx.max(axis=0) + 3)
    grid = np.zeros(shape, bool)
    grid[idx[:, 0], idx[:, 1]] = True
    grid = ndimage.binary_closing(grid, structure=np.ones((3, 3), bool))
    centres = np.stack(np.indices(shape), axis=-1).reshape(-1, 2) * cell_mm + lo + cell_mm / 2
    cells = centres[grid.ravel()]
    inside = Delaunay(cells).find_simplex(centres).reshape(shape) >= 0
    unreachable = inside & ~grid
    extent = (lo[0], lo[0] + shape[0] * cell_mm, lo[1], lo[1] + shape[1] * cell_mm)
    share = float(unreachable.sum()) / max(int((inside | grid).sum()), 1)
    return Section(grid, unreachable, tuple(float(e) for e in extent), share)


def plot_sections(sections: dict[str, Section], path, title: str) -> None:
    """One panel per section: reachable (blue), unreachable inside the hull (red)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    cmap = ListedColormap(["white", "tab:blue", "tab:red"])
    fig, axes = plt.subplots(1, len(sections), figsize=(5.2 * len(sections), 4.8), squeeze=False)
    for ax, (label, sec) in zip(axes[0], sections.items(), strict=True):
        image = sec.reachable.astype(int) + 2 * sec.unreachable.astype(int)
        ax.imshow(image.T, origin="lower", extent=sec.extent, cmap=cmap, vmin=0, vmax=2)
        ax.set_title(f"{label}: {sec.void_share:.1%} of the section unreachable")
        ax.set_xlabel("u (mm, F0 x)")
        ax.set_ylabel("v (mm, F0 y)")
        ax.plot(0, 0, "k+", ms=10)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
