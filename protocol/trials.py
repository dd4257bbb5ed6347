"""The trial scripts of a condition: familiarisation, return, lock-to-lock and frequency sweep.

A trial is a fixed-duration plan in trial time (seconds since the trial started): the target angle
shown on the console (NaN when there is none), the cue to read out, the simulated participant's
intention (`protocol.participant.HandPlan`), and the summary measures computed from the trial's
telemetry by `conditions.metrics.trial_measures` (the one definition, which the analysis's
metrics.tsv uses too). Trials are pure descriptions: the session runner feeds them to the control
loop.

On a real rig a person follows the instruction and the live target; with a simulated wheel the
participant model follows the same plan. Each trial starts with the wheel at rest at centre
(the operator asks the subject to centre the wheel; the simulated wheel is reset there).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from conditions.metrics import trial_measures
from protocol.participant import HandMode, HandPlan

TRIAL_TYPES = ("familiarisation", "return", "lock", "sweep")
SIDES = {"left": 1.0, "right": -1.0}  # positive angles are counter-clockwise: a left turn
DEG = math.pi / 180.0


@dataclass(frozen=True)
class Trial:
    """One trial of a condition: what it asks, how long it lasts, and its plan in trial time."""

    trial_id: str  # unique within a condition, folder-safe (e.g. 'return-left-30')
    trial_type: str  # one of TRIAL_TYPES
    duration_s: float
    instruction: str  # read to the subject before the trial
    target: dict = field(default_factory=dict)  # what the trial asks, for the journal (degrees, Hz, s)

    # -- the plan in trial time ------------------------------------------------------------
    def target_angle(self, t: float) -> float:
        """The target angle shown on the console [rad], NaN when the subject steers freely."""
        return math.nan

    def cue(self, t: float) -> str:
        """The short cue on the console at trial time t."""
        return ""

    def plan(self, t: float) -> HandPlan:
        """What a (simulated) participant intends at trial time t."""
        return HandPlan(HandMode.OFF)

    def summarize(self, columns: Mapping[str, np.ndarray], lock_angle: float,
                  steering_ratio: float | None = None) -> dict:
        """The trial's objective measures from its telemetry columns (SI units; conditions.metrics)."""
        return trial_measures(self.trial_type, columns, lock_angle=lock_angle, steering_ratio=steering_ratio)


# ----------------------------------------------------------------------------- familiarisation


@dataclass(frozen=True)
class Familiarisation(Trial):
    """Free steering for a set time; a simulated participant steers gently left and right."""

    amplitude: float = 30 * DEG  # gentle steering amplitude of the simulated participant [rad]

    def cue(self, t: float) -> str:
        return "steer freely"

    def plan(self, t: float) -> HandPlan:
        a = self.amplitude
        angle = 0.75 * a * math.sin(2 * math.pi * 0.25 * t) + 0.25 * a * math.sin(2 * math.pi * 0.7 * t)
        return HandPlan(HandMode.TRACK, angle)


# ----------------------------------------------------------------------------- return (free control)


@dataclass(frozen=True)
class ReturnTrial(Trial):
    """Turn to the release angle, hold it, let go on the cue: the wheel's free return is recorded."""

    angle: float = 0.0  # signed release angle [rad]
    ramp_speed: float = 90 * DEG  # how fast the target moves out to the release angle [rad/s]
    hold_s: float = 1.0
    record_s: float = 4.0

    @cached_property
    def ramp_s(self) -> float:
        return abs(self.angle) / self.ramp_speed

    @cached_property
    def release_t(self) -> float:
        """Trial time of the let-go cue [s]."""
        return self.ramp_s + self.hold_s

    def target_angle(self, t: float) -> float:
        if t >= self.release_t:
            return math.nan
        return math.copysign(min(t * self.ramp_speed, abs(self.angle)), self.angle)

    def cue(self, t: float) -> str:
        if t < self.ramp_s:
            return f"turn to {self.angle / DEG:+.0f} deg"
        if t < self.release_t:
            return "hold"
        return "LET GO - hands off"

    def plan(self, t: float) -> HandPlan:
        if t >= self.release_t:
            return HandPlan(HandMode.OFF)
        return HandPlan(HandMode.TRACK, self.target_angle(t))


# ----------------------------------------------------------------------------- lock-to-lock


@dataclass(frozen=True)
class LockTrial(Trial):
    """Turn to one lock and feel the wall; contact, penetration and felt wall stiffness are recorded."""

    side: float = 1.0  # +1 left, -1 right
    lock_angle: float = 120 * DEG  # the configured lock [rad] (positive)
    ramp_speed: float = 90 * DEG
    beyond: float = 5 * DEG  # how far past the lock the participant intends to push [rad]
    hold_s: float = 1.0

    @cached_property
    def approach_s(self) -> float:
        return (self.lock_angle + self.beyond) / self.ramp_speed

    def cue(self, t: float) -> str:
        return f"turn {'left' if self.side > 0 else 'right'} to the lock and push gently"

    def plan(self, t: float) -> HandPlan:
        if t >= self.approach_s + self.hold_s:
            return HandPlan(HandMode.OFF)
        return HandPlan(HandMode.PUSH, self.side * min(t * self.ramp_speed, self.lock_angle + self.beyond))

    def summarize(self, columns: Mapping[str, np.ndarray], lock_angle: float,
                  steering_ratio: float | None = None) -> dict:
        return trial_measures(self.trial_type, columns, lock_angle=lock_angle, side=self.side,
                              steering_ratio=steering_ratio)


# ----------------------------------------------------------------------------- frequency sweep


@dataclass(frozen=True)
class SweepTrial(Trial):
    """Follow a sinusoidal target angle on the console at one frequency."""

    frequency_hz: float = 0.5
    amplitude: float = 30 * DEG
    cycles: float = 2.0

    def target_angle(self, t: float) -> float:
        return self.amplitude * math.sin(2 * math.pi * self.frequency_hz * t)

    def cue(self, t: float) -> str:
        return f"follow the target ({self.frequency_hz:g} Hz)"

    def plan(self, t: float) -> HandPlan:
        return HandPlan(HandMode.TRACK, self.target_angle(t), predictable=True)

    def summarize(self, columns: Mapping[str, np.ndarray], lock_angle: float,
                  steering_ratio: float | None = None) -> dict:
        return trial_measures(self.trial_type, columns, lock_angle=lock_angle, frequency=self.frequency_hz,
                              steering_ratio=steering_ratio)


# ----------------------------------------------------------------------------- a condition's trial list


def build_trials(trials: Mapping, lock_angle: float) -> list[Trial]:
    """The trial list run for every condition, in order, from the validated `[trials]` mapping.

    The mapping is `StudyConfig.to_mapping()["trials"]` (degrees and seconds): familiarisation_s;
    return {angles_deg, sides, hold_s, record_s, ramp_deg_s, repeats}; lock {sides, hold_s,
    timeout_s}; sweep {frequencies_hz, amplitude_deg, cycles, min_duration_s}. Order: the
    familiarisation, the returns (each side, each angle, each repeat), the locks, the sweeps.
    The (simulated) participant turns to a lock at the same speed the return trials turn at
    (return.ramp_deg_s).
    """
    out: list[Trial] = []
    fam_s = float(trials.get("familiarisation_s", 0))
    if fam_s > 0:
        out.append(
            Familiarisation(
                "familiarisation",
                "familiarisation",
                fam_s,
                f"Steer freely for {fam_s:g} s to get to know this steering feel.",
                {"duration_s": fam_s},
            )
        )
    ret = trials["return"]
    hold, record, repeats = float(ret["hold_s"]), float(ret["record_s"]), int(ret.get("repeats", 1))
    for side in ret["sides"]:
        for angle_deg in ret["angles_deg"]:
            for rep in range(1, repeats + 1):
                angle = SIDES[side] * float(angle_deg) * DEG
                trial = ReturnTrial(
                    f"return-{side}-{float(angle_deg):g}" + (f"-r{rep}" if repeats > 1 else ""),
                    "return",
                    0.0,
                    f"Turn {side} to the target ({float(angle_deg):g} deg) shown on the screen and hold it "
                    "there; when you hear 'let go', take both hands off the wheel.",
                    {"angle_deg": angle / DEG, "side": side, "hold_s": hold, "record_s": record, "repeat": rep},
                    angle=angle,
                    ramp_speed=float(ret["ramp_deg_s"]) * DEG,
                    hold_s=hold,
                    record_s=record,
                )
                out.append(_with_duration(trial, trial.release_t + record))
    lock = trials["lock"]
    for side in lock["sides"]:
        hold = float(lock["hold_s"])
        trial = LockTrial(
            f"lock-{side}",
            "lock",
            0.0,
            f"Turn {side} until the wheel stops at its lock, push gently against it, then let go.",
            {"side": side, "lock_deg": lock_angle / DEG, "hold_s": hold},
            side=SIDES[side],
            lock_angle=lock_angle,
            ramp_speed=float(ret["ramp_deg_s"]) * DEG,
            hold_s=hold,
        )
        out.append(_with_duration(trial, min(trial.approach_s + hold + 0.5, float(lock["timeout_s"]))))
    sweep = trials["sweep"]
    amplitude, cycles = float(sweep["amplitude_deg"]) * DEG, float(sweep["cycles"])
    for f in sweep["frequencies_hz"]:
        f = float(f)
        out.append(
            SweepTrial(
                f"sweep-{f:g}hz",
                "sweep",
                max(cycles / f, float(sweep.get("min_duration_s", 0.0))),
                f"Follow the moving target on the screen with the wheel as closely as you can ({f:g} Hz).",
                {"frequency_hz": f, "amplitude_deg": amplitude / DEG, "cycles": cycles},
                frequency_hz=f,
                amplitude=amplitude,
                cycles=cycles,
            )
        )
    return out


def _with_duration(trial: Trial, duration_s: float) -> Trial:
    import dataclasses

    return dataclasses.replace(trial, duration_s=duration_s)
