"""Forward-kinematics throughput and the wall time of the kinematic analysis."""

from __future__ import annotations

import time

import numpy as np

from dexhand.robots.analysis.workspace import WorkspaceParams, analyze
from dexhand.robots.model.hand_config import load_hand_config
from dexhand.robots.model.kinematics import HandKinematics


def _rate(fn, batch: int, min_time: float = 0.3) -> float:
    """Configurations per second of ``fn`` over repeated calls lasting at least ``min_time``."""
    fn()  # warm-up
    calls, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < min_time:
        fn()
        calls += 1
    return calls * batch / elapsed


def run() -> dict:
    config = load_hand_config()
    hand = HandKinematics(config)
    rng = np.random.default_rng(0)
    result: dict = {"fk_all16_configs_per_s": {}, "fk_us_per_call": {}, "jacobian_us_per_call": {}}
    for batch in (1, 16, 1_000_000):
        q = (
            rng.uniform(config.lower, config.upper, size=(batch, 16))
            if batch > 1
            else (rng.uniform(config.lower, config.upper))
        )
        rate = _rate(lambda q=q: hand.fingertips(q), batch)
        result["fk_all16_configs_per_s"][str(batch)] = round(rate, 1)
        result["fk_us_per_call"][str(batch)] = round(batch / rate * 1e6, 2)
    finger = hand.chains[0]
    q1 = rng.uniform(finger.lower, finger.upper)
    rate = _rate(lambda: finger.jacobian(q1), 1)
    result["jacobian_us_per_call"]["finger_single"] = round(1e6 / rate, 2)
    qm = rng.uniform(finger.lower, finger.upper, size=(1_000_000, 4))
    rate = _rate(lambda: finger.tip_fast(qm), 1_000_000)
    result["finger_tip_fast_configs_per_s_1e6"] = round(rate, 1)
    start = time.perf_counter()
    analyze(config, WorkspaceParams(samples=1_000_000, seed=0))
    result["analysis_wall_s_1e6_samples"] = round(time.perf_counter() - start, 2)
    return result
