"""What the person at the camera sees while teleoperating: one rerun view per loop frame.

Entities (timeline ``frame``, one entry per frame of the teleoperator):

- ``camera/image`` and ``camera/landmarks``: the camera frame and the 21 tracked landmarks
  drawn on it, with the hand's bones (camera sources; nothing for keypoint files);
- ``pinch/<finger>``: the pinch activation of index, middle and ring (0-1);
- ``palm/targets`` and ``palm/robot_tips``: in the robot's palm frame (mm), the human
  fingertips scaled by ``alpha`` (what the retargeter aims at) beside the robot's fingertips
  (what it reached), and ``palm/robot``: the robot's chains by forward kinematics;
- ``timing/<stage>``: the loop's stage times (capture, tracking, filter, retarget, total, ms).

``dexhand teleop --display`` spawns the rerun viewer; ``--display-save FILE.rrd`` writes the
same to a file for later (``rerun FILE.rrd``). The view costs one FK and a few log calls per
frame; the camera image is the largest part.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dexhand.teleop.keypoints import DIGIT_KEYPOINTS, TIPS, WRIST
from dexhand.teleop.palm_frame import to_palm

ROBOT_CHAINS = ("index", "middle", "ring", "thumb")
STAGES = ("capture", "tracking", "filter", "retarget", "total")
# The hand's bones as index pairs, for drawing the landmarks on the image.
BONES = [(WRIST, ids[0]) for ids in DIGIT_KEYPOINTS.values()] + [
    (a, b) for ids in DIGIT_KEYPOINTS.values() for a, b in zip(ids, ids[1:], strict=False)
]


class OperatorView:
    """Logs the teleoperator's frame to a rerun recording (spawned viewer and/or file)."""

    def __init__(self, spawn: bool = False, save: str | Path | None = None) -> None:
        import rerun as rr

        if not spawn and save is None:
            raise ValueError("OperatorView: give spawn=True or a save path (or both)")
        self.rr = rr
        self.rec = rr.RecordingStream("dexhand_teleop")
        if spawn:
            self.rec.spawn(connect=False)  # the viewer, reached through the sink below
        sinks = [rr.GrpcSink()] if spawn else []
        if save is not None:
            Path(save).parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(save)))
        self.rec.set_sinks(*sinks)  # the viewer and the file get every frame alike
        self.frame = 0

    def log(self, teleop: Any, timings: dict[str, float]) -> None:
        """One frame of a :class:`~dexhand.teleop.gesture_teleop.DexHandGesture`."""
        rr, rec = self.rr, self.rec
        rec.set_time("frame", sequence=self.frame)
        self.frame += 1
        pose = teleop.last_pose
        if pose is not None and pose.image is not None:
            rec.log("camera/image", rr.Image(pose.image))
            pts = pose.image_points if pose.image_points is not None else np.full((21, 2), np.nan)
            rec.log("camera/landmarks", rr.LineStrips2D([pts[[a, b]] for a, b in BONES]))
        rt = teleop.retargeter
        for finger, a in (rt.info.activations or {}).items():
            rec.log(f"pinch/{finger}", rr.Scalars(float(a)))
        chains = rt.robot_points(np.radians(teleop.output))
        rec.log("palm/robot", rr.LineStrips3D([chains[c] for c in ROBOT_CHAINS]))
        rec.log("palm/robot_tips", rr.Points3D([chains[c][-1] for c in ROBOT_CHAINS], radii=4.0))
        if np.isfinite(teleop.keypoints).all():
            palm = to_palm(np.asarray(teleop.keypoints, float), teleop.config.hand)
            targets = rt.info.alpha * 1000.0 * palm[[TIPS[c] for c in ROBOT_CHAINS]]
            rec.log("palm/targets", rr.Points3D(targets, radii=4.0, colors=(255, 140, 0)))
        for stage in STAGES:
            if stage in timings:
                rec.log(f"timing/{stage}", rr.Scalars(float(timings[stage])))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
