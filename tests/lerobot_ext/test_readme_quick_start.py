"""The README's quick start, as a user types it: every ``dexhand`` command parses, and the
simulated ones run at small sizes (the README cannot drift from the code).

Not run here: the webcam (no camera), the real hand and ``dexhand emulate`` (a daemon), the
burn-in (minutes; tests/lerobot_ext/test_burn_in.py runs it for seconds), the
native ``lerobot-*`` lines (the same scripts the wrappers run; tests/lerobot_ext/test_record.py
and test_pipeline.py run them natively).
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# What each command run here gets appended, so that it runs in seconds.
SMALL = {
    "teleop": ["--duration", "1"],
    "record": ["--episodes", "1", "--episode-s", "0.5"],
    "train": ["--steps", "20"],
    "eval": ["--episodes", "1", "--videos", "0"],
    "replay": [],
}
NOT_HERE = ("webcam:", "--preset real", "--port /dev/ttyUSB0", "emulate", "--preset sim_expert",
            "grasp_expert")  # fmt: skip


def quick_start_commands() -> list[str]:
    """The ``dexhand`` command lines of the README's Quick start, continuations joined."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    lines = []
    for block in re.findall(r"```bash\n(.*?)```", section, re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("  #")[0].strip().rstrip("&").strip()
            if line.startswith("dexhand "):
                lines.append(line)
    return lines


def test_every_quick_start_command_parses():
    from dexhand.lerobot_ext.cli import build_parser

    commands = quick_start_commands()
    assert len(commands) >= 10
    for line in commands:
        argv = shlex.split(line)[1:]
        argv = argv[: argv.index("--")] if "--" in argv else argv
        build_parser(argv).parse_args(argv)  # an unknown option exits 2 here


def test_the_simulated_quick_start_runs_in_order(tmp_path, hand_video):
    runnable = [c for c in quick_start_commands() if not any(n in c for n in NOT_HERE)]
    kinds = [shlex.split(c)[1] for c in runnable]
    assert kinds[:2] == ["teleop", "teleop"] and {"record", "train", "eval", "replay"} <= set(kinds)
    for line in runnable:
        argv = shlex.split(line.replace("../shared/data/human_hand_video.mp4", str(hand_video)))
        small = SMALL[argv[1]]
        argv = argv[:argv.index("--")] + small + argv[argv.index("--"):] if "--" in argv else (
            argv + small)  # fmt: skip
        proc = subprocess.run([sys.executable, "-m", *argv], cwd=tmp_path, capture_output=True,
                              text=True, timeout=600)  # fmt: skip
        assert proc.returncode == 0, f"{line}\n{proc.stderr[-3000:]}"
    assert (tmp_path / "outputs" / "train" / "pinch_dexbc").is_dir()
    assert (tmp_path / "datasets" / "pinch" / "meta" / "info.json").is_file()


@pytest.mark.parametrize("line", [c for c in quick_start_commands() if "dexhand emulate" in c])
def test_the_emulator_line_prints_its_port_first(line, tmp_path):
    argv = shlex.split(line)
    argv[argv.index("--calibration-dir") + 1] = str(tmp_path / "cal")
    proc = subprocess.Popen([sys.executable, "-m", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        port = proc.stdout.readline().strip()
        assert port.startswith("/dev/pts/"), port
        assert (tmp_path / "cal" / "emu.json").is_file()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
