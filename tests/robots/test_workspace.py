"""The kinematic analysis: the README's numbers pinned at a fixed seed, and the CLI's outputs.

The reference numbers below are typed in from the README (10^6 samples, seed 0) and the paper;
none is imported from the code under test, so loosening the code cannot loosen its test.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import ConvexHull

import dexhand.robots.analysis.workspace as workspace
from dexhand.lerobot_ext.cli import main
from dexhand.robots.analysis.workspace import (
    WorkspaceParams,
    alpha_shape,
    analyze,
    thumb_sensitivity,
    voxel_occupancy,
)
from dexhand.robots.model.hand_config import load_hand_config

# The README's table (10^6 samples, seed 0, convention table): convex-hull volume (cm^3),
# Q_L of the hull, voxel volume (cm^3, 5 mm) and void fraction, per chain.
README = {
    "finger": {"hull": 11660.0, "sli": 0.8914, "voxel": 7674.8, "void": 0.383},
    "thumb": {"hull": 5437.5, "sli": 1.4066, "voxel": 4129.6, "void": 0.293},
    "c_hand_finger": {"hull": 12155.8, "sli": 0.8791, "voxel": 7566.6, "void": 0.413},
}
PAPER_FINGER = {"hull": 11623.0, "sli": 0.8923}  # the paper's V_F and Q_F
LINK_SUM_MM = {"finger": 202.13, "thumb": 247.34, "c_hand_finger": 202.13}  # sum |a|+|d|

# Why 10^6 samples: the hull grows with the sample count and its seed-to-seed spread shrinks;
# measured spread over seeds 0-3 at 2*10^5 samples: finger hull 2.1 %, void 1.4 points; at
# 10^6 (seeds 0-2): 0.33 % and 0.26 points. The run is seeded, so its numbers are fixed; the
# tolerances leave room for numerical differences between library versions, are about the
# seed-to-seed spread at 10^6, and the hull's +-0.5 % excludes the literal table's finger
# (11580 cm^3 in the README, -0.69 %).
HULL_REL = 0.005
SLI_ABS = 0.0015  # Q_L ~ V^(-1/3): 0.5 % in V is 0.17 % in Q_L, 0.0015 at Q_L ~ 0.9
VOXEL_REL = 0.01
VOID_ABS = 0.005  # void fractions are rounded to 0.1 % in the README


def test_alpha_shape_and_voxels_on_a_known_solid():
    """A solid ball of radius 5 cm: both envelopes recover 4/3 pi r^3 within a few percent."""
    rng = np.random.default_rng(0)
    p = rng.normal(size=(200_000, 3))
    p = (
        0.05
        * p
        / np.linalg.norm(p, axis=1, keepdims=True)
        * rng.uniform(0, 1, (200_000, 1)) ** (1 / 3)
    )
    exact = 4 / 3 * np.pi * 0.05**3
    vol, faces = alpha_shape(p[:40_000], alpha=0.01)
    assert vol == pytest.approx(exact, rel=0.06)
    assert faces.shape[1:] == (3, 3) and len(faces) > 100
    hull = ConvexHull(p)
    vox, void = voxel_occupancy(p, hull, 0.004)
    assert vox == pytest.approx(exact, rel=0.15)
    assert void < 0.05
    # A hollow shell: half of its hull is empty, and the void fraction says so.
    shell = 0.05 * p / np.linalg.norm(p, axis=1, keepdims=True)
    shell *= rng.uniform(0.79, 1.0, (len(p), 1))
    _, void_shell = voxel_occupancy(shell, ConvexHull(shell), 0.004)
    assert 0.35 < void_shell < 0.6  # inner ball (0.79^3 ~ 49 %) minus voxel blurring


@pytest.fixture(scope="module")
def readme_run():
    """The README's run (10^6 samples, seed 0) through ``analyze``, alpha shapes left out.

    The alpha shape on 60,000 points is most of the 24 s the full run takes; it does not feed
    the hull, voxel or void numbers pinned here, and the random subset it is built on is still
    drawn, so the seeded stream (and every pinned number) is the README's.
    """
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(workspace, "alpha_shape", lambda points, alpha: (np.nan, np.zeros((0, 3, 3))))
        # The README command's method: 5 mm voxels, the alpha subset of 60,000 points drawn.
        params = WorkspaceParams(samples=1_000_000, seed=0, voxel_mm=5.0, alpha_points=60_000)
        return analyze(load_hand_config(convention="convention"), params)


@pytest.mark.parametrize("chain", ["finger", "thumb", "c_hand_finger"])
def test_readme_analysis_at_seed_0(readme_run, chain):
    """Hull, Q_L, voxel volume and void fraction of each chain are the README's table."""
    r = readme_run[chain]
    assert len(r.points) == 1_000_000
    ref = README[chain]
    assert r.link_sum_mm == pytest.approx(LINK_SUM_MM[chain], abs=1e-9)
    assert r.volume_cm3["convex_hull"] == pytest.approx(ref["hull"], rel=HULL_REL)
    assert r.sli["convex_hull"] == pytest.approx(ref["sli"], abs=SLI_ABS)
    # Q_L is the definition applied to the hull: L / V^(1/3), L in cm.
    assert r.sli["convex_hull"] == pytest.approx(
        LINK_SUM_MM[chain] / 10 / r.volume_cm3["convex_hull"] ** (1 / 3), rel=1e-12
    )
    assert r.volume_cm3["voxel_5mm"] == pytest.approx(ref["voxel"], rel=VOXEL_REL)
    assert r.void_fraction == pytest.approx(ref["void"], abs=VOID_ABS)


def test_readme_finger_reproduces_the_paper(readme_run):
    """The paper's finger (V_F 11623 cm^3, Q_F 0.8923) within 0.5 % and 0.002; C-Hand voids."""
    finger = readme_run["finger"]
    assert finger.volume_cm3["convex_hull"] == pytest.approx(PAPER_FINGER["hull"], rel=HULL_REL)
    assert finger.sli["convex_hull"] == pytest.approx(PAPER_FINGER["sli"], abs=0.002)
    # The paper's continuity point: the C-Hand finger leaves more of its hull unreachable,
    # by 3 points in the README (41.3 % vs 38.3 %), well above the 0.26-point seed noise.
    assert readme_run["c_hand_finger"].void_fraction - finger.void_fraction > 0.02


# The CLI runs at a small sample count (its numbers are checked against the library, not the
# README), at seed 3 and with non-default envelope sizes, so a command that dropped --seed,
# --voxel-mm or --alpha-mm for the defaults would not match.
CLI_ARGS = {"samples": 20_000, "seed": 3, "alpha_points": 3000, "alpha_mm": 15.0, "voxel_mm": 10.0}
METHODS = {"convex_hull", "alpha_shape_15mm", "voxel_10mm"}


def _cli(out, table: str, plots: bool) -> dict:
    argv = ["analyze", "workspace", "--table", table, "--out", str(out)]
    for key, value in CLI_ARGS.items():
        argv += [f"--{key.replace('_', '-')}", str(value)]
    assert main(argv + ([] if plots else ["--no-plots"])) == 0
    return json.loads((out / "workspace.json").read_text())


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ws")
    return out, _cli(out, "convention", plots=True)


def test_analyze_command_writes_the_library_numbers(cli_run):
    """Every number in workspace.json and workspace.md equals the library's at the same seed."""
    out, data = cli_run
    assert data["samples"] == CLI_ARGS["samples"] and data["seed"] == CLI_ARGS["seed"]
    assert data["table"] == "convention"
    config = load_hand_config(convention="convention")
    lib = analyze(config, WorkspaceParams(**CLI_ARGS))
    assert set(data["chains"]) == set(lib) == {"finger", "thumb", "c_hand_finger"}
    md = (out / "workspace.md").read_text()
    assert f"{CLI_ARGS['samples']:,} samples, seed {CLI_ARGS['seed']}, convention table" in md
    labels = {"finger": "finger", "thumb": "thumb", "c_hand_finger": "C-Hand finger*"}
    for name, r in lib.items():
        chain = data["chains"][name]
        assert chain["link_sum_mm"] == pytest.approx(LINK_SUM_MM[name], abs=1e-4)
        assert set(chain["volume_cm3"]) == set(chain["sli"]) == set(r.volume_cm3) == METHODS
        for method, vol in r.volume_cm3.items():
            assert chain["volume_cm3"][method] == pytest.approx(vol, abs=0.006)
            assert chain["sli"][method] == pytest.approx(r.sli[method], abs=6e-6)
            # The SLI written is L / V^(1/3) of the volume written (to the rounding).
            assert chain["sli"][method] == pytest.approx(
                LINK_SUM_MM[name] / 10 / chain["volume_cm3"][method] ** (1 / 3), rel=1e-4
            )
            row = f"| {labels[name]} | {method} | {vol:.1f} |"
            assert row in md, f"{row!r} not in workspace.md"
            assert f"| {r.sli[method]:.4f} |" in md
        assert chain["void_fraction"] == pytest.approx(r.void_fraction, abs=6e-6)
        assert f"| {r.void_fraction:.1%} |" in md
        # The alpha shape and voxel envelopes follow concavities: below the hull.
        for method in METHODS - {"convex_hull"}:
            assert chain["volume_cm3"][method] < chain["volume_cm3"]["convex_hull"]
    # The paper's numbers beside ours, and the thumb's readings at the same seed.
    assert "| 11623.00 |" in md and "| 0.8923 |" in md and "| 6542.26 |" in md
    variants = thumb_sensitivity(config, CLI_ARGS["samples"], CLI_ARGS["seed"])
    assert data["thumb_variant_samples"] == CLI_ARGS["samples"]
    assert data["thumb_variants_cm3"] == pytest.approx(variants, abs=0.006)
    for label, vol in variants.items():
        assert f"| {label} | {vol:.1f} |" in md
    for name in ("fig4_point_clouds.png", "fig5_envelopes.png"):
        png = (out / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_analyze_command_literal_table(cli_run, tmp_path):
    """--table literal flips the finger chains only: the thumb's numbers are unchanged."""
    _, convention = cli_run
    literal = _cli(tmp_path, "literal", plots=False)
    assert literal["table"] == "literal" and literal["samples"] == CLI_ARGS["samples"]
    assert (tmp_path / "workspace.md").is_file()
    assert not (tmp_path / "fig4_point_clouds.png").exists()
    # Same seeded stream, same thumb table: an identical thumb; the flipped q2 moves the fingers.
    assert literal["chains"]["thumb"] == convention["chains"]["thumb"]
    for name in ("finger", "c_hand_finger"):
        lit, conv = (d["chains"][name]["volume_cm3"]["convex_hull"] for d in (literal, convention))
        assert abs(lit - conv) > 1.0, f"{name}: literal and convention hulls are the same"
