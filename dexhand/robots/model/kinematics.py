"""Batched forward kinematics and analytic Jacobians of the hand, in numpy.

Frames of one chain (all in palm coordinates, metres):

* ``F0`` = palm <- DH base, then the fixed row 1: the frame whose z axis is joint q2's axis;
* ``F_k = F_{k-1} . Rz(offset_k + sign_k q_k) . Tz(d_k) Tx(a_k) Rx(alpha_k)`` for k = 1..4;
* ``F4``'s origin is the fingertip.

Joint k rotates about ``sign_k * z(F_{k-1})`` through ``o(F_{k-1})``, so the position Jacobian
column of a point p carried by ``F_m`` (m >= k) is ``sign_k * z_{k-1} x (p - o_{k-1})``.

:class:`ChainKinematics` and :class:`HandKinematics` work on batches in numpy;
:class:`LeanChain` is the fast path for one configuration in plain floats (the retargeter's
per-evaluation FK, where numpy's per-call overhead would dominate at 4 joints).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dexhand.robots.model.hand_config import ChainSpec, DHRow, HandConfig


def rot_z(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    out = np.eye(4)
    out[:2, :2] = [[c, -s], [s, c]]
    return out


def dh_constant(row: DHRow) -> np.ndarray:
    """The joint-independent part of a DH row: ``Tz(d) Tx(a) Rx(alpha)``."""
    c, s = np.cos(row.alpha), np.sin(row.alpha)
    return np.array(
        [[1.0, 0.0, 0.0, row.a], [0.0, c, -s, 0.0], [0.0, s, c, row.d], [0.0, 0.0, 0.0, 1.0]]
    )


class ChainKinematics:
    """FK and Jacobians of one 4-DoF chain, vectorised over a batch of configurations."""

    def __init__(self, spec: ChainSpec):
        self.spec = spec
        rows = spec.dh
        # Row 1 is fixed (q1 = 0): fold it into the base.
        self.base = spec.base @ rot_z(rows[0].offset) @ dh_constant(rows[0])
        self.offsets = np.array([r.offset for r in rows[1:]])
        self.signs = np.asarray(spec.signs, dtype=float)
        self.consts = np.stack([dh_constant(r) for r in rows[1:]])  # (4, 4, 4)
        self.lower = spec.lower
        self.upper = spec.upper

    def frames(self, q: np.ndarray) -> np.ndarray:
        """Frames F0..F4 for joint angles ``q`` (..., 4) in radians: (..., 5, 4, 4)."""
        q = np.asarray(q, dtype=float)
        batch = q.shape[:-1]
        theta = self.offsets + self.signs * q
        c, s = np.cos(theta), np.sin(theta)
        out = np.empty(batch + (5, 4, 4))
        out[..., 0, :, :] = self.base
        for k in range(4):
            const = self.consts[k]
            # Rz(theta) @ const, expanded: only the first two rows mix.
            m = np.empty(batch + (4, 4))
            ck, sk = c[..., k, None], s[..., k, None]
            m[..., 0, :] = ck * const[0] - sk * const[1]
            m[..., 1, :] = sk * const[0] + ck * const[1]
            m[..., 2, :] = const[2]
            m[..., 3, :] = const[3]
            out[..., k + 1, :, :] = out[..., k, :, :] @ m
        return out

    def tip(self, q: np.ndarray) -> np.ndarray:
        """Fingertip positions (..., 3) in metres."""
        return self.frames(q)[..., 4, :3, 3]

    def tip_fast(self, q: np.ndarray) -> np.ndarray:
        """Fingertip positions for a large batch (N, 4) -> (N, 3), without storing frames.

        Carries only the 3x4 affine part and applies the last link to the tip point, which
        is what the Monte Carlo workspace needs for 10^6 samples.
        """
        q = np.asarray(q, dtype=float)
        theta = self.offsets + self.signs * q
        c, s = np.cos(theta), np.sin(theta)
        acc = np.broadcast_to(self.base[:3, :], q.shape[:-1] + (3, 4)).copy()
        for k in range(3):
            const = self.consts[k]
            ck, sk = c[..., k, None], s[..., k, None]
            m0 = ck * const[0] - sk * const[1]
            m1 = sk * const[0] + ck * const[1]
            # acc @ [m0; m1; const2; const3] on 3x4 affine rows.
            acc = (
                acc[..., :, 0:1] * m0[..., None, :]
                + acc[..., :, 1:2] * m1[..., None, :]
                + acc[..., :, 2:3] * const[2]
                + acc[..., :, 3:4] * const[3]
            )
        const = self.consts[3]
        p_local = const[:3, 3]  # the tip in the frame after joint 4's rotation
        ck, sk = c[..., 3], s[..., 3]
        x = ck * p_local[0] - sk * p_local[1]
        y = sk * p_local[0] + ck * p_local[1]
        return (
            acc[..., :, 0] * x[..., None]
            + acc[..., :, 1] * y[..., None]
            + acc[..., :, 2] * p_local[2]
            + acc[..., :, 3]
        )

    def jacobian(self, q: np.ndarray, frame: int = 4) -> np.ndarray:
        """Position Jacobian (..., 3, 4) of the origin of frame ``frame`` (1..4) w.r.t. q."""
        f = self.frames(q)
        return self.jacobian_from_frames(f, frame)

    def jacobian_from_frames(self, f: np.ndarray, frame: int = 4) -> np.ndarray:
        """Position Jacobian of frame ``frame``'s origin given precomputed frames (..., 5, 4, 4)."""
        p = f[..., frame, :3, 3]
        jac = np.zeros(f.shape[:-3] + (3, 4))
        # All columns at once: z_k x (p - o_k), the cross product written out (np.cross on
        # small arrays costs more than the arithmetic).
        z = f[..., :frame, :3, 2] * self.signs[:frame, None]
        r = p[..., None, :] - f[..., :frame, :3, 3]
        jac[..., 0, :frame] = z[..., 1] * r[..., 2] - z[..., 2] * r[..., 1]
        jac[..., 1, :frame] = z[..., 2] * r[..., 0] - z[..., 0] * r[..., 2]
        jac[..., 2, :frame] = z[..., 0] * r[..., 1] - z[..., 1] * r[..., 0]
        return jac


class LeanChain:
    """FK of one 4-DoF chain for one configuration in plain floats, lengths times ``scale``.

    The constants are :class:`ChainKinematics`'s (frames F0..F4, same conventions); the
    retargeter uses ``scale=1000`` (millimetres) and calls :meth:`fk` on every evaluation of
    its objective, where numpy's per-call overhead would cost more than the arithmetic. With
    the columns ``c0, c1, c2`` of a frame's rotation, one DH row ``Rz(th) Tz(d) Tx(a)
    Rx(alpha)`` gives ``u0 = c c0 + s c1``, ``u1 = c c1 - s c0`` and the next frame
    ``(u0, ca u1 + sa c2, ca c2 - sa u1)`` at ``o + a u0 + d c2``; rows with alpha = 0 or
    +-90 deg (all of this hand's) skip the multiplications by 0 and 1, and the last row only
    moves the tip.
    """

    def __init__(self, chain: ChainKinematics, scale: float = 1.0):
        base = chain.base
        self.r0 = tuple(float(v) for v in base[:3, :3].T.ravel())  # columns c0, c1, c2
        self.o0 = tuple(scale * float(v) for v in base[:3, 3])
        self.joints = []
        for k in range(4):
            const = chain.consts[k]
            ca, sa = float(const[1, 1]), float(const[2, 1])
            a, d = scale * float(const[0, 3]), scale * float(const[2, 3])
            kind = 0 if abs(sa) < 1e-12 and abs(ca - 1) < 1e-12 else 1 if abs(ca) < 1e-12 else 2
            if kind == 1:
                sa = 1.0 if sa > 0 else -1.0
            self.joints.append((float(chain.offsets[k]), float(chain.signs[k]), kind, ca, sa, a, d))

    def fk(self, q: Sequence[float]) -> tuple[list[tuple[float, float, float]], list[tuple]]:
        """Origins of F0..F4 (scaled) and the signed joint axes of q2..q5, in the palm frame."""
        x0, x1, x2, y0, y1, y2, z0, z1, z2 = self.r0
        ox, oy, oz = self.o0
        origins = [(ox, oy, oz)]
        axes = []
        cos, sin = math.cos, math.sin
        joints = self.joints
        for k in range(3):
            off, sg, kind, ca, sa, a, d = joints[k]
            th = off + sg * q[k]
            c, s = cos(th), sin(th)
            axes.append((z0, z1, z2) if sg > 0 else (-z0, -z1, -z2))
            u0, u1, u2 = c * x0 + s * y0, c * x1 + s * y1, c * x2 + s * y2
            v0, v1, v2 = c * y0 - s * x0, c * y1 - s * x1, c * y2 - s * x2
            ox, oy, oz = ox + a * u0 + d * z0, oy + a * u1 + d * z1, oz + a * u2 + d * z2
            origins.append((ox, oy, oz))
            x0, x1, x2 = u0, u1, u2
            if kind == 0:
                y0, y1, y2 = v0, v1, v2
            elif kind == 1:
                y0, y1, y2, z0, z1, z2 = sa * z0, sa * z1, sa * z2, -sa * v0, -sa * v1, -sa * v2
            else:
                y0, y1, y2, z0, z1, z2 = (
                    ca * v0 + sa * z0,
                    ca * v1 + sa * z1,
                    ca * v2 + sa * z2,
                    ca * z0 - sa * v0,
                    ca * z1 - sa * v1,
                    ca * z2 - sa * v2,
                )
        off, sg, _, _, _, a, d = joints[3]  # the last joint: only the tip's origin is needed
        th = off + sg * q[3]
        c, s = cos(th), sin(th)
        axes.append((z0, z1, z2) if sg > 0 else (-z0, -z1, -z2))
        origins.append(
            (
                ox + a * (c * x0 + s * y0) + d * z0,
                oy + a * (c * x1 + s * y1) + d * z1,
                oz + a * (c * x2 + s * y2) + d * z2,
            )
        )
        return origins, axes


class HandKinematics:
    """FK of the whole hand; joint vectors are (..., 16) in servo-ID order, radians."""

    def __init__(self, config: HandConfig):
        self.config = config
        self.chains = [ChainKinematics(c) for c in config.chains]
        self.names = [c.name for c in config.chains]
        self.lower = config.lower
        self.upper = config.upper
        # All chains stacked on one axis, so fingertips() is one vectorised pass, not four.
        self._base = np.stack([c.base[:3, :] for c in self.chains])  # (C, 3, 4)
        self._offsets = np.stack([c.offsets for c in self.chains])  # (C, 4)
        self._signs = np.stack([c.signs for c in self.chains])  # (C, 4)
        self._consts = np.stack([c.consts for c in self.chains])  # (C, 4, 4, 4)

    def split(self, q: np.ndarray) -> list[np.ndarray]:
        q = np.asarray(q, dtype=float)
        if q.shape[-1] != 4 * len(self.chains):
            raise ValueError(f"expected {4 * len(self.chains)} joint values, got {q.shape[-1]}")
        return [q[..., 4 * i : 4 * i + 4] for i in range(len(self.chains))]

    def frames(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Frames F0..F4 of every chain: name -> (..., 5, 4, 4)."""
        parts = zip(self.names, self.chains, self.split(q), strict=True)
        return {n: c.frames(qc) for n, c, qc in parts}

    def thumb_gaps(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Thumb-tip-to-fingertip distances (m) of every non-thumb chain; q (..., 16) rad."""
        tips = self.fingertips(q)
        thumb = tips[..., self.names.index("thumb"), :]
        return {
            n: np.linalg.norm(tips[..., i, :] - thumb, axis=-1)
            for i, n in enumerate(self.names)
            if n != "thumb"
        }

    def fingertips(self, q: np.ndarray) -> np.ndarray:
        """Fingertip positions (..., n_chains, 3) in palm coordinates, metres."""
        q = np.asarray(q, dtype=float)
        n = len(self.chains)
        if q.shape[-1] != 4 * n:
            raise ValueError(f"expected {4 * n} joint values, got {q.shape[-1]}")
        theta = self._offsets + self._signs * q.reshape(q.shape[:-1] + (n, 4))
        c, s = np.cos(theta), np.sin(theta)  # (..., C, 4)
        acc = self._base  # (..., C, 3, 4): the 3x4 affine part of the running product
        for k in range(3):
            const = self._consts[:, k]  # (C, 4, 4)
            ck, sk = c[..., k, None], s[..., k, None]
            m0 = ck * const[:, 0] - sk * const[:, 1]  # rows 0 and 1 of Rz(theta) @ const
            m1 = sk * const[:, 0] + ck * const[:, 1]
            acc = (
                acc[..., :, 0:1] * m0[..., None, :]
                + acc[..., :, 1:2] * m1[..., None, :]
                + acc[..., :, 2:3] * const[:, None, 2]
                + acc[..., :, 3:4] * const[:, None, 3]
            )
        tip = self._consts[:, 3, :3, 3]  # (C, 3): the tip after joint 4's rotation
        ck, sk = c[..., 3], s[..., 3]
        x = ck * tip[:, 0] - sk * tip[:, 1]
        y = sk * tip[:, 0] + ck * tip[:, 1]
        return (
            acc[..., :, 0] * x[..., None]
            + acc[..., :, 1] * y[..., None]
            + acc[..., :, 2] * tip[:, None, 2]
            + acc[..., :, 3]
        )
