"""The display's settings: the [display] table of study.toml, validated (docs/configuration.md)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from conditions.errors import ParameterError
from conditions.fields import refuse_unknown

#: The trial types whose angle-to-screen scale is configurable (protocol.trials.TRIAL_TYPES).
SCALED_TYPES = ("familiarisation", "return", "lock", "sweep")
#: The default half-width of the screen in degrees per trial type: the sweeps' 30 deg amplitude
#: uses 75 % of the half-width, the returns reach 90 deg and the locks 120 deg with a margin.
DEFAULT_FULL_SCALE = {"familiarisation": 100.0, "return": 100.0, "lock": 135.0, "sweep": 40.0}
CUES = ("start", "let_go", "end")
DEFAULT_TONES = {"start": 880.0, "let_go": 660.0, "end": 440.0}


@dataclass(frozen=True)
class DisplaySettings:
    """What the participant's page does: push rate, angle-to-screen scale, audio cues."""

    rate_hz: float = 60.0  # state pushes per second to each connected page
    full_scale_deg: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_FULL_SCALE))
    audio: bool = True  # Web Audio tones at the cues
    volume: float = 0.4  # 0..1, the tones' gain
    tone_s: float = 0.25  # each tone's length [s]
    tones_hz: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_TONES))
    show_wheel: bool = True  # the wheel's own angle as a cursor (off: the target only)

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any] | None) -> DisplaySettings:
        """Build from a [display] table: defaults for absent keys, one sentence naming any bad one."""
        if mapping is None:
            return cls()
        if not isinstance(mapping, Mapping):
            raise ParameterError(f"display must be a table, got {type(mapping).__name__}")
        refuse_unknown(mapping, [f.name for f in fields(cls)], "display", "a display setting")
        m = dict(mapping)
        return cls(
            rate_hz=_number(m, "rate_hz", 60.0, 1.0, 240.0),
            full_scale_deg=_table(m, "full_scale_deg", DEFAULT_FULL_SCALE, 1.0, 360.0),
            audio=_boolean(m, "audio", True),
            volume=_number(m, "volume", 0.4, 0.0, 1.0),
            tone_s=_number(m, "tone_s", 0.25, 0.02, 2.0),
            tones_hz=_table(m, "tones_hz", DEFAULT_TONES, 50.0, 5000.0),
            show_wheel=_boolean(m, "show_wheel", True),
        )

    def to_mapping(self) -> dict[str, Any]:
        """Plain data (the configuration snapshot, and what the page is sent)."""
        return asdict(self)

    def scale_deg(self, trial_type: str) -> float:
        """The angle drawn at the screen's edge for a trial type [deg]."""
        return self.full_scale_deg.get(trial_type, DEFAULT_FULL_SCALE["return"])


def _number(m: Mapping, key: str, default: float, lo: float, hi: float) -> float:
    return _checked(f"display.{key}", m.get(key, default), lo, hi)


def _boolean(m: Mapping, key: str, default: bool) -> bool:
    value = m.get(key, default)
    if not isinstance(value, bool):
        raise ParameterError(f"display.{key} must be true or false, got {value!r}")
    return value


def _table(m: Mapping, key: str, defaults: Mapping[str, float], lo: float, hi: float) -> dict[str, float]:
    value = m.get(key, {})
    if not isinstance(value, Mapping):
        raise ParameterError(f"display.{key} must be a table ({', '.join(defaults)}), got {value!r}")
    refuse_unknown(value, defaults, f"display.{key}", "known")
    merged = {**defaults, **value}
    return {k: _checked(f"display.{key}.{k}", merged[k], lo, hi) for k in defaults}


def _checked(name: str, value: Any, lo: float, hi: float) -> float:
    """A finite number in [lo, hi], else one sentence naming the field."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(f"{name} must be a number, got {value!r}")
    if not lo <= value <= hi:
        raise ParameterError(f"{name} must be between {lo:g} and {hi:g}, got {value:g}")
    return float(value)
