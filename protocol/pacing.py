"""Trials paced by what happens at the wheel: one state machine per trial attempt, fed every tick.

A pacer moves its trial through its phases (`protocol.phases.Phase`) when the wheel gets there,
not when a clock says so, and gives every wait a timeout:
- return: STEER until the wheel is within the tolerance of the release angle, HOLD there for the
  hold time (leaving the tolerance goes back to STEER; reach and hold share one timeout), LET_GO
  (the cue) until the release is detected within the release window, then RETURN, recorded;
  hands that never come off end the trial as `no_release`, which is not measured as a return;
- automatic return: hands off (confirmed before the trial), AUTO: a position controller inside
  its torque cap and the supervisor's limits brings the wheel to the release angle along a ramp
  at the configured speed, then hands the wheel to the law and records the RETURN; hands found
  on the wheel end it as `hands_on`;
- lock: LOCK until the first wall contact (within the timeout, else `lock_not_reached`), HOLD for
  the hold time counted from that contact, LET_GO until the release (or the window) ends it;
- sweep: FOLLOW the moving target (amplitude ramped in and out, `protocol.trials.SweepTrial`);
- familiarisation: FREE for its time.
Every trial starts with a COUNTDOWN (the drive soft-starts meanwhile).

The release is read from the wheel's state with the handwheel's own model: the hand torque is
whatever eq. (1) needs besides the motor, tau_hand = J*dw/dt + b*w + Tc*sign(w) - tau_motor,
smoothed; hands are off once it stays below `release_torque_nm` for `release_quiet_s`, i.e. when
the wheel moves as the law alone would move it. On the simulated wheel this estimate is exact
(the same equation integrates the wheel), so the simulated participant exercises the rig's rule.

A pacer is deterministic: with the simulated wheel and clock an attempt is a pure function of the
configuration and its seed (`study replay --check`).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

from conditions.errors import ParameterError
from conditions.fields import refuse_unknown
from protocol.participant import BEHAVIOURS, Behaviour, HandPlan
from protocol.phases import Phase, PhaseEvent, PhaseListener
from protocol.trials import (AutoReturnTrial, Familiarisation, LockTrial, ReturnTrial, SweepTrial, Trial,
                             sweep_peak_rate)

NAN = math.nan
COMPLETED = "completed"
#: Outcomes of a trial that ended without what it waited for (status `incomplete`, not measured).
INCOMPLETE = {
    "angle_not_held": "the wheel was not held at the release angle before the timeout",
    "no_release": "the hands never came off the wheel after the 'let go' cue",
    "lock_not_reached": "the wheel did not reach the lock before the timeout",
    "position_not_reached": "the motor did not bring the wheel to the release angle before the timeout",
    "hands_on": "hands were on the wheel while the motor positioned it",
}


@dataclass(frozen=True)
class PacingRules:
    """[trials.pacing]: the waits every trial shares and how the release is recognised."""

    countdown_s: float = 3.0  # "3, 2, 1" before each trial while the drive soft-starts
    ready_reminder_s: float = 60.0  # the operator is reminded when "ready" has not come after this
    release_window_s: float = 3.0  # for the hands to come off after the "let go" cue
    release_torque_nm: float = 0.5  # hand torque below which the hands count as off
    release_quiet_s: float = 0.05  # ... for this long
    hands_on_torque_nm: float = 1.0  # hand torque above which hands count as on (automatic returns)
    smoothing_s: float = 0.01  # time constant of the hand-torque estimate's low-pass filter

    LIMITS = {"countdown_s": (0.0, 30.0), "ready_reminder_s": (1.0, 3600.0), "release_window_s": (0.5, 60.0),
              "release_torque_nm": (0.05, 5.0), "release_quiet_s": (0.0, 2.0), "hands_on_torque_nm": (0.1, 10.0),
              "smoothing_s": (0.0, 0.5)}

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any] | None) -> PacingRules:
        """Build from a [trials.pacing] table: defaults for absent keys, one sentence for a bad one."""
        values = _checked(mapping, cls, "trials.pacing", cls.LIMITS)
        rules = cls(**values)
        if rules.hands_on_torque_nm <= rules.release_torque_nm:
            raise ParameterError(f"trials.pacing.hands_on_torque_nm ({rules.hands_on_torque_nm:g}) must be above "
                                 f"trials.pacing.release_torque_nm ({rules.release_torque_nm:g})")
        return rules

    def to_mapping(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class AutoReturnRules:
    """[trials.auto_return]: the motor's own free-return measurement, off unless a study asks for it."""

    enabled: bool = False
    angles_deg: tuple[float, ...] = (30.0, 60.0, 90.0)
    sides: tuple[str, ...] = ("left", "right")
    speed_deg_s: float = 45.0  # the position reference's speed
    max_torque_nm: float = 3.0  # the position controller's cap (below safety.max_torque_nm)
    kp_nm_per_rad: float = 20.0
    kd_nm_s_per_rad: float = 0.8
    tolerance_deg: float = 2.0
    settle_s: float = 0.5
    position_timeout_s: float = 10.0
    record_s: float = 5.0

    LIMITS = {"speed_deg_s": (1.0, 360.0), "max_torque_nm": (0.1, 20.0), "kp_nm_per_rad": (0.1, 500.0),
              "kd_nm_s_per_rad": (0.0, 50.0), "tolerance_deg": (0.1, 20.0), "settle_s": (0.0, 10.0),
              "position_timeout_s": (1.0, 120.0), "record_s": (0.5, 120.0)}

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any] | None, *, lock_deg: float, max_torque_nm: float,
                     max_speed_rad_s: float) -> AutoReturnRules:
        """Build and check against the lock and the safety limits (the motor moves the wheel itself)."""
        if mapping is not None and not isinstance(mapping, Mapping):
            raise ParameterError(f"trials.auto_return must be a table, got {type(mapping).__name__}")
        raw = dict(mapping or {})
        enabled = raw.pop("enabled", False)
        if not isinstance(enabled, bool):
            raise ParameterError(f"trials.auto_return.enabled must be true or false, got {enabled!r}")
        angles = _number_list(raw.pop("angles_deg", cls.angles_deg), "trials.auto_return.angles_deg")
        sides = raw.pop("sides", cls.sides)
        if (not isinstance(sides, (list, tuple)) or not sides or any(s not in ("left", "right") for s in sides)
                or len(set(sides)) != len(sides)):
            raise ParameterError(f"trials.auto_return.sides must list left and/or right once each, got {sides!r}")
        values = _checked(raw, cls, "trials.auto_return", cls.LIMITS, skip=("enabled", "angles_deg", "sides"))
        rules = cls(enabled=enabled, angles_deg=angles, sides=tuple(sides), **values)
        for i, a in enumerate(angles):
            if not 0 < a < lock_deg:
                raise ParameterError(f"trials.auto_return.angles_deg[{i}] must be inside the lock range "
                                     f"(0 to {lock_deg:g}°), got {a:g}")
        if rules.max_torque_nm > max_torque_nm:
            raise ParameterError(f"trials.auto_return.max_torque_nm ({rules.max_torque_nm:g}) must not exceed "
                                 f"safety.max_torque_nm ({max_torque_nm:g})")
        if math.radians(rules.speed_deg_s) >= max_speed_rad_s:
            raise ParameterError(f"trials.auto_return.speed_deg_s ({rules.speed_deg_s:g}°/s) must be below "
                                 f"safety.max_speed_rad_s ({math.degrees(max_speed_rad_s):.0f}°/s)")
        return rules

    def to_mapping(self) -> dict[str, Any]:
        out = asdict(self)
        out["angles_deg"], out["sides"] = list(self.angles_deg), list(self.sides)
        return out


def check_sweep_rates(frequencies_hz, amplitude_deg: float, max_follow_deg_s: float) -> None:
    """Refuse a sweep whose target moves faster than a person can follow, saying which and why."""
    for i, f in enumerate(frequencies_hz):
        peak = math.degrees(sweep_peak_rate(float(f), math.radians(amplitude_deg)))
        if peak > max_follow_deg_s:
            raise ParameterError(
                f"trials.sweep.frequencies_hz[{i}] ({float(f):g} Hz at {amplitude_deg:g}°) moves the target at up "
                f"to {peak:.0f}°/s, faster than a person can follow (trials.sweep.max_follow_deg_s = "
                f"{max_follow_deg_s:g}°/s); lower the frequency or the amplitude")


def _checked(mapping: Mapping[str, Any] | None, cls: type, section: str, limits: Mapping[str, tuple],
             skip: tuple[str, ...] = ()) -> dict[str, float]:
    if mapping is None:
        return {}
    if not isinstance(mapping, Mapping):
        raise ParameterError(f"{section} must be a table, got {type(mapping).__name__}")
    refuse_unknown(mapping, [f.name for f in fields(cls) if f.name not in skip], section, "a known field")
    out = {}
    for key, value in mapping.items():
        lo, hi = limits[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                or not lo <= value <= hi:
            raise ParameterError(f"{section}.{key} must be a number from {lo:g} to {hi:g}, got {value!r}")
        out[key] = float(value)
    return out


def _number_list(value: Any, name: str) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or not value:
        raise ParameterError(f"{name} must be a non-empty list of numbers, got {value!r}")
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ParameterError(f"{name}[{i}] must be a number, got {v!r}")
    if len({float(v) for v in value}) != len(value):
        raise ParameterError(f"{name} repeats an angle: {list(value)!r}")
    return tuple(float(v) for v in value)


# ----------------------------------------------------------------------------- the hand-torque estimate


class HandTorqueObserver:
    """The hand's torque on the wheel from its motion and the motor torque (eq. 1 solved for it), smoothed."""

    def __init__(self, inertia: float, damping: float, coulomb: float, dt: float, smoothing_s: float) -> None:
        self.inertia, self.damping, self.coulomb, self.dt = float(inertia), float(damping), float(coulomb), float(dt)
        self._alpha = 1.0 if smoothing_s <= 0 else dt / (smoothing_s + dt)
        self._omega: float | None = None
        self.value = NAN  # the smoothed estimate [N*m]; NaN until two states have been seen

    def update(self, omega: float, tau_motor: float) -> float:
        """Feed this tick's velocity and the motor torque applied since the previous tick; the estimate."""
        previous, self._omega = self._omega, omega
        if previous is None or omega != omega or previous != previous:
            return self.value
        friction = math.copysign(self.coulomb, omega) if omega else 0.0
        raw = self.inertia * (omega - previous) / self.dt + self.damping * omega + friction - tau_motor
        v = self.value
        self.value = raw if v != v else v + self._alpha * (raw - v)
        return self.value


class _Dwell:
    """How long a condition has held without a break (the first moment it began)."""

    __slots__ = ("since",)

    def __init__(self) -> None:
        self.since: float | None = None

    def update(self, ok: bool, t: float) -> float:
        if not ok:
            self.since = None
            return 0.0
        if self.since is None:
            self.since = t
        return t - self.since


# ----------------------------------------------------------------------------- the pacers


class TrialPacer:
    """One attempt of one trial: its phase, the target shown, its outcome; `step` once per tick."""

    def __init__(self, trial: Trial, rules: PacingRules, observer: HandTorqueObserver, *, code: str = "",
                 listener: PhaseListener | None = None, behaviour: Behaviour | None = None) -> None:
        self.trial, self.rules, self.observer, self.code = trial, rules, observer, code
        self.listener = listener
        self.behaviour = behaviour or BEHAVIOURS["cooperative"]
        self.phase: Phase | None = None
        self.deadline = NAN  # trial time the present phase times out (or ends) [s]
        self.target = NAN  # the angle recorded as the trial's target this tick [rad]
        self.outcome: str | None = None  # COMPLETED or a key of INCOMPLETE once finished
        self.marks: dict[str, float] = {}  # trial times of what happened (contact, cue, release)
        self.history: list[tuple[float, Phase]] = []  # (trial time, phase entered)
        self._times: list[float] = []
        self._first: dict[Phase, float] = {}
        self._quiet = _Dwell()
        self._active = _Dwell()
        self.hand_torque = NAN

    # -- what the session and the simulated participant read --------------------------------
    @property
    def finished(self) -> bool:
        return self.outcome is not None

    def time_left(self, t: float) -> float:
        """Seconds until the present phase times out or ends (NaN when it has no limit)."""
        d = self.deadline
        return max(d - t, 0.0) if d == d else NAN

    def plan(self, t: float) -> HandPlan:
        """What the simulated participant intends at trial time t (it reads the phase with its reaction delay)."""
        i = bisect.bisect_right(self._times, t) - 1
        phase = self.history[i][1] if i >= 0 else Phase.COUNTDOWN
        return self.trial.intent(phase, t - self._first.get(phase, 0.0), self.behaviour)

    def record(self) -> dict:
        """The attempt's pacing for the journal: outcome, why, phase times and marks (trial time, s)."""
        return {"outcome": self.outcome, "detail": INCOMPLETE.get(self.outcome or "", None),
                "phases": [[round(t, 6), str(p)] for t, p in self.history],
                "marks": {k: round(v, 6) for k, v in self.marks.items()}}

    def drive(self, theta: float, omega: float) -> float | None:
        """The torque the pacer commands itself (automatic positioning), or None: the law's."""
        return None

    # -- the tick ---------------------------------------------------------------------------
    def step(self, t: float, state: Any, tau_motor: float) -> bool:
        """Advance on this tick's state (None: no status, nothing can be judged); True once finished."""
        if self.phase is None:
            self._enter(Phase.COUNTDOWN, t, t + self.trial.countdown_s, "Get ready", None)
        if self.outcome is not None:
            return True
        if state is not None:
            self.hand_torque = self.observer.update(state.omega, tau_motor)
        if self.phase is Phase.COUNTDOWN:
            if t >= self.deadline:
                self._begin(t)
            return self.outcome is not None
        if state is not None:
            self._advance(t, state.theta, state.omega)
        return self.outcome is not None

    def _begin(self, t: float) -> None:
        """The trial proper starts (after the countdown)."""
        raise NotImplementedError

    def _advance(self, t: float, theta: float, omega: float) -> None:
        raise NotImplementedError

    # -- helpers ----------------------------------------------------------------------------
    def _enter(self, phase: Phase, t: float, deadline: float, instruction: str, target_rad: float | None) -> None:
        self.phase, self.deadline = phase, deadline
        self.history.append((t, phase))
        self._times.append(t)
        self._first.setdefault(phase, t)
        if self.listener is not None:
            self.listener.on_phase(PhaseEvent(phase, self.trial.trial_id, self.code, instruction, t,
                                              self.time_left(t), target_rad))

    def _finish(self, outcome: str, t: float) -> None:
        self.outcome = outcome
        self.marks["end"] = t
        self.target = NAN

    def _released(self, t: float) -> bool:
        """True once the hands have stayed off (estimate below the release torque) for the quiet time."""
        h = self.hand_torque
        off = h == h and abs(h) < self.rules.release_torque_nm
        held = self._quiet.update(off, t)
        return off and held >= self.rules.release_quiet_s

    def _release_time(self) -> float:
        return self._quiet.since if self._quiet.since is not None else NAN


class FreePacer(TrialPacer):
    """Familiarisation: steer freely for the set time."""

    trial: Familiarisation

    def _begin(self, t: float) -> None:
        self._enter(Phase.FREE, t, t + self.trial.free_s, "Steer freely", None)

    def _advance(self, t: float, theta: float, omega: float) -> None:
        if t >= self.deadline:
            self._finish(COMPLETED, t)


class ReturnPacer(TrialPacer):
    """Steer to the release angle, hold within the tolerance, let go on the cue, record the free return."""

    trial: ReturnTrial

    def _begin(self, t: float) -> None:
        self._reach_deadline = t + self.trial.reach_timeout_s
        self._steer(t)

    def _steer(self, t: float) -> None:
        tr = self.trial
        side = "left" if tr.angle > 0 else "right"
        self.target = tr.angle
        self._enter(Phase.STEER, t, self._reach_deadline,
                    f"Turn {side} to the target ({abs(math.degrees(tr.angle)):.0f} deg) and hold it there", tr.angle)

    def _advance(self, t: float, theta: float, omega: float) -> None:
        tr, phase = self.trial, self.phase
        if phase in (Phase.STEER, Phase.HOLD):
            inside = abs(theta - tr.angle) <= tr.tolerance
            if phase is Phase.STEER and inside:
                self.marks.setdefault("reached", t)
                self._enter(Phase.HOLD, t, t + tr.hold_s, "Hold it there", tr.angle)
            elif phase is Phase.HOLD and not inside:
                self._steer(t)
            elif phase is Phase.HOLD and t >= self.deadline:
                self.marks["cue"] = t
                self._enter(Phase.LET_GO, t, t + tr.release_window_s, "LET GO - take both hands off the wheel", None)
                return
            if self.phase is not Phase.HOLD and t >= self._reach_deadline:
                self._finish("angle_not_held", t)
        elif phase is Phase.LET_GO:
            if self._released(t):
                self.marks["release"] = self._release_time()
                self.marks["release_detected"] = t
                self.target = NAN  # the return is measured from here (conditions.metrics.release_index)
                self._enter(Phase.RETURN, t, t + tr.record_s, "Hands off", None)
            elif t >= self.deadline:
                self._finish("no_release", t)
        elif phase is Phase.RETURN and t >= self.deadline:
            self._finish(COMPLETED, t)


class AutoReturnPacer(TrialPacer):
    """Hands off: position the wheel at the release angle with the motor, then let the law return it."""

    trial: AutoReturnTrial

    def _begin(self, t: float) -> None:
        tr = self.trial
        self._start, self._settled, self._ref = t, _Dwell(), 0.0
        self.target = tr.angle
        self._enter(Phase.AUTO, t, t + tr.position_timeout_s, "Hands off: the motor turns the wheel", tr.angle)

    def step(self, t: float, state: Any, tau_motor: float) -> bool:
        done = super().step(t, state, tau_motor)
        if not done and self.phase in (Phase.COUNTDOWN, Phase.AUTO):
            h = self.hand_torque
            if self._active.update(h == h and abs(h) > self.rules.hands_on_torque_nm, t) > self.rules.release_quiet_s:
                self._finish("hands_on", t)
        return self.outcome is not None

    def reference(self, t: float) -> float:
        """The position reference: a ramp from centre to the release angle at the configured speed."""
        tr = self.trial
        return math.copysign(min(tr.speed * max(t - self._start, 0.0), abs(tr.angle)), tr.angle)

    def drive(self, theta: float, omega: float) -> float | None:
        if self.phase is not Phase.AUTO:
            return None if self.phase is not Phase.COUNTDOWN else 0.0
        tr = self.trial
        u = tr.kp * (self._ref - theta) - tr.kd * omega
        return max(-tr.max_torque, min(tr.max_torque, u))

    def _advance(self, t: float, theta: float, omega: float) -> None:
        tr = self.trial
        if self.phase is Phase.AUTO:
            self._ref = self.reference(t)
            at = self._ref == tr.angle and abs(theta - tr.angle) <= tr.tolerance
            if self._settled.update(at, t) >= tr.settle_s:
                self.marks["release"] = t
                self.target = NAN  # handed to the law: the return is measured from here
                self._enter(Phase.RETURN, t, t + tr.record_s, "Hands off", None)
            elif t >= self.deadline:
                self._finish("position_not_reached", t)
        elif self.phase is Phase.RETURN and t >= self.deadline:
            self._finish(COMPLETED, t)


class LockPacer(TrialPacer):
    """Turn to the lock (within the timeout), push for the hold time from the first contact, let go."""

    trial: LockTrial

    def _begin(self, t: float) -> None:
        tr = self.trial
        self.target = tr.side * tr.lock_angle
        self._enter(Phase.LOCK, t, t + tr.timeout_s,
                    f"Turn {'left' if tr.side > 0 else 'right'} until the wheel stops at its lock", self.target)

    def _advance(self, t: float, theta: float, omega: float) -> None:
        tr = self.trial
        if self.phase is Phase.LOCK:
            if tr.side * theta >= tr.lock_angle:
                self.marks["contact"] = t
                self._enter(Phase.HOLD, t, t + tr.hold_s, "Push gently against the lock", self.target)
            elif t >= self.deadline:
                self._finish("lock_not_reached", t)
        elif self.phase is Phase.HOLD and t >= self.deadline:
            self.marks["cue"] = t
            self._enter(Phase.LET_GO, t, t + tr.release_window_s, "LET GO - take both hands off the wheel", None)
        elif self.phase is Phase.LET_GO:
            if self._released(t):
                self.marks["release"] = self._release_time()
                self._finish(COMPLETED, t)
            elif t >= self.deadline:
                self.marks["no_release"] = t  # the wall was felt: the trial counts; the journal says so
                self._finish(COMPLETED, t)


class SweepPacer(TrialPacer):
    """Follow the moving target for the sweep's time."""

    trial: SweepTrial

    def _begin(self, t: float) -> None:
        self._start = t
        self.target = self.trial.target_angle(0.0)  # shown from this tick: the measured record is follow_s long
        self._enter(Phase.FOLLOW, t, t + self.trial.follow_s, "Follow the moving target", None)

    def _advance(self, t: float, theta: float, omega: float) -> None:
        self.target = self.trial.target_angle(t - self._start)
        if t >= self.deadline:
            self._finish(COMPLETED, t)


PACERS: dict[type, type[TrialPacer]] = {
    Familiarisation: FreePacer, ReturnTrial: ReturnPacer, AutoReturnTrial: AutoReturnPacer, LockTrial: LockPacer,
    SweepTrial: SweepPacer,
}


def make_pacer(trial: Trial, rules: PacingRules, handwheel: Any, dt: float, **kwargs: Any) -> TrialPacer:
    """The pacer of one attempt of `trial`; handwheel: the wheel's J, b and Coulomb friction (HandwheelParams)."""
    observer = HandTorqueObserver(handwheel.inertia, handwheel.damping, handwheel.coulomb, dt, rules.smoothing_s)
    return PACERS[type(trial)](trial, rules, observer, **kwargs)


class PacedLaw:
    """The condition's law, except while the pacer commands the wheel itself (automatic positioning)."""

    def __init__(self, law: Any, pacer: TrialPacer) -> None:
        self.law, self.pacer = law, pacer

    def torque(self, inp: Any) -> float:
        u = self.pacer.drive(inp.theta, inp.omega)
        return self.law.torque(inp) if u is None else u
