"""The kinematic analysis: volumes against the paper, SLI consistency, outputs and schema."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from dexhand.lerobot_ext.cli import main
from dexhand.robots.hand_config import load_hand_config
from dexhand.robots.workspace import PAPER, alpha_shape, sample_tips, voxel_occupancy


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
def analysis(tmp_path_factory):
    out = tmp_path_factory.mktemp("ws")
    assert main(["analyze", "workspace", "--samples", "200000", "--seed", "0",
                 "--alpha-points", "20000", "--out", str(out)]) == 0  # fmt: skip
    return out, json.loads((out / "workspace.json").read_text())


def test_workspace_json_schema_and_consistency(analysis):
    out, data = analysis
    assert data["samples"] == 200000 and data["seed"] == 0 and data["table"] == "convention"
    assert set(data["chains"]) == {"finger", "thumb", "c_hand_finger"}
    for chain in data["chains"].values():
        assert set(chain) >= {"link_sum_mm", "volume_cm3", "sli", "void_fraction"}
        assert "convex_hull" in chain["volume_cm3"] and len(chain["volume_cm3"]) >= 2
        assert set(chain["sli"]) == set(chain["volume_cm3"])
        for method, vol in chain["volume_cm3"].items():
            assert chain["sli"][method] == pytest.approx(
                chain["link_sum_mm"] / 10 / vol ** (1 / 3), rel=1e-4
            )
            assert vol <= chain["volume_cm3"]["convex_hull"] + 1e-6
        assert 0.0 <= chain["void_fraction"] < 1.0
    finger = data["chains"]["finger"]
    assert finger["volume_cm3"]["convex_hull"] == pytest.approx(
        PAPER["finger"]["volume_cm3"], rel=0.03
    )
    assert finger["link_sum_mm"] == pytest.approx(202.13)
    # The paper's continuity point: the C-Hand finger leaves more of its hull unreachable.
    assert data["chains"]["c_hand_finger"]["void_fraction"] > finger["void_fraction"]
    for name in ("workspace.md", "fig4_point_clouds.png", "fig5_envelopes.png"):
        assert (out / name).stat().st_size > 1000
    md = (out / "workspace.md").read_text()
    assert "11623" in md and "Thumb:" in md and "q3 (roll) [-90,90]" in md


def test_literal_table_keeps_hull_volume(hand_config):
    """Flipping finger q2 changes the hull by under 2 % (0.7 % measured at 10^6 samples).

    Not an exact mirror: q2's range [-10, 100] is not symmetric, so the two tables reach
    slightly different sets; the README reports both volumes.
    """
    literal = load_hand_config(convention="literal")
    assert literal.convention == "literal"
    vols = []
    for config in (hand_config, literal):
        tips = sample_tips(config.representative("finger"), 200_000, np.random.default_rng(1),
                           200_000, None)  # fmt: skip
        vols.append(ConvexHull(tips).volume)
    assert vols[0] == pytest.approx(vols[1], rel=0.02)


def test_literal_table_command(tmp_path):
    assert main(["analyze", "workspace", "--samples", "20000", "--table", "literal",
                 "--alpha-points", "5000", "--no-plots", "--out", str(tmp_path)]) == 0  # fmt: skip
    literal = json.loads((tmp_path / "workspace.json").read_text())
    assert literal["table"] == "literal" and literal["samples"] == 20000
