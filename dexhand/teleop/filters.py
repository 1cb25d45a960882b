"""Filters on the human hand pose, and tools to measure the lag they add.

Public API (stable):

- ``LowPassFilter(alpha=0.5)`` or ``LowPassFilter(cutoff_hz=5.0)``: the paper's first-order
  exponential low-pass ``y += a * (x - y)``. With ``cutoff_hz`` the gain follows the actual
  frame interval, ``a = dt / (dt + 1 / (2 pi fc))``, so irregular frame times are handled.
- ``OneEuroFilter(min_cutoff=1.0, beta=10.0, d_cutoff=1.0)``: Casiez et al.'s speed-adaptive
  low-pass (little lag on fast moves, strong smoothing when still); ``beta`` is in
  1/m for keypoints in metres.
- ``NoFilter()``: passes input through (same interface).
- Every filter: ``f(x, t=None) -> np.ndarray`` (any array shape, e.g. (21, 3) keypoints; ``t``
  seconds, default: frame count / ``fps``), ``reset()``. Missing data: NaN entries do not
  update the state and come out as the last filtered value (NaN only before any valid input);
  after a gap longer than ``max_gap_s`` the filter restarts from the new measurement rather than
  sliding from a stale pose.
- ``make_filter(spec)``: ``"none"``, ``"lowpass"``, ``"lowpass:alpha=0.3"``,
  ``"lowpass:cutoff_hz=4"``, ``"one_euro:min_cutoff=1,beta=0.1"``, or a dict
  ``{"type": "one_euro", ...}``.
- Lag: ``step_delay(filter, fps)`` frames until a unit step reaches 50 % (and ``rise_frames``,
  10-90 %), ``xcorr_lag(x, y)`` the delay (frames, sub-frame) of ``y`` behind ``x`` by
  cross-correlation, ``measure_lag(filter, fps)`` both on standard test signals.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


class _Filter:
    """Shared state handling: timestamps, NaN holds, gap restarts."""

    def __init__(self, fps: float = 30.0, max_gap_s: float = 0.5) -> None:
        if fps <= 0:
            raise ValueError(f"fps must be > 0, got {fps}")
        self.fps = fps
        self.max_gap_s = max_gap_s
        self.reset()

    def reset(self) -> None:
        self._y: np.ndarray | None = None
        self._t: float | None = None
        self._t_valid: float | None = None
        self._n = 0

    def __call__(self, x: np.ndarray, t: float | None = None) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        t = self._n / self.fps if t is None else float(t)
        self._n += 1
        valid = np.isfinite(x)
        stale = self._t_valid is not None and t - self._t_valid > self.max_gap_s
        if self._y is None or self._y.shape != x.shape or stale:
            if not valid.any():
                return np.full_like(x, np.nan) if self._y is None else self._y.copy()
            self._start(x)
            self._t = self._t_valid = t
            return self._y.copy()
        if valid.any():
            dt = t - self._t if self._t is not None else 1.0 / self.fps
            dt = dt if dt > 0 else 1.0 / self.fps
            self._update(x, valid, dt)
            self._t = self._t_valid = t
        return self._y.copy()

    def _start(self, x: np.ndarray) -> None:
        self._y = x.copy()  # NaN entries become valid on their first finite sample (see _update)
        self._state_finite = bool(np.isfinite(self._y).all())

    def _update(self, x: np.ndarray, valid: np.ndarray, dt: float) -> None:
        raise NotImplementedError

    def _complete(self, valid: np.ndarray) -> bool:
        """All of the input and of the state are finite (the common case)."""
        if not valid.all():
            return False
        if not self._state_finite:
            self._state_finite = bool(np.isfinite(self._y).all())
        return self._state_finite

    def _fill_new(self, x: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Entries never seen before take the measurement directly; returns the others' mask."""
        fresh = valid & ~np.isfinite(self._y)
        self._y[fresh] = x[fresh]
        return valid & ~fresh


class NoFilter(_Filter):
    def _update(self, x: np.ndarray, valid: np.ndarray, dt: float) -> None:
        self._y[valid] = x[valid]


class LowPassFilter(_Filter):
    """First-order exponential smoothing, by fixed ``alpha`` or by ``cutoff_hz``."""

    def __init__(
        self,
        alpha: float | None = None,
        cutoff_hz: float | None = None,
        fps: float = 30.0,
        max_gap_s: float = 0.5,
    ) -> None:
        if alpha is not None and cutoff_hz is not None:
            raise ValueError("give alpha or cutoff_hz, not both")
        if alpha is None and cutoff_hz is None:
            alpha = 0.5
        if alpha is not None and not 0.0 < alpha <= 1.0:
            raise ValueError(f"alpha must be in (0, 1], got {alpha}")
        if cutoff_hz is not None and cutoff_hz <= 0:
            raise ValueError(f"cutoff_hz must be > 0, got {cutoff_hz}")
        self.alpha = alpha
        self.cutoff_hz = cutoff_hz
        super().__init__(fps, max_gap_s)

    def gain(self, dt: float) -> float:
        if self.alpha is not None:
            return self.alpha
        tau = 1.0 / (2.0 * math.pi * self.cutoff_hz)
        return dt / (dt + tau)

    def _update(self, x: np.ndarray, valid: np.ndarray, dt: float) -> None:
        if self._complete(valid):
            self._y += self.gain(dt) * (x - self._y)
            return
        old = self._fill_new(x, valid)
        self._y[old] += self.gain(dt) * (x[old] - self._y[old])


def _smoothing(dt: float, cutoff: np.ndarray | float) -> np.ndarray | float:
    tau = 1.0 / (2.0 * math.pi * cutoff)
    return dt / (dt + tau)


class OneEuroFilter(_Filter):
    """One Euro filter: cutoff = min_cutoff + beta * |filtered speed| (units/s)."""

    def __init__(
        self,
        min_cutoff: float = 1.0,
        beta: float = 10.0,
        d_cutoff: float = 1.0,
        fps: float = 30.0,
        max_gap_s: float = 0.5,
    ) -> None:
        if min_cutoff <= 0 or d_cutoff <= 0 or beta < 0:
            raise ValueError("OneEuroFilter needs min_cutoff > 0, d_cutoff > 0, beta >= 0")
        self.min_cutoff = min_cutoff
        self.beta = beta
        self.d_cutoff = d_cutoff
        super().__init__(fps, max_gap_s)

    def reset(self) -> None:
        super().reset()
        self._dx: np.ndarray | None = None

    def _start(self, x: np.ndarray) -> None:
        super()._start(x)
        self._dx = np.zeros_like(x)

    def _update(self, x: np.ndarray, valid: np.ndarray, dt: float) -> None:
        if self._complete(valid):  # the usual case, without masked indexing
            self._dx += _smoothing(dt, self.d_cutoff) * ((x - self._y) / dt - self._dx)
            cutoff = self.min_cutoff + self.beta * np.abs(self._dx)
            self._y += _smoothing(dt, cutoff) * (x - self._y)
            return
        old = self._fill_new(x, valid)
        dx = (x[old] - self._y[old]) / dt
        self._dx[old] += _smoothing(dt, self.d_cutoff) * (dx - self._dx[old])
        cutoff = self.min_cutoff + self.beta * np.abs(self._dx[old])
        self._y[old] += _smoothing(dt, cutoff) * (x[old] - self._y[old])


FILTERS: dict[str, type[_Filter]] = {
    "none": NoFilter,
    "lowpass": LowPassFilter,
    "one_euro": OneEuroFilter,
}


def make_filter(spec: str | dict[str, Any] | None = "lowpass", **overrides: Any) -> _Filter:
    """Build a filter from ``"name[:key=value,...]"`` or ``{"type": name, ...}``."""
    if spec is None:
        spec = "none"
    if isinstance(spec, dict):
        params = dict(spec)
        name = str(params.pop("type", "lowpass"))
    else:
        name, _, rest = spec.partition(":")
        params = {}
        for item in filter(None, rest.split(",")):
            key, eq, value = item.partition("=")
            if not eq:
                raise ValueError(f"filter option {item!r} in {spec!r} is not key=value")
            params[key.strip()] = float(value)
    name = name.strip().lower().replace("-", "_").replace("oneeuro", "one_euro")
    if name not in FILTERS:
        raise ValueError(f"unknown filter {name!r}; expected one of {sorted(FILTERS)}")
    params.update(overrides)
    try:
        return FILTERS[name](**params)
    except TypeError as err:
        raise ValueError(f"bad options for filter {name!r}: {err}") from None


# -- lag measurement ------------------------------------------------------------------------
def filter_signal(filt: _Filter, x: np.ndarray, fps: float | None = None) -> np.ndarray:
    """Run a fresh copy of the filter's state over ``x`` (T, ...) at ``fps``."""
    filt.reset()
    fps = fps or filt.fps
    return np.array([filt(v, i / fps) for i, v in enumerate(np.asarray(x, dtype=float))])


def step_delay(
    filt: _Filter, fps: float = 30.0, amplitude: float = 0.05, n: int = 120
) -> dict[str, float]:
    """Frames from a step (at frame 0) until the output reaches 50 % and 90 %; 10-90 % rise.

    ``amplitude`` matters for the One Euro filter, whose cutoff depends on speed: 5 cm is a
    brisk fingertip move in metres.
    """
    x = amplitude * np.r_[np.zeros(10), np.ones(n)]
    y = filter_signal(filt, x, fps)[10:] / amplitude

    def first(level: float) -> float:
        above = np.nonzero(y >= level)[0]
        if len(above) == 0:
            return math.inf
        k = int(above[0])
        if k == 0:
            return 0.0
        return float(k - 1 + (level - y[k - 1]) / (y[k] - y[k - 1]))  # sub-frame

    return {
        "delay50_frames": first(0.5),
        "delay90_frames": first(0.9),
        "rise_frames": first(0.9) - first(0.1),
    }


def xcorr_lag(x: np.ndarray, y: np.ndarray, max_lag: int = 30) -> float:
    """Delay (frames, parabolic sub-frame; negative if ``y`` leads) of ``y`` behind ``x``.

    Each lag's correlation is the mean over the overlapping samples (an unnormalised sum would
    favour short lags). NaN samples are ignored; signals are mean-removed (1-D, or flattened
    per frame and summed).
    """
    x = np.asarray(x, dtype=float).reshape(len(x), -1)
    y = np.asarray(y, dtype=float).reshape(len(y), -1)
    ok = np.isfinite(x).all(1) & np.isfinite(y).all(1)
    x = np.where(ok[:, None], x - np.nanmean(x[ok], 0), 0.0)
    y = np.where(ok[:, None], y - np.nanmean(y[ok], 0), 0.0)
    max_lag = min(max_lag, len(x) // 2)
    lags = np.arange(-max_lag, max_lag + 1)  # both signs, so a lag near 0 interpolates too

    def corr(k: int) -> float:
        a, b = (x[: len(x) - k], y[k:]) if k >= 0 else (x[-k:], y[: len(y) + k])
        both = (ok[: len(ok) - k] & ok[k:]) if k >= 0 else (ok[-k:] & ok[: len(ok) + k])
        return float(np.sum(a * b) / max(1, int(np.sum(both))))

    c = np.array([corr(int(k)) for k in lags])
    i = int(np.argmax(c))
    if 0 < i < len(lags) - 1:
        c0, c1, c2 = c[i - 1], c[i], c[i + 1]
        denom = c0 - 2 * c1 + c2
        if denom != 0:
            return float(lags[i] + 0.5 * (c0 - c2) / denom)
    return float(lags[i])


def motion_signal(
    fps: float = 30.0, seconds: float = 10.0, seed: int = 0, noise_m: float = 0.002
) -> np.ndarray:
    """A hand-like motion: band-limited (0.2-2 Hz) sum of sines plus white noise (m)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * fps)) / fps
    freqs = np.array([0.2, 0.45, 0.8, 1.3, 2.0])
    amps = 0.02 / (1 + freqs)
    phase = rng.uniform(0, 2 * np.pi, len(freqs))
    clean = (amps * np.sin(2 * np.pi * freqs * t[:, None] + phase)).sum(1)
    return clean + rng.normal(0, noise_m, len(t)) if noise_m > 0 else clean


def measure_lag(filt: _Filter, fps: float = 30.0) -> dict[str, float]:
    """Step delays, lag and jitter on :func:`motion_signal` (noisy in, compared to clean).

    ``xcorr_lag_*``: delay of the filtered noisy signal behind the clean one;
    ``noise_ratio``: the jitter left on a still hand: output std / input std on the signal's
    white noise alone (1 = unfiltered).
    """
    out = step_delay(filt, fps)
    clean = motion_signal(fps, noise_m=0.0)
    noisy = motion_signal(fps)
    y = filter_signal(filt, noisy, fps)
    lag = xcorr_lag(clean, y)
    out["xcorr_lag_frames"] = lag
    out["xcorr_lag_ms"] = 1000.0 * lag / fps
    out["delay50_ms"] = 1000.0 * out["delay50_frames"] / fps
    noise = noisy - clean
    out["noise_ratio"] = float(np.std(filter_signal(filt, noise, fps)) / np.std(noise))
    return out
