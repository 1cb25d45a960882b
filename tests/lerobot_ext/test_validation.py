"""Bad input is refused with a message that names the file and the field (issue 10, item 4).

One case per bad input: the hand config (unknown keys, non-finite numbers, wrong counts,
missing chains, bad enums), the keypoints the retargeter is given (none detected, the other
hand than ``--hand``), faults the emulator cannot inject, and videos ``track`` cannot fully
decode. Each expected field path and phrase is written here.
"""

from __future__ import annotations

import copy
import json
import logging
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from dexhand.robots.model.hand_config import (
    HandConfigError,
    default_config_path,
    load_hand_config,
)

RAW = yaml.safe_load(default_config_path().read_text())


def _chain(data: dict, name: str) -> dict:
    return next(c for c in data["chains"] if c["name"] == name)


# (edit of the packaged YAML, the field the message must name, a phrase it must contain)
HAND_CASES = {
    "unknown top-level key": (lambda d: d.update(limts=d["limits"]), "limts", "unknown field"),
    "unknown chain key": (
        lambda d: _chain(d, "ring").update(servo_id=[9, 10, 11, 12]),
        "chains[2].servo_id",
        "unknown field",
    ),
    "unknown DH key": (
        lambda d: d["dh_tables"]["finger"][1].update(alfa=0.0),
        "dh_tables.finger[1].alfa",
        "unknown field",
    ),
    "unknown base key": (
        lambda d: _chain(d, "middle")["base"].update(orign=[0, 0, 0]),
        "chains[1].base.orign",
        "unknown field",
    ),
    "unknown limits key": (
        lambda d: d["limits"].update(pinky=[[0, 1]] * 4),
        "limits.pinky",
        "unknown field",
    ),
    "unknown servo bus": (
        lambda d: d["servos"].update({"feetech-xyz": {"model": "x", "protocol": 0}}),
        "servos.feetech-xyz",
        "unknown field",
    ),
    "NaN limit": (
        lambda d: d["limits"]["finger"].__setitem__(0, [math.nan, 100]),
        "limits.finger[0]",
        "finite",
    ),
    "inf limit": (
        lambda d: d["limits"]["thumb"].__setitem__(2, [-10, math.inf]),
        "limits.thumb[2]",
        "finite",
    ),
    "NaN origin": (
        lambda d: _chain(d, "middle")["base"].update(origin=[0.0, math.nan, 95.0]),
        "chains[1].base.origin",
        "finite",
    ),
    "inf axis": (
        lambda d: _chain(d, "index")["base"].update(x=[math.inf, 0, 0]),
        "chains[0].base.x",
        "finite",
    ),
    "NaN DH length": (
        lambda d: d["dh_tables"]["thumb"][3].update(a=math.nan),
        "dh_tables.thumb[3].a",
        "finite",
    ),
    "boolean limit": (
        lambda d: d["limits"]["finger"].__setitem__(1, [True, 90]),
        "limits.finger[1]",
        "expected [lower, upper]",
    ),
    "three limit pairs": (
        lambda d: d["limits"].update(finger=d["limits"]["finger"][:3]),
        "limits.finger",
        "expected 4",
    ),
    "two-number origin": (
        lambda d: _chain(d, "index")["base"].update(origin=[0.0, 45.0]),
        "chains[0].base.origin",
        "expected a list of 3",
    ),
    "four DH rows": (
        lambda d: d["dh_tables"].update(thumb=d["dh_tables"]["thumb"][:4]),
        "dh_tables.thumb",
        "expected 5 rows",
    ),
    "three joint names": (
        lambda d: d["joint_names"].update(finger=d["joint_names"]["finger"][:3]),
        "joint_names.finger",
        "expected 4 names",
    ),
    "a hand without a thumb": (
        lambda d: d.update(chains=[c for c in d["chains"] if c["type"] != "thumb"]),
        "chains",
        "no chain of type 'thumb'",
    ),
    "a hand without fingers": (
        lambda d: d.update(chains=[c for c in d["chains"] if c["type"] == "thumb"]),
        "chains",
        "no chain of type 'finger'",
    ),
    "protocol: zero": (
        lambda d: d["servos"]["feetech-sts"].update(protocol="zero"),
        "servos.feetech-sts.protocol",
        "protocol 0",
    ),
    "wrong protocol number": (
        lambda d: d["servos"]["dynamixel"].update(protocol=1),
        "servos.dynamixel.protocol",
        "protocol 2",
    ),
    "unknown chain type": (
        lambda d: _chain(d, "thumb").update(type="pinky"),
        "chains[3].type",
        "is not one of",
    ),
    "units in cm": (lambda d: d["units"].update(length="cm"), "units.length", "'mm'"),
    "bad joint-name template": (
        lambda d: d["joint_names"]["finger"].__setitem__(0, "{g}_mcp_flex"),
        "joint_names.finger[0]",
        "template",
    ),
    "chain name not a name": (
        lambda d: _chain(d, "ring").update(name=7),
        "chains[2].name",
        "expected a name",
    ),
    "unknown sign-convention chain": (
        lambda d: d["conventions"]["literal"].update(thum=[1, 1, 1, 1]),
        "conventions.literal.thum",
        "unknown field",
    ),
    "unknown C-Hand key": (
        lambda d: d["c_hand_finger"].update(limit=[]),
        "c_hand_finger.limit",
        "unknown field",
    ),
}


@pytest.mark.parametrize("case", list(HAND_CASES))
def test_bad_hand_config_names_the_file_and_the_field(case, tmp_path):
    edit, field, phrase = HAND_CASES[case]
    data = copy.deepcopy(RAW)
    edit(data)
    path = tmp_path / "hand.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(HandConfigError) as err:
        load_hand_config(path)
    message = str(err.value)
    assert str(path) in message, message
    assert f"field '{field}'" in message, message
    assert phrase in message, message


def test_the_packaged_hand_config_still_loads():
    hand = load_hand_config()
    assert len(hand.joint_names) == 16 and {c.type for c in hand.chains} == {"finger", "thumb"}


# -- the retargeter's input -------------------------------------------------------------------
@pytest.fixture(scope="module")
def sequences():
    """A right and a left synthetic hand under a random camera (their chirality is known)."""
    from dexhand.people.synthetic_hand import SyntheticHand

    return {
        hand: SyntheticHand(seed=4, hand=hand).sequence(cycles=1, motion=1.0, noise_m=0.002)
        for hand in ("right", "left")
    }


def test_all_undetected_input_is_refused():
    from dexhand.teleop.retarget.retargeter import HandInputError, check_keypoints

    with pytest.raises(HandInputError, match=r"kp\.npy: no frame has a detected hand"):
        check_keypoints(np.full((50, 21, 3), np.nan), "right", "kp.npy")
    with pytest.raises(HandInputError, match=r"kp\.npy: no frames"):
        check_keypoints(np.zeros((0, 21, 3)), "right", "kp.npy")


@pytest.mark.parametrize("true_hand", ["right", "left"])
def test_chirality_against_the_hand_asked_for(sequences, true_hand):
    from dexhand.teleop.retarget.retargeter import ChiralityError, check_keypoints

    kp = sequences[true_hand].keypoints.copy()
    kp[::7] = np.nan  # lost frames do not vote
    report = check_keypoints(kp, true_hand, "kp.npy")  # the right answer passes
    assert report["palm_side_median"] > 0.2 and report["palm_side_negative"] < 0.05
    other = "left" if true_hand == "right" else "right"
    with pytest.raises(ChiralityError) as err:
        check_keypoints(kp, other, "kp.npy")
    assert f"kp.npy: these keypoints are of a {true_hand} hand" in str(err.value)
    assert f"pass --hand {true_hand}" in str(err.value)


def test_chirality_of_a_real_tracked_right_hand(tracked_hand_video):
    """MediaPipe on the shared video of a real right hand: right passes, its mirror image
    (a left hand) is refused as a right one."""
    from dexhand.teleop.retarget.retargeter import ChiralityError, check_keypoints

    kp = np.asarray(tracked_hand_video[0], dtype=float)
    assert check_keypoints(kp, "right")["palm_side_negative"] == 0.0
    with pytest.raises(ChiralityError, match="of a left hand"):
        check_keypoints(kp * np.array([-1.0, 1.0, 1.0]), "right")


@pytest.mark.parametrize("wrong", [True, False])
def test_live_retargeting_warns_once_on_the_other_hand(sequences, caplog, wrong):
    from dexhand.teleop.retarget.retargeter import CHIRALITY_WINDOW, Retargeter

    rt = Retargeter()
    kp = sequences["left"].keypoints[: CHIRALITY_WINDOW + 5]
    with caplog.at_level(logging.WARNING, logger="dexhand.teleop.retarget.retargeter"):
        for frame in kp:
            rt.retarget(frame, "right" if wrong else "left")
    warnings = [r for r in caplog.records if "looks like a left hand" in r.getMessage()]
    assert rt.chirality_suspect is wrong and len(warnings) == int(wrong)


# -- faults the emulator cannot inject --------------------------------------------------------
FAULT_CASES = {
    "a rate for 'missing'": (
        dict(kind="missing", rate=0.5, motor=3),
        "feetech-sts",
        "takes no rate",
    ),
    "'missing' on a servo the bus lacks": (
        dict(kind="missing", motor=99),
        "feetech-sts",
        "motor 99 is not on this bus",
    ),
    "'drop' on a servo the bus lacks": (
        dict(kind="drop", rate=0.1, motor=0),
        "dynamixel",
        "motor 0 is not on this bus",
    ),
    "a Dynamixel bit on Feetech": (
        dict(kind="error_bits", bits=("encoder",)),
        "feetech-sts",
        "feetech-sts servos have no error bit ['encoder']",
    ),
    "a Feetech bit on Dynamixel": (
        dict(kind="error_bits", bits=("angle_sensor",)),
        "dynamixel",
        "dynamixel servos have no error bit ['angle_sensor']",
    ),
    "no error bits": (dict(kind="error_bits", bits=()), "feetech-scs", "at least one error bit"),
    "a NaN delay": (dict(kind="late", delay_ms=math.nan), "feetech-sts", "delay_ms"),
}


@pytest.mark.parametrize("case", list(FAULT_CASES))
def test_faults_the_emulator_cannot_inject_are_refused(case):
    from dexhand.robots.bus.emulator import ServoEmulator
    from dexhand.robots.bus.emulator_faults import FaultSpec

    kwargs, protocol, phrase = FAULT_CASES[case]
    with pytest.raises(ValueError) as err:
        ServoEmulator(protocol, faults=[FaultSpec(**kwargs)])
    assert phrase in str(err.value), str(err.value)


# -- videos track cannot fully decode ---------------------------------------------------------
def _faststart_video(path: Path, frames: int = 40) -> None:
    """A small H.264 MP4 with its index first (so a cut file still opens) and noisy frames."""
    import av

    rng = np.random.default_rng(0)
    with av.open(str(path), "w", options={"movflags": "faststart"}) as out:
        stream = out.add_stream("libx264", rate=30)
        stream.width, stream.height, stream.pix_fmt = 96, 96, "yuv420p"
        for _ in range(frames):
            img = rng.integers(0, 255, (96, 96, 3), dtype=np.uint8)
            for packet in stream.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)


def test_track_reports_frames_it_could_not_decode(tmp_path, capsys):
    from dexhand.lerobot_ext.cli import main

    whole, cut = tmp_path / "whole.mp4", tmp_path / "cut.mp4"
    _faststart_video(whole)
    data = whole.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    out = tmp_path / "kp.npy"
    assert main(["track", "--video", str(cut), "--output", str(out), "--quiet",
                 "--model-complexity", "0"]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()[-1]
    meta = json.loads(Path(f"{out}.json").read_text())
    assert meta["frames_expected"] == 40 and 0 < meta["frames"] < 40
    assert meta["undecoded_frames"] == 40 - meta["frames"]
    assert f"decoded only {meta['frames']} of the 40 frames of {cut}" in err
    assert np.load(out).shape == (meta["frames"], 21, 3)  # what was read is kept
    # The whole file: every frame decoded, success.
    assert main(["track", "--video", str(whole), "--output", str(out), "--quiet",
                 "--model-complexity", "0"]) == 0  # fmt: skip
    assert json.loads(Path(f"{out}.json").read_text())["undecoded_frames"] == 0


def test_track_refuses_a_file_that_is_no_video(tmp_path, capsys):
    from dexhand.lerobot_ext.cli import main

    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00" * 1000)
    assert main(["track", "--video", str(bad), "--output", str(tmp_path / "kp.npy")]) == 2
    assert f"cannot open {bad} as a video" in capsys.readouterr().err
