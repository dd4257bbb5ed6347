"""Step 3 of the paper's tuning procedure (section 4.2): the feel gain G_feel that best matches a
reference feel.

With a prescribed handwheel motion the roadwheel, the vehicle and so the measured current do not
depend on the handwheel law, and the current-based law is affine in G_feel (eqs. 6-9). The torque
the hand must apply (the felt torque) is therefore affine in G_feel too, and the least-squares
gain against the reference's felt torque has a closed form: two simulations and one projection.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from conditions.closed_loop import simulate
from conditions.metrics import profile_error
from conditions.errors import ParameterError
from conditions.laws import make_law
from conditions.motions import Sine
from conditions.params import PlantParams
from conditions.walls import WallParams

#: The default fitting motion: +-90 deg at 0.2 Hz, inside the lock range (no wall contact).
DEFAULT_AMPLITUDE = math.radians(90.0)
DEFAULT_FREQUENCY_HZ = 0.2


@dataclass(frozen=True)
class FeelGainFit:
    """The fitted gain and the normalised RMS felt-torque error before and after."""

    g_feel: float
    error_before: float  # at the law's configured G_feel
    error_after: float  # at the fitted G_feel
    reference: str
    motion: str


def fit_feel_gain(
    params: PlantParams,
    law_params: Mapping | None = None,
    *,
    reference: str = "hps",
    walls: WallParams | None = None,
    amplitude: float = DEFAULT_AMPLITUDE,
    frequency_hz: float = DEFAULT_FREQUENCY_HZ,
    cycles: int = 2,
) -> FeelGainFit:
    """The current-based law's G_feel whose felt torque best matches `reference` on a sine motion."""
    if not (amplitude > 0 and frequency_hz > 0 and cycles >= 1):
        raise ParameterError("the fitting motion needs amplitude > 0, frequency_hz > 0 and cycles >= 1")
    base = dict(law_params or {})
    motion = Sine(amplitude, frequency_hz)
    duration = cycles / frequency_hz

    def felt(law_id: str, overrides: Mapping) -> np.ndarray:
        law = make_law(law_id, {**base, **overrides} if law_id == "current_based" else None, walls=walls)
        return simulate(law, params, duration=duration, motion=motion).tau_hand

    target = felt(reference, {})
    at0 = felt("current_based", {"g_feel": 0.0})
    slope = felt("current_based", {"g_feel": 1.0}) - at0
    denom = float(np.dot(slope, slope))
    if denom == 0.0:
        raise ParameterError("the current-based feel does not depend on G_feel on this motion")
    g = max(0.0, float(np.dot(target - at0, slope)) / denom)
    configured = float(base.get("g_feel", 1.0))
    error_before, error_after = profile_error(at0 + configured * slope, target), profile_error(at0 + g * slope, target)
    if math.isnan(error_after):
        raise ParameterError("the reference feel is zero on the fitting motion: nothing to match")
    return FeelGainFit(
        g_feel=g,
        error_before=error_before,
        error_after=error_after,
        reference=reference,
        motion=f"sine +-{math.degrees(amplitude):.0f} deg at {frequency_hz:g} Hz, {cycles} cycles",
    )
