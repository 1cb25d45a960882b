"""The paper's kinematic analysis (section IV-A): Monte Carlo workspaces, volumes, SLI, voids.

Method, for each chain (finger, thumb, C-Hand finger):

1. sample N joint configurations uniformly inside the joint limits and compute the fingertip
   positions (the paper's Monte Carlo point cloud);
2. workspace volume three ways: the convex hull (an upper bound that fills every concavity),
   an alpha shape (the union of Delaunay tetrahedra whose circumradius is below ``alpha``, on
   a random subset of the cloud: the envelope that follows concavities, like MATLAB's
   ``alphaShape``), and voxel occupancy (cubes of side ``voxel`` holding at least one sample,
   after one morphological closing that bridges the sampling gaps);
3. structural length L = sum(|a_i| + |d_i|) and structural length index Q_L = L / V^(1/3);
4. ``void_fraction``: the share of the convex hull's voxels that no sample reaches (after the
   same closing), i.e. the "vacuum" the paper points at in the C-Hand finger's workspace.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull, Delaunay

from dexhand.robots.model.hand_config import ChainSpec, HandConfig
from dexhand.robots.model.kinematics import ChainKinematics

# The paper's printed values (cm^3, cm).
PAPER = {
    "finger": {"volume_cm3": 11623.0, "link_sum_cm": 20.213, "sli": 0.8923},
    "thumb": {"volume_cm3": 6542.26, "link_sum_cm": 17.664, "sli": 0.9445},
}

M3_TO_CM3 = 1e6


@dataclass(frozen=True)
class WorkspaceParams:
    samples: int = 1_000_000
    seed: int = 0
    voxel_mm: float = 5.0
    alpha_mm: float = 12.0
    alpha_points: int = 60_000
    chunk: int = 200_000


@dataclass
class ChainWorkspace:
    """Results for one chain; ``points`` are fingertip positions in the chain's palm frame (m)."""

    name: str
    spec: ChainSpec
    points: np.ndarray
    link_sum_mm: float
    volume_cm3: dict[str, float] = field(default_factory=dict)
    sli: dict[str, float] = field(default_factory=dict)
    void_fraction: float = 0.0
    alpha_faces: np.ndarray | None = None  # boundary triangles of the alpha shape, (F, 3, 3) m

    def to_json(self) -> dict:
        return {
            "link_sum_mm": round(self.link_sum_mm, 4),
            "volume_cm3": {k: round(v, 2) for k, v in self.volume_cm3.items()},
            "sli": {k: round(v, 5) for k, v in self.sli.items()},
            "void_fraction": round(self.void_fraction, 5),
        }


def sample_tips(
    spec: ChainSpec, n: int, rng: np.random.Generator, chunk: int, progress: Callable | None
) -> np.ndarray:
    """Fingertip positions of ``n`` uniform joint samples, computed in chunks."""
    kin = ChainKinematics(spec)
    out = np.empty((n, 3))
    for start in range(0, n, chunk):
        stop = min(start + chunk, n)
        q = rng.uniform(spec.lower, spec.upper, size=(stop - start, 4))
        out[start:stop] = kin.tip_fast(q)
        if progress:
            progress(stop - start)
    return out


def alpha_shape(points: np.ndarray, alpha: float) -> tuple[float, np.ndarray]:
    """Volume and boundary triangles of the alpha shape of ``points`` (radius ``alpha``)."""
    tri = Delaunay(points)
    simplices = tri.simplices
    p = points[simplices]  # (T, 4, 3)
    # Circumradius of each tetrahedron: solve 2 (p_i - p_0) . c = |p_i|^2 - |p_0|^2.
    a = 2.0 * (p[:, 1:] - p[:, :1])
    b = np.sum(p[:, 1:] ** 2, axis=2) - np.sum(p[:, :1] ** 2, axis=2)
    det = np.linalg.det(a)
    ok = np.abs(det) > 1e-18
    centre = np.zeros((len(p), 3))
    centre[ok] = np.linalg.solve(a[ok], b[ok][..., None])[..., 0]
    radius = np.where(ok, np.linalg.norm(centre - p[:, 0], axis=1), np.inf)
    keep = radius < alpha
    kept = p[keep]
    edges = kept[:, 1:] - kept[:, :1]  # (K, 3, 3)
    volume = float(np.sum(np.abs(np.linalg.det(edges))) / 6.0)
    # Boundary: faces that belong to exactly one kept tetrahedron.
    faces = np.concatenate(
        [simplices[keep][:, idx] for idx in ([0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3])]
    )
    faces_sorted = np.sort(faces, axis=1)
    _, inverse, counts = np.unique(faces_sorted, axis=0, return_inverse=True, return_counts=True)
    boundary = faces[counts[inverse.ravel()] == 1]
    return volume, points[boundary]


def voxel_occupancy(points: np.ndarray, hull: ConvexHull, voxel: float) -> tuple[float, float]:
    """Voxel-occupancy volume (m^3) and the share of the convex hull's voxels left empty."""
    lo = points.min(axis=0) - 2 * voxel
    idx = np.floor((points - lo) / voxel).astype(np.int64)
    shape = idx.max(axis=0) + 3
    grid = np.zeros(shape, dtype=bool)
    grid[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    grid = ndimage.binary_closing(grid, structure=np.ones((3, 3, 3), bool))
    volume = float(grid.sum()) * voxel**3
    # Voxel centres inside the convex hull: a point location in the Delaunay tetrahedra of the
    # hull's vertices (100x faster than testing every centre against every hull facet).
    centres = np.stack(np.indices(shape), axis=-1).reshape(-1, 3) * voxel + lo + voxel / 2
    inside = Delaunay(hull.points[hull.vertices]).find_simplex(centres) >= 0
    inside_grid = inside.reshape(shape)
    n_inside = int(inside_grid.sum())
    void = float(np.sum(inside_grid & ~grid)) / max(n_inside, 1)
    return volume, void


def analyze_chain(
    name: str,
    spec: ChainSpec,
    params: WorkspaceParams,
    rng: np.random.Generator,
    progress: Callable | None = None,
) -> ChainWorkspace:
    points = sample_tips(spec, params.samples, rng, params.chunk, progress)
    result = ChainWorkspace(name=name, spec=spec, points=points, link_sum_mm=spec.link_sum_mm)
    hull = ConvexHull(points)
    result.volume_cm3["convex_hull"] = hull.volume * M3_TO_CM3
    subset = points[rng.choice(len(points), min(params.alpha_points, len(points)), replace=False)]
    alpha_vol, result.alpha_faces = alpha_shape(subset, params.alpha_mm / 1000.0)
    result.volume_cm3[f"alpha_shape_{params.alpha_mm:g}mm"] = alpha_vol * M3_TO_CM3
    vox_vol, result.void_fraction = voxel_occupancy(points, hull, params.voxel_mm / 1000.0)
    result.volume_cm3[f"voxel_{params.voxel_mm:g}mm"] = vox_vol * M3_TO_CM3
    length_cm = result.link_sum_mm / 10.0
    result.sli = {k: length_cm / v ** (1.0 / 3.0) for k, v in result.volume_cm3.items()}
    return result


# Readings of the thumb's table tried to explain the gap to the paper's thumb volume.
THUMB_VARIANTS_DEG = {
    "as printed (q2 [0,90], q3 [-10,100])": ([0, -10, -10, -10], [90, 100, 100, 100]),
    "q3 (roll) [-90,90]": ([0, -90, -10, -10], [90, 90, 100, 100]),
    "q2 [-10,100]": ([-10, -10, -10, -10], [100, 100, 100, 100]),
    "q2 and q3 limits swapped": ([-10, 0, -10, -10], [100, 90, 100, 100]),
}


def thumb_sensitivity(config: HandConfig, samples: int, seed: int) -> dict[str, float]:
    """Convex-hull volume (cm^3) of the thumb under each reading in ``THUMB_VARIANTS_DEG``."""
    thumb = config.representative("thumb")
    kin = ChainKinematics(thumb)
    out = {}
    for label, (lo, hi) in THUMB_VARIANTS_DEG.items():
        q = np.random.default_rng(seed).uniform(np.radians(lo), np.radians(hi), (samples, 4))
        out[label] = ConvexHull(kin.tip_fast(q)).volume * M3_TO_CM3
    return out


def analysis_chains(config: HandConfig) -> dict[str, ChainSpec]:
    """The three chains the paper compares, keyed as in ``workspace.json``."""
    return {
        "finger": config.representative("finger"),
        "thumb": config.representative("thumb"),
        "c_hand_finger": config.c_hand_finger,
    }


def analyze(
    config: HandConfig, params: WorkspaceParams, progress: Callable | None = None
) -> dict[str, ChainWorkspace]:
    """Run the analysis for the finger, the thumb and the C-Hand finger (one seeded stream)."""
    rng = np.random.default_rng(params.seed)
    return {
        name: analyze_chain(name, spec, params, rng, progress)
        for name, spec in analysis_chains(config).items()
    }
