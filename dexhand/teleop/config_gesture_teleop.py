"""Configuration of the gesture teleoperator (``--teleop.type=dexhand_gesture``).

Kept apart from :mod:`dexhand.teleop.gesture_teleop` (the device) following LeRobot's own
``config_<name>.py`` / ``<name>.py`` layout: LeRobot's factory for plugin devices finds the
``DexHandGesture`` class by replacing ``config_`` in this module's name.
"""

from dataclasses import dataclass, field

from lerobot.teleoperators import TeleoperatorConfig

from dexhand.teleop.hand_pose import check_hand

SOURCES_HELP = (
    "synthetic[:SEED] | operator[:SEED] | webcam[:INDEX] | realsense[:SERIAL] | video:PATH | "
    "keypoints:PATH"
)


@TeleoperatorConfig.register_subclass("dexhand_gesture")
@dataclass(kw_only=True)
class DexHandGestureConfig(TeleoperatorConfig):
    """Camera (or synthetic) human hand -> filter -> retargeter -> ``<joint>.pos`` degrees."""

    # Hand-pose source: synthetic[:SEED], webcam[:INDEX], realsense[:SERIAL], video:PATH,
    # keypoints:PATH.npy, operator[:SEED] (a synthetic person doing dexhand_sim's object task:
    # --robot.task=grasp_hold|pinch_object; dexhand.people.scene_operator).
    source: str = "synthetic"
    # The human hand that is tracked; a left hand drives the (right) robot hand as its mirror.
    hand: str = "right"
    # Camera frames are a mirrored (selfie) preview. Ordinary webcams, RealSense and video
    # files are not mirrored.
    mirrored: bool = False
    # MediaPipe hands model: 0 (faster) or 1 (more accurate).
    model_complexity: int = 1
    # Run capture + MediaPipe in a background thread (camera and video sources), overlapping
    # the tracking of the next frame with the retargeting and robot I/O of this one.
    threaded: bool = True
    # Pace file and synthetic sources at their own frame rate (like a live camera); False: one
    # frame per get_action call.
    realtime: bool = False
    # Restart file sources at their end instead of treating the end as lost tracking.
    loop: bool = False
    # Raise SourceEnded from get_action when a finite source ends (``dexhand teleop`` uses it).
    stop_at_end: bool = False
    # Synthetic and operator sources: seed and the probability that a frame is reported lost.
    seed: int = 0
    dropout: float = 0.0
    # Filter on the human keypoints (in the palm frame): none, lowpass[:alpha=A|cutoff_hz=F],
    # one_euro[:min_cutoff=F,beta=B,d_cutoff=F] (see dexhand.teleop.filters). The default was
    # chosen on the shared video's keypoints (benchmarks/bench_tracking.py): about half the
    # jitter of a still hand for 24 ms of lag.
    filter: str = "one_euro:min_cutoff=2,beta=40"
    # Retargeting settings: a YAML file (default: the packaged preset) and overrides: alpha
    # (human -> robot scale; None: from the hand sizes), beta (smoothness weight) and any other
    # RetargetConfig field in retarget_options (e.g. {max_time_ms: 50}).
    retarget_config: str | None = None
    alpha: float | None = None
    beta: float | None = None
    retarget_options: dict[str, bool | int | float | str] = field(default_factory=dict)
    # Lost tracking: hold the last pose for hold_s, then ease to rest_pose over ease_s; when the
    # hand comes back, blend into the tracked pose over reacquire_s (seconds of source time).
    hold_s: float = 0.5
    ease_s: float = 1.0
    reacquire_s: float = 0.2
    # Rest pose, degrees in servo-ID order (16 values); None: all zeros (open hand), clipped.
    rest_pose: list[float] | None = None
    # Hand description (default: the packaged configs/hand/dexhand.yaml) and convention.
    hand_config: str | None = None
    convention: str | None = None
    # Number of recent frames kept for latency statistics.
    stats_window: int = 1000
    # Extra options for the source (e.g. {"width": 640, "fps": 30} for a webcam).
    source_options: dict[str, bool | int | float | str] = field(default_factory=dict)
    # The operator's view in rerun (teleop/operator_view.py): spawn the viewer, and/or save
    # the same to this .rrd file.
    display: bool = False
    display_save: str | None = None

    def __post_init__(self) -> None:
        check_hand(self.hand, "teleop.hand")
        if self.model_complexity not in (0, 1):
            raise ValueError(f"teleop.model_complexity must be 0 or 1, got {self.model_complexity}")
        for name in ("hold_s", "ease_s", "reacquire_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"teleop.{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"teleop.dropout must be in [0, 1), got {self.dropout}")
        if self.stats_window < 1:
            raise ValueError(f"teleop.stats_window must be >= 1, got {self.stats_window}")
        if not str(self.source).strip():
            raise ValueError(f"teleop.source is empty; expected {SOURCES_HELP}")
