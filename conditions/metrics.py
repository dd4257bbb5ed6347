"""Objective metrics of steering feel on plain arrays (SI units); definitions in docs/model.md.

Every function takes numpy arrays of one record (time, angle, torque ...) and returns floats,
so the same definitions serve the paper's simulations and recorded telemetry. A metric that
cannot be computed from the record (no zero crossing, never settles) is nan, not an exception.
"""

from __future__ import annotations

import math

import numpy as np


def _arrays(*xs: np.ndarray) -> list[np.ndarray]:
    out = [np.asarray(x, dtype=float) for x in xs]
    n = len(out[0])
    if any(len(x) != n for x in out):
        raise ValueError("the arrays of one metric must have the same length")
    return out


def zero_crossing_angles(theta: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angles where tau changes sign, split by the direction theta is moving: (rising, falling).

    The angle is interpolated linearly between the two samples around each sign change.
    """
    theta, tau = _arrays(theta, tau)
    s = np.signbit(tau)
    idx = np.nonzero(s[1:] != s[:-1])[0]
    if idx.size == 0:
        return np.empty(0), np.empty(0)
    t0, t1 = tau[idx], tau[idx + 1]
    frac = np.where(t1 != t0, t0 / (t0 - t1), 0.0)
    angles = theta[idx] + frac * (theta[idx + 1] - theta[idx])
    moving = theta[idx + 1] - theta[idx]
    return angles[moving > 0], angles[moving < 0]


def hysteresis_half_width(theta: np.ndarray, tau: np.ndarray) -> float:
    """Half the angle between the falling and rising branches where the torque is zero [rad].

    (mean zero-torque angle while theta falls - mean while it rises) / 2, as a magnitude; pass
    whole steady cycles. nan when either branch has no zero crossing.
    """
    rising, falling = zero_crossing_angles(theta, tau)
    if rising.size == 0 or falling.size == 0:
        return math.nan
    return abs(float(falling.mean() - rising.mean())) / 2.0


def loop_area(theta: np.ndarray, tau: np.ndarray) -> float:
    """|closed integral of tau d(theta)| over the record [N m rad] (trapezoids): energy per record."""
    theta, tau = _arrays(theta, tau)
    return abs(float(np.sum(0.5 * (tau[1:] + tau[:-1]) * np.diff(theta))))


def rectangularity(theta: np.ndarray, tau: np.ndarray, cycles: int = 1) -> float:
    """Loop area per cycle over the bounding box (angle range x torque range): 1 for a rectangle."""
    theta, tau = _arrays(theta, tau)
    box = float(np.ptp(theta) * np.ptp(tau))
    return loop_area(theta, tau) / cycles / box if box > 0 else math.nan


def tracking_error(reference: np.ndarray, actual: np.ndarray) -> tuple[float, float]:
    """(peak, rms) of reference - actual, in the unit of the inputs."""
    reference, actual = _arrays(reference, actual)
    e = reference - actual
    return float(np.max(np.abs(e))), float(np.sqrt(np.mean(e * e)))


def overshoot(theta: np.ndarray) -> float:
    """After a release from theta[0], the largest excursion past centre on the other side [rad].

    0 when the wheel never crosses centre.
    """
    (theta,) = _arrays(theta)
    side = math.copysign(1.0, theta[0])
    beyond = -side * theta
    return max(0.0, float(beyond.max()))


def return_time(t: np.ndarray, theta: np.ndarray, fraction: float = 0.1) -> float:
    """Time from t[0] until |theta| first falls to `fraction` of |theta[0]| [s]; nan if it never does."""
    t, theta = _arrays(t, theta)
    hit = np.nonzero(np.abs(theta) <= fraction * abs(theta[0]))[0]
    return float(t[hit[0]] - t[0]) if hit.size else math.nan


def settling_time(t: np.ndarray, theta: np.ndarray, band: float, final: float = 0.0) -> float:
    """Time from t[0] after which |theta - final| stays within `band` [s]; nan if it ends outside."""
    t, theta = _arrays(t, theta)
    outside = np.nonzero(np.abs(theta - final) > band)[0]
    if outside.size == 0:
        return 0.0
    last = outside[-1]
    return math.nan if last == len(t) - 1 else float(t[last + 1] - t[0])


def residual_angle(theta: np.ndarray, tail: int = 100) -> float:
    """Mean |theta| over the last `tail` samples [rad]: where a released wheel comes to rest."""
    (theta,) = _arrays(theta)
    return float(np.mean(np.abs(theta[-tail:])))


def peak_abs(x: np.ndarray) -> float:
    """max |x|."""
    (x,) = _arrays(x)
    return float(np.max(np.abs(x)))
