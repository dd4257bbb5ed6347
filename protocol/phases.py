"""The phases of a trial and who hears about them: what the participant is asked to do right now.

A trial moves through phases (ready, steer, hold, let go, return, ...) as things happen at the
wheel. Every change is one `PhaseEvent`, published to every `PhaseListener` (the operator's console
is one, the participant's display page another). An event carries only the condition's CODE, never
its id: what the participant may see is all it holds.

`Confirmation` is the "I am ready" (or "hands are off") button: it can be pressed from any thread
(a console key, a line on stdin, the display page's link thread, the simulated participant) and
is polled by the session or the trial without blocking the control loop.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterable
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol, runtime_checkable


class Phase(StrEnum):
    """What the participant (or the motor) is doing in this part of a trial."""

    READY = "ready"  # before a trial: waiting for the participant or operator to confirm
    COUNTDOWN = "countdown"  # confirmed; the trial starts when it reaches zero
    FREE = "free"  # familiarisation: steer freely
    STEER = "steer"  # return trial: turn to the release angle
    HOLD = "hold"  # return trial: keep the wheel within the tolerance of the release angle
    LET_GO = "let_go"  # the cue to take the hands off; waiting for the release to be detected
    RETURN = "return"  # hands off: the wheel's free return under the law is being recorded
    LOCK = "lock"  # lock trial: turn to the lock and push against the wall
    FOLLOW = "follow"  # sweep: follow the moving target
    AUTO = "auto"  # automatic return: the motor positions the wheel, hands off
    REST = "rest"  # between trials: the wheel is limp
    RATING = "rating"  # the ratings of a condition are being asked
    DONE = "done"  # the session has ended


#: The phases in which the participant's hands must be off the wheel.
HANDS_OFF = frozenset({Phase.LET_GO, Phase.RETURN, Phase.AUTO})


@dataclass(frozen=True, slots=True)
class PhaseEvent:
    """One phase change, as every listener receives it (angles in rad, times in s)."""

    phase: Phase
    trial_id: str  # '' outside a trial (rest between conditions, ratings, done)
    condition_code: str  # the neutral code shown to the participant, never the condition id
    instruction: str  # what to do now, in words for the participant
    t: float  # trial time of the change [s] (0 outside a trial)
    time_left_s: float = math.nan  # until this phase times out (NaN: no limit)
    target_rad: float | None = None  # the release or lock angle this phase aims at, if any

    def to_dict(self) -> dict:
        """The event as plain JSON-ready values (NaN becomes None)."""
        left = self.time_left_s
        return {"phase": str(self.phase), "trial_id": self.trial_id, "condition_code": self.condition_code,
                "instruction": self.instruction, "t": self.t,
                "time_left_s": None if left != left else left, "target_rad": self.target_rad}


@runtime_checkable
class PhaseListener(Protocol):
    """Anything told of every phase change; called on the control loop's thread, so it must not block."""

    def on_phase(self, event: PhaseEvent) -> None: ...


class PhaseBus:
    """Publishes each phase event to every listener, in the order they were added."""

    def __init__(self, listeners: Iterable[PhaseListener] = ()) -> None:
        self._listeners: list[PhaseListener] = list(listeners)
        self.last: PhaseEvent | None = None

    def add(self, listener: PhaseListener) -> None:
        """Add a listener; it hears the next change (and `last` says where things stand now)."""
        if not callable(getattr(listener, "on_phase", None)):
            raise TypeError(f"{type(listener).__name__} has no on_phase(event) method")
        self._listeners.append(listener)

    def remove(self, listener: PhaseListener) -> None:
        """Stop telling this listener (no error when it was never added)."""
        if listener in self._listeners:
            self._listeners.remove(listener)

    def on_phase(self, event: PhaseEvent) -> None:
        """Tell every listener (a bus is itself a listener, so buses nest)."""
        self.last = event
        for listener in tuple(self._listeners):
            listener.on_phase(event)


class Confirmation:
    """A thread-safe one-shot confirmation: `request()` opens it, `confirm(source)` from any thread
    answers it, `poll()` (never blocking) says who answered.

    A confirm before the request is opened (a key pressed during the previous trial) is ignored,
    so nothing stale can start the next trial; the first answer wins.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._answered = threading.Event()
        self._open = False
        self._source: str | None = None

    def request(self) -> None:
        """Open a new question, forgetting any earlier answer."""
        with self._lock:
            self._open = True
            self._source = None
            self._answered.clear()

    def cancel(self) -> None:
        """Close the question unanswered (later confirms are ignored)."""
        with self._lock:
            self._open = False

    @property
    def waiting(self) -> bool:
        """True while a question is open and unanswered."""
        with self._lock:
            return self._open and self._source is None

    def confirm(self, source: str) -> bool:
        """Answer the open question (from any thread); False when none was open or it was answered."""
        with self._lock:
            if not self._open or self._source is not None:
                return False
            self._source = str(source) or "unknown"
            self._answered.set()
            return True

    def poll(self) -> str | None:
        """Who answered (and close the question), or None when unanswered; never blocks."""
        with self._lock:
            if self._source is None:
                return None
            self._open = False
            return self._source

    def wait(self, timeout_s: float) -> str | None:
        """Block up to timeout_s for an answer (outside the control loop only); like `poll` after."""
        self._answered.wait(timeout_s)
        return self.poll()
