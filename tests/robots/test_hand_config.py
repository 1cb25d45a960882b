"""The hand description: defaults from the paper and errors that name the field and file."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from dexhand.robots.model.hand_config import (
    HandConfigError,
    default_config_path,
    load_hand_config,
    parse_hand_config,
)


@pytest.fixture()
def raw():
    return yaml.safe_load(default_config_path().read_text())


def test_defaults_follow_spec(hand_config):
    assert hand_config.servo_ids == list(range(1, 17))
    assert hand_config.joint_names[:4] == [
        "index_mcp_flex", "index_mcp_abd", "index_pip", "index_dip"
    ]  # fmt: skip
    assert hand_config.joint_names[12:] == [
        "thumb_cmc_abd", "thumb_cmc_rot", "thumb_mcp", "thumb_ip"
    ]  # fmt: skip
    np.testing.assert_allclose(np.degrees(hand_config.chains[0].lower), [-10, -90, -10, -10])
    np.testing.assert_allclose(np.degrees(hand_config.chains[3].upper), [90, 100, 100, 100])
    np.testing.assert_allclose(np.degrees(hand_config.c_hand_finger.lower), [-90, -10, -10, -10])
    assert hand_config.chains[0].link_sum_mm == pytest.approx(202.13)
    assert hand_config.chains[3].link_sum_mm == pytest.approx(247.34)
    assert hand_config.chains[3].signed_link_sum_mm == pytest.approx(175.34)


# SPEC §1, typed in: (d mm, a mm, alpha deg, offset deg) per DH row.
SPEC_DH = {
    "finger": [(17, 0, 90, 0), (0, 47, -90, 90), (0, 16, -90, 0), (0, 52.13, 0, 0), (0, 70, 0, 0)],
    "thumb": [
        (17, 24.34, 0, 90),
        (-36, 0, -90, -90),
        (46.12, 0, 90, 90),
        (0, 60.51, 0, 90),
        (0, 63.37, 0, 0),
    ],
}
# Palm layout: origin (mm) and the base axes x0, y0, z0 (columns) in palm coordinates.
SPEC_BASES = {
    "index": ((0, 45, 95), np.eye(3)),
    "middle": ((0, 0, 95), np.eye(3)),
    "ring": ((0, -45, 95), np.eye(3)),
    "thumb": ((25, 15, 30), np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], float).T),
}


def test_dh_tables_and_palm_layout_follow_spec(hand_config):
    for chain in (*hand_config.chains, hand_config.c_hand_finger):
        rows = [
            (1000 * r.d, 1000 * r.a, np.degrees(r.alpha), np.degrees(r.offset)) for r in chain.dh
        ]
        table = SPEC_DH["finger" if chain.name == "c_hand_finger" else chain.type]
        np.testing.assert_allclose(rows, table, atol=1e-9, err_msg=chain.name)
    for chain in hand_config.chains:
        origin, axes = SPEC_BASES[chain.name]
        np.testing.assert_allclose(chain.base[:3, 3] * 1000, origin, atol=1e-9, err_msg=chain.name)
        np.testing.assert_allclose(chain.base[:3, :3], axes, atol=1e-12, err_msg=chain.name)


def test_default_is_the_convention_table(hand_config):
    """Packaged default: finger q2 flipped (flexion toward the palm); literal: none flipped."""
    assert hand_config.convention == "convention"
    literal = load_hand_config(convention="literal")
    for chain in (*hand_config.chains, hand_config.c_hand_finger):
        expected = [-1, 1, 1, 1] if chain.type == "finger" else [1, 1, 1, 1]
        np.testing.assert_array_equal(chain.signs, expected, err_msg=chain.name)
    for chain in (*literal.chains, literal.c_hand_finger):
        np.testing.assert_array_equal(chain.signs, [1, 1, 1, 1], err_msg=chain.name)


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda d: d["dh_tables"]["finger"][2].pop("a"), "dh_tables.finger[2].a"),
        (lambda d: d["dh_tables"]["thumb"][1].update(d="x"), "dh_tables.thumb[1].d"),
        (lambda d: d["limits"]["finger"].__setitem__(0, [100, -10]), "limits.finger[0]"),
        (lambda d: d["chains"][3].update(type="pinky"), "chains[3].type"),
        (lambda d: d["chains"][1]["base"].update(x=[1, 1, 0]), "chains[1].base"),
        (lambda d: d["chains"][2].update(servo_ids=[1, 2, 3]), "chains[2].servo_ids"),
        (lambda d: d.update(convention="mirrored"), "convention"),
        (lambda d: d.pop("c_hand_finger"), "c_hand_finger"),
    ],
)
def test_bad_field_is_named(raw, edit, field):
    data = copy.deepcopy(raw)
    edit(data)
    with pytest.raises(HandConfigError) as err:
        parse_hand_config(data, "bad.yaml")
    assert "bad.yaml" in str(err.value) and f"'{field}" in str(err.value)


def test_duplicate_servo_ids_rejected(raw):
    data = copy.deepcopy(raw)
    data["chains"][1]["servo_ids"] = [1, 6, 7, 8]
    with pytest.raises(HandConfigError, match="unique"):
        parse_hand_config(data, "dup.yaml")


def test_missing_and_corrupt_files(tmp_path):
    with pytest.raises(HandConfigError, match="not found"):
        load_hand_config(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("dh_tables: [unclosed")
    with pytest.raises(HandConfigError, match="not valid YAML"):
        load_hand_config(bad)
