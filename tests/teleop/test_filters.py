"""Filters on the human pose: exact step responses, lag measurement, missing data, parsing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dexhand.teleop.filters import (
    LowPassFilter,
    NoFilter,
    OneEuroFilter,
    filter_signal,
    make_filter,
    measure_lag,
    motion_signal,
    step_delay,
    xcorr_lag,
)


def test_lowpass_alpha_step_response_is_geometric():
    f = LowPassFilter(alpha=0.3)
    y = filter_signal(f, np.r_[0.0, np.ones(10)])
    k = np.arange(1, 11)
    np.testing.assert_allclose(y[1:], 1.0 - 0.7**k, rtol=1e-12)
    # Frames counted from the step's frame (output 0.3 there, 0.51 one frame later): the 50 %
    # crossing, linearly interpolated, is (0.5 - 0.3) / 0.21 frames; NoFilter has none.
    d = step_delay(LowPassFilter(alpha=0.3), amplitude=1.0)
    assert d["delay50_frames"] == pytest.approx(0.2 / 0.21)
    assert d["delay90_frames"] == pytest.approx(5 + (0.9 - (1 - 0.7**6)) / (0.7**6 * 0.3))
    assert step_delay(NoFilter())["delay50_frames"] == 0.0


def test_lowpass_cutoff_gain_follows_frame_interval():
    f = LowPassFilter(cutoff_hz=5.0)
    tau = 1.0 / (2 * math.pi * 5.0)
    assert f.gain(1 / 30) == pytest.approx((1 / 30) / (1 / 30 + tau))
    assert f.gain(1 / 10) > f.gain(1 / 30)  # a longer gap moves further toward the input
    # irregular timestamps: the state after a 0.1 s gap equals one step of the 0.1 s gain
    f(np.zeros(3), 0.0)
    y = f(np.ones(3), 0.1)
    np.testing.assert_allclose(y, f.gain(0.1))


def test_one_euro_adapts_to_speed():
    # A fast 5 cm step passes with less delay than a slow 5 mm one (speed-raised cutoff) ...
    fast = step_delay(OneEuroFilter(min_cutoff=1.0, beta=10.0), amplitude=0.05)
    slow = step_delay(OneEuroFilter(min_cutoff=1.0, beta=10.0), amplitude=0.005)
    assert fast["delay50_frames"] < 0.6 * slow["delay50_frames"]
    # ... and beta = 0 is a plain low-pass at min_cutoff: the amplitude does not matter.
    a = step_delay(OneEuroFilter(min_cutoff=1.0, beta=0.0), amplitude=0.05)
    b = step_delay(OneEuroFilter(min_cutoff=1.0, beta=0.0), amplitude=0.005)
    assert a["delay50_frames"] == pytest.approx(b["delay50_frames"], rel=1e-9)
    lp = step_delay(LowPassFilter(cutoff_hz=1.0), amplitude=0.05)
    assert a["delay50_frames"] == pytest.approx(lp["delay50_frames"], rel=1e-9)


def test_xcorr_lag_recovers_a_known_delay():
    x = motion_signal(seconds=8.0, seed=3)
    for shift in (0, 2, 5):
        y = np.r_[np.full(shift, x[0]), x[: len(x) - shift]]
        assert xcorr_lag(x, y) == pytest.approx(shift, abs=0.15)
    assert xcorr_lag(x[:-2], x[2:]) == pytest.approx(-2.0, abs=0.15)  # y leads x
    half = 0.5 * (x[1:] + x[:-1])  # a half-frame delay is resolved below one frame
    assert xcorr_lag(x[1:], half) == pytest.approx(0.5, abs=0.15)


def test_measure_lag_orders_filters_and_removes_noise():
    none = measure_lag(NoFilter())
    light = measure_lag(LowPassFilter(alpha=0.6))
    heavy = measure_lag(LowPassFilter(alpha=0.2))
    assert none["xcorr_lag_frames"] == pytest.approx(0.0, abs=0.05)
    assert none["noise_ratio"] == pytest.approx(1.0)
    assert 0.3 < light["xcorr_lag_frames"] < heavy["xcorr_lag_frames"] < 6.0
    assert heavy["noise_ratio"] < light["noise_ratio"] < 0.9
    euro = measure_lag(make_filter("one_euro:min_cutoff=2,beta=8"))
    assert euro["noise_ratio"] < 0.9 and euro["xcorr_lag_ms"] < 100.0


def test_missing_data_holds_and_restarts_after_a_gap():
    f = LowPassFilter(alpha=0.5, max_gap_s=0.2)
    assert np.isnan(f(np.full(2, np.nan), 0.0)).all()  # nothing seen yet
    np.testing.assert_allclose(f(np.zeros(2), 0.03), 0.0)
    np.testing.assert_allclose(f(np.ones(2), 0.06), 0.5)
    np.testing.assert_allclose(f(np.full(2, np.nan), 0.1), 0.5)  # lost: hold
    np.testing.assert_allclose(f(np.array([1.0, np.nan]), 0.13), [0.75, 0.5])  # partial
    # after more than max_gap_s without data the filter starts from the measurement
    np.testing.assert_allclose(f(np.full(2, 4.0), 0.5), 4.0)


def test_keypoint_arrays_keep_their_shape():
    kp = np.random.default_rng(0).normal(size=(21, 3))
    for spec in ("none", "lowpass", "lowpass:cutoff_hz=4", "one_euro"):
        f = make_filter(spec)
        assert f(kp, 0.0).shape == (21, 3)
        np.testing.assert_allclose(f(kp, 0.0), kp) if spec == "none" else None


def test_make_filter_parses_and_rejects():
    f = make_filter("one_euro:min_cutoff=1.5,beta=0.2,d_cutoff=2")
    assert isinstance(f, OneEuroFilter)
    assert (f.min_cutoff, f.beta, f.d_cutoff) == (1.5, 0.2, 2.0)
    assert make_filter({"type": "lowpass", "alpha": 0.4}).alpha == 0.4
    assert isinstance(make_filter(None), NoFilter)
    with pytest.raises(ValueError, match="unknown filter 'kalman'"):
        make_filter("kalman")
    with pytest.raises(ValueError, match="not key=value"):
        make_filter("lowpass:0.3")
    with pytest.raises(ValueError, match="bad options for filter 'lowpass'"):
        make_filter("lowpass:beta=1")
    with pytest.raises(ValueError, match="alpha must be in"):
        LowPassFilter(alpha=1.5)
    with pytest.raises(ValueError, match="alpha or cutoff_hz, not both"):
        LowPassFilter(alpha=0.5, cutoff_hz=3.0)
