"""Action codecs derived from a family's :class:`~ocon_env.mechanisms.ShapeSpace`, not written per family.

:class:`ShapeCodec` maps an action u in [-1, 1]^A to a shape x (k,) of any family: an angle entry is a
(sin, cos) pair of channels decoded by atan2 into [0, 2 pi) (so a Gaussian policy meets no seam at
the period), a length entry one channel, log-uniform over its bounds where the lower bound is positive
(a range spanning decades is explored evenly) and linear where it starts at 0 (Bennett's a12 in (0, 1)).
Goldberg's three angles give ``Box(-1, 1, (6,))``.

:class:`PlacedCodec` adds what path synthesis proposes besides the shape (GoldbergPath-v0): a point
fixed on the traced link, and in the world frame a scale, a rotation (Gram-Schmidt of two columns) and
a translation, in BennettPath-v0's channel layout and ranges. Its flat design is
``[shape (k), log s, q (3), rotation vector (3), t (3)]``, Bennett's 12-number layout for k = 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from . import path as P
from .mechanisms import Mechanism, get
from .path_env import OFFSET_MAX, POINT_MAX, SCALE_MAX, SCALE_MIN, _gram_schmidt

_TWO_PI = 2.0 * math.pi
__all__ = ["PlacedCodec", "ShapeCodec"]


@dataclass(frozen=True)
class ShapeCodec:
    """Actions (..., A) in [-1, 1] <-> shapes (..., k) of one family (module docstring: the rule).

    Attributes:
        mechanism: the family (a :class:`Mechanism` or its registered name).
    """

    mechanism: Mechanism | str

    def __post_init__(self):
        object.__setattr__(self, "mechanism", get(self.mechanism))

    @cached_property
    def _kinds(self) -> tuple[str, ...]:
        """ "angle", "log" or "linear" per shape entry."""
        s = self.mechanism.shape_space
        kinds = []
        for lo, hi, ang in zip(s.low, s.high, s.is_angle, strict=True):
            if not ang and not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
                raise ValueError(
                    f"{self.mechanism.name}: a length entry needs finite bounds low < high, got {lo}, {hi}"
                )
            kinds.append("angle" if ang else ("log" if lo > 0.0 else "linear"))
        return tuple(kinds)

    @property
    def size(self) -> int:
        """Action channels A: two per angle, one per length."""
        return sum(2 if k == "angle" else 1 for k in self._kinds)

    @property
    def shape_size(self) -> int:
        return len(self._kinds)

    def rows(self) -> list[tuple[str, str]]:
        """(channels, meaning) per shape entry, for documentation tables."""
        s, out, c = self.mechanism.shape_space, [], 0
        for name, lo, hi, kind in zip(s.names, s.low, s.high, self._kinds, strict=True):
            if kind == "angle":
                out.append((f"{c}, {c + 1}", f"{name} = atan2(u{c}, u{c + 1}) mod 2 pi"))
                c += 2
            else:
                how = "log-uniform" if kind == "log" else "linear"
                out.append((f"{c}", f"{name} in [{lo:g}, {hi:g}], {how}"))
                c += 1
        return out

    @cached_property
    def _plan(self) -> tuple:
        """Index arrays and bounds of :meth:`decode`, one vectorized operation per kind of entry."""
        s, kinds = self.mechanism.shape_space, self._kinds
        channel = np.cumsum([0] + [2 if k == "angle" else 1 for k in kinds])[:-1]
        ang = np.array([j for j, k in enumerate(kinds) if k == "angle"], dtype=np.intp)
        log = np.array([j for j, k in enumerate(kinds) if k == "log"], dtype=np.intp)
        lin = np.array([j for j, k in enumerate(kinds) if k == "linear"], dtype=np.intp)
        lo, hi = np.array(s.low, dtype=np.float64), np.array(s.high, dtype=np.float64)
        with np.errstate(divide="ignore"):  # log(0) of the linear entries, never used
            log_lo, log_span = np.log(lo[log]), np.log(hi[log] / lo[log])
        return ang, channel[ang], log, channel[log], log_lo, log_span, lin, channel[lin], lo[lin], hi[lin] - lo[lin]

    def decode(self, action) -> np.ndarray:
        """Action(s) (..., A) -> shapes (..., k), float64; no validation (see :func:`ocon_env.action_codec.check_action`).
        u_sin = u_cos = 0 decodes to the angle 0."""
        u = np.asarray(action, dtype=np.float64)
        ang, c_ang, log, c_log, log_lo, log_span, lin, c_lin, lin_lo, lin_span = self._plan
        out = np.empty(u.shape[:-1] + (len(self._kinds),))
        if len(ang):
            a = np.mod(np.arctan2(u[..., c_ang], u[..., c_ang + 1]), _TWO_PI)
            out[..., ang] = np.where(a >= _TWO_PI, 0.0, a)  # mod can round up to 2 pi itself
        if len(log):
            out[..., log] = np.exp(log_lo + 0.5 * (u[..., c_log] + 1.0) * log_span)
        if len(lin):
            out[..., lin] = lin_lo + 0.5 * (u[..., c_lin] + 1.0) * lin_span
        return out

    def encode(self, x, dtype=np.float32) -> np.ndarray:
        """Shapes (..., k) -> actions (..., A), the inverse of :meth:`decode` to round-off of ``dtype`` (a
        length outside its bounds is clipped into them; angles come back mod 2 pi).

        Raises:
            ValueError: a NaN or Inf entry, or the wrong last dimension.
        """
        x = self.mechanism.check_shape(x)
        s = self.mechanism.shape_space
        out = []
        for j, (lo, hi, kind) in enumerate(zip(s.low, s.high, self._kinds, strict=True)):
            v = x[..., j]
            if kind == "angle":
                out += [np.sin(v), np.cos(v)]
            elif kind == "log":
                out.append(2.0 * (np.log(np.clip(v, lo, hi)) - math.log(lo)) / math.log(hi / lo) - 1.0)
            else:
                out.append(2.0 * (np.clip(v, lo, hi) - lo) / (hi - lo) - 1.0)
        return np.clip(np.stack(out, axis=-1), -1.0, 1.0).astype(dtype)


_LOG_SCALE = (math.log(SCALE_MIN), math.log(SCALE_MAX / SCALE_MIN))


@dataclass(frozen=True)
class PlacedCodec:
    """Actions in [-1, 1]^A <-> flat placed designs ``[shape (k), log s, q (3), r (3), t (3)]``.

    Channels: the shape's (:class:`ShapeCodec`, A_s of them), then q = 3 u (3), and in the world frame
    s = exp(ln 1e-2 + (u + 1) / 2 ln 1e4) (1), the rotation by Gram-Schmidt of two columns (6) and
    t = 4 s u (3): BennettPath-v0's ranges. ``frame="base"``: shape and q only (log s, r, t decode to 0).

    Attributes:
        mechanism: the family.
        frame: "world" or "base".
    """

    mechanism: Mechanism | str
    frame: str = "world"

    def __post_init__(self):
        object.__setattr__(self, "mechanism", get(self.mechanism))
        if self.frame not in P.FRAMES:
            raise ValueError(f"frame must be one of {P.FRAMES}, got {self.frame!r}")

    @cached_property
    def shape(self) -> ShapeCodec:
        return ShapeCodec(self.mechanism)

    @property
    def size(self) -> int:
        return self.shape.size + (3 if self.frame == "base" else 13)

    @property
    def design_size(self) -> int:
        return self.shape.shape_size + 10

    def decode(self, action) -> np.ndarray:
        """Action(s) (..., A) -> flat designs (..., k + 10); degenerate rotation columns decode to the
        identity's (no NaN)."""
        u = np.asarray(action, dtype=np.float64)
        a, k = self.shape.size, self.shape.shape_size
        x = np.zeros(u.shape[:-1] + (k + 10,))
        x[..., :k] = self.shape.decode(u[..., :a])
        x[..., k + 1 : k + 4] = POINT_MAX * u[..., a : a + 3]
        if self.frame == "world":
            log_s = _LOG_SCALE[0] + 0.5 * (u[..., a + 3] + 1.0) * _LOG_SCALE[1]
            x[..., k] = log_s
            x[..., k + 4 : k + 7] = P.rotation_vector(_gram_schmidt(u[..., a + 4 : a + 7], u[..., a + 7 : a + 10]))
            x[..., k + 7 :] = OFFSET_MAX * np.exp(log_s)[..., None] * u[..., a + 10 : a + 13]
        return x

    def encode(self, x, dtype=np.float32) -> np.ndarray:
        """Flat designs (..., k + 10) -> actions (..., A), the inverse of :meth:`decode` inside the box
        (outside, each channel is clipped into [-1, 1])."""
        x = np.asarray(x, dtype=np.float64)
        k = self.shape.shape_size
        if x.shape[-1:] != (k + 10,) or not np.all(np.isfinite(x)):
            raise ValueError(f"encode needs finite designs of shape (..., {k + 10}), got {x.shape}")
        parts = [self.shape.encode(x[..., :k], dtype=np.float64), x[..., k + 1 : k + 4] / POINT_MAX]
        if self.frame == "world":
            rot = P.rotation_matrix(x[..., k + 4 : k + 7])
            parts += [
                2.0 * (x[..., k : k + 1] - _LOG_SCALE[0]) / _LOG_SCALE[1] - 1.0,
                rot[..., :, 0],
                rot[..., :, 1],
                x[..., k + 7 :] / (OFFSET_MAX * np.exp(x[..., k : k + 1])),
            ]
        return np.clip(np.concatenate(parts, -1), -1.0, 1.0).astype(dtype)
