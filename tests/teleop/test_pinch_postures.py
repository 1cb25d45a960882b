"""Pinch postures: a person's held pinch makes the robot's own pinch of that finger.

Why they exist: at the index's and ring's pinch_object places the robot's tip-to-tip solution
turns the pads past each other and a held cube slips out in the turn; the robot's own pinch
there (the scripted expert's, pads facing) abducts the index 42 degrees toward the thumb,
which a person's index cannot. So a held pinch takes the robot's shape.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from dexhand.teleop.keypoints import TIPS
from dexhand.teleop.palm_frame import to_palm
from dexhand.teleop.retarget.config import load_retarget_config
from dexhand.teleop.retarget.posture_table import load_table, table_path
from dexhand.teleop.retarget.postures import POSTURE_FROM
from dexhand.teleop.retarget.retargeter import Retargeter
from dexhand.teleop.retarget.terms import ANCHOR_FULL, MM

FINGERS = ("index", "middle", "ring")


def _digits(q: np.ndarray, finger: str, hand_config) -> np.ndarray:
    names = [c.name for c in hand_config.chains]
    fi, ti = names.index(finger), names.index("thumb")
    return np.r_[q[4 * fi : 4 * fi + 4], q[4 * ti : 4 * ti + 4]]


@pytest.mark.parametrize("finger", FINGERS)
def test_a_held_pinch_makes_the_robots_own_pinch_where_the_person_holds_it(finger, hand_config):
    """Synthetic people's pinches (true 3-D keypoints) end on the table's posture at their
    pinch's offset: within 0.5 degrees on every joint of the finger and the thumb where the
    offset is inside the table's grid, within 10 where it is beyond (then the edge posture is
    moved). Without the postures they end 20 degrees or more away (tip to tip)."""
    from dexhand.people.synthetic_hand import SyntheticHand
    from dexhand.teleop.pinch import hand_size

    cfg = load_retarget_config()
    for seed in range(4):
        hand = SyntheticHand(seed)
        kp = hand.keypoints(f"pinch_{finger}")
        c = dataclasses.replace(cfg, human_size=hand_size(hand.keypoints("open")), max_time_ms=1e4)
        rt = Retargeter(c, hand_config)
        palm = to_palm(kp, "right", rt.alpha() * MM)
        post = rt.postures
        mid = 0.5 * (palm[TIPS[finger]] + palm[TIPS["thumb"]])
        offset = post.gain * (mid - np.asarray(post.usual[finger]))
        want = np.asarray(post.pose_deg(finger, offset.tolist()))
        worst = {}
        for name, cc in (("postures", c), ("without", dataclasses.replace(c, pinch_postures=None))):
            r = Retargeter(cc, hand_config)
            for _ in range(12):
                q = np.degrees(r.retarget(kp, "right"))
            worst[name] = float(np.abs(_digits(q, finger, hand_config) - want).max())
        inside = np.abs(offset).max() <= post.half * post.step
        assert worst["postures"] < (0.5 if inside else 10.0), (seed, offset, worst)
        assert worst["without"] > 20.0, (seed, worst)


def test_the_posture_follows_the_persons_pinch_by_the_gain(hand_config):
    """Keypoints only: a person's pinch moved by d moves the posture's offset by gain * d;
    the other digits' targets stay the person's."""
    cfg = load_retarget_config()
    post = Retargeter(cfg, hand_config).postures
    kp = np.random.default_rng(0).normal(0.0, 30.0, (21, 3))
    ring, thumb = TIPS["ring"], TIPS["thumb"]
    kp += np.asarray(post.usual["ring"]) - 0.5 * (kp[ring] + kp[thumb])
    d = np.array([6.0, -4.0, 10.0])
    act = {"index": 0.0, "middle": 0.0, "ring": 1.0}
    a, holds, terms = post.apply(kp.tolist(), kp.tolist(), act)
    b, _, _ = post.apply((kp + d).tolist(), (kp + d).tolist(), act)
    np.testing.assert_allclose(a[ring], post.points("ring", [0.0, 0.0, 0.0])["ring"][1])
    moved = post.points("ring", list(cfg.pinch_anchor_gain * d))
    np.testing.assert_allclose(b[ring], moved["ring"][1])
    for k in (TIPS["index"], TIPS["middle"], TIPS["pinky"], 0):  # and the wrist
        assert a[k] == kp.tolist()[k]
    assert holds["ring"] > 0 and holds["thumb"] > 0 and terms["ring"] == 0.0


def test_the_posture_ramps_in_between_its_activations(hand_config):
    post = Retargeter(load_retarget_config(), hand_config).postures
    assert post.weights({"ring": POSTURE_FROM}) == {}  # a thumb resting near the ring
    half = 0.5 * (POSTURE_FROM + ANCHOR_FULL)
    assert post.weights({"ring": half})["ring"] == pytest.approx(0.5)
    assert post.weights({"ring": 0.9})["ring"] == 1.0
    kp = np.random.default_rng(1).normal(0.0, 30.0, (21, 3)).tolist()
    act = {"index": 0.1, "middle": 0.0, "ring": POSTURE_FROM}
    same, holds, terms = post.apply(kp, kp, act)
    assert same is kp and holds == {} and terms == act


def test_the_table_interpolates_between_its_grid_points(hand_config):
    post = Retargeter(load_retarget_config(), hand_config).postures
    grid = post.grids["index"]
    h, step = post.half, post.step
    np.testing.assert_allclose(post.pose_deg("index", [0.0, 0.0, 0.0]), grid[h][h][h])
    between = post.pose_deg("index", [0.5 * step, 0.0, 0.0])
    np.testing.assert_allclose(between, 0.5 * np.add(grid[h][h][h], grid[h + 1][h][h]))
    edge = post.pose_deg("index", [0.0, 0.0, 99.0])  # beyond the grid: its edge
    np.testing.assert_allclose(edge, grid[h][h][2 * h])


def test_the_packaged_table_holds_the_experts_closed_pinches(hand_config):
    """The table's centre postures are the scripted expert's pinch
    (envs.object_experts.pinch_object_poses) of its small cube at the finger's pinch_object
    place; its robot tips are within the 20 mm that count as a pinch (issue 17's check)."""
    from dexhand.envs.object_experts import pinch_object_poses
    from dexhand.robots.sim.objects import (
        PINCH_AXES,
        PINCH_DENSITY,
        PINCH_PLACES,
        SceneObject,
        _quat_x_to,
    )
    from dexhand.teleop.retarget.metrics import thumb_gaps_mm

    cfg = load_retarget_config()
    rt = Retargeter(cfg, hand_config)
    data = json.loads(table_path(cfg.pinch_postures).read_text())
    size = data["cube_mm"] / 1000.0
    for finger in FINGERS:
        quat = tuple(float(v) for v in _quat_x_to(np.asarray(PINCH_AXES[finger])))
        cube = SceneObject("cube", (size,) * 3, PINCH_PLACES[finger], quat, True, finger,
                           PINCH_DENSITY)  # fmt: skip
        expert = _digits(next(pinch_object_poses(hand_config, cube, finger)), finger, hand_config)
        centre = rt.postures.pose_deg(finger, [0.0, 0.0, 0.0])
        np.testing.assert_allclose(centre, expert, atol=0.01)
        full = np.zeros(16)
        full[rt.slices[finger]], full[rt.slices["thumb"]] = centre[:4], centre[4:]
        assert thumb_gaps_mm(np.radians(full)[None], rt)[finger][0] < 20.0


def test_bad_tables_are_named(tmp_path):
    bad = tmp_path / "postures.json"
    ring = {"poses_deg": [[[0]]]}
    table = {"step_mm": 5, "half": 1, "hand_tips_mm": [], "fingers": {"ring": ring}}
    bad.write_text(json.dumps(table))
    with pytest.raises(ValueError, match="postures.json.*ring.*3x3x3"):
        load_table(str(bad))
    bad.write_text("{")
    with pytest.raises(ValueError, match="unreadable"):
        load_table(str(bad))
    cfg = load_retarget_config()
    with pytest.raises(ValueError, match="missing.json: unreadable"):
        dataclasses.replace(cfg, pinch_postures=str(tmp_path / "missing.json")).validate()
    with pytest.raises(ValueError, match="pinch_postures needs pinch_anchors"):
        dataclasses.replace(cfg, pinch_anchors=None).validate()


def test_a_table_made_for_another_hand_is_not_used(hand_config):
    """The table's angles are one hand's pinch: a design candidate with longer fingers
    (the optimiser's) retargets without it, as before the postures."""
    from dexhand.design.space import DesignSpace

    space = DesignSpace()
    other = space.config(space.clip_round(space.default_vector() * 1.1))
    assert Retargeter(load_retarget_config(), hand_config).postures is not None
    assert Retargeter(load_retarget_config(), other).postures is None
