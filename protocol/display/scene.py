"""What the participant's page shows in a trial before its pacing says more, and each phase's words.

The session's pacing (protocol.pacing) publishes every phase change as a PhaseEvent with the
participant's instruction and the time left; the page shows those. Until the first event of an
attempt arrives, a trial shows its phases as planned from its expected timings; a stored session
is replayed from its recorded phase times with the words below. The cues (start, let go, end) are the
moments the page sounds a tone; the session journals when the loop crossed them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.phases import Phase
from protocol.trials import AutoReturnTrial, Familiarisation, LockTrial, ReturnTrial, SweepTrial, Trial

DEG = math.pi / 180.0

#: The words a phase shows when its event brings none (a replay from recorded phase times).
PHASE_TEXT = {
    Phase.COUNTDOWN: "Get ready", Phase.FREE: "Steer freely", Phase.STEER: "Turn to the target",
    Phase.HOLD: "Hold the wheel still", Phase.LET_GO: "Let go: hands off the wheel",
    Phase.RETURN: "Hands off: the wheel returns by itself", Phase.LOCK: "Turn to the lock and push gently",
    Phase.FOLLOW: "Follow the target with the wheel", Phase.AUTO: "Hands off: the motor turns the wheel",
}  # fmt: skip
@dataclass(frozen=True)
class Segment:
    """One phase of a trial: from `start` [s, trial time] until the next segment or the end."""

    start: float
    phase: str
    text: str


def segments(trial: Trial) -> list[Segment]:
    """The trial's phases in order as planned (the first starts at 0); the pacer's phase events replace them."""
    start = trial.countdown_s
    text = PHASE_TEXT
    head = [Segment(0.0, "countdown", text[Phase.COUNTDOWN])] if start > 0 else []
    if isinstance(trial, ReturnTrial):
        reach = start + abs(trial.angle) / trial.ramp_speed
        return head + [Segment(start, "steer", f"Turn to {trial.angle / DEG:+.0f}°"),
                       Segment(reach, "hold", text[Phase.HOLD]),
                       Segment(reach + trial.hold_s, "let_go", text[Phase.LET_GO])]
    if isinstance(trial, LockTrial):
        side = "left" if trial.side > 0 else "right"
        contact = start + trial.lock_angle / trial.ramp_speed
        return head + [Segment(start, "lock", f"Turn {side} to the lock and push gently"),
                       Segment(contact + trial.hold_s, "let_go", text[Phase.LET_GO])]
    if isinstance(trial, SweepTrial):
        return head + [Segment(start, "follow", text[Phase.FOLLOW])]
    if isinstance(trial, Familiarisation):
        return head + [Segment(start, "free", text[Phase.FREE])]
    if isinstance(trial, AutoReturnTrial):
        return head + [Segment(start, "auto", text[Phase.AUTO])]
    return head + [Segment(start, "steer", trial.instruction or "Steer")]


def cue_times(trial: Trial) -> dict[str, float]:
    """Planned tones: start when the trial proper begins, end at the longest end (events say when let go is)."""
    return {"start": float(trial.countdown_s), "end": float(trial.duration_s)}


def segment_at(segs: list[Segment], t: float, duration_s: float) -> tuple[Segment, float]:
    """The segment trial time t falls in, and the seconds left in it."""
    current = segs[0]
    end = duration_s
    for i, seg in enumerate(segs):
        if seg.start <= t:
            current = seg
            end = segs[i + 1].start if i + 1 < len(segs) else duration_s
    return current, max(0.0, end - t)


def phase_now(event: tuple[str, str, float, float] | None, segs: list[Segment], duration_s: float,
              t: float) -> tuple[str, str, float, float]:
    """(phase, cue text, seconds left in it, seconds since it began) at trial time t.

    From the trial's last phase event (phase, text, its trial time, the time it left) when there
    is one, else from its planned segments; "rest" outside a trial.
    """
    if event is not None:
        phase, text, t0, left = event
        return phase, text, max(0.0, left - (t - t0)), t - t0
    if not segs:
        return "rest", "", 0.0, 0.0
    seg, left = segment_at(segs, t, duration_s)
    return seg.phase, seg.text, left, t - seg.start
