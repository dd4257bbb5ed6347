"""The display's process's copy of what the session shows, and the frames the page reports for this trial.

Built from the hub's messages (protocol.display.hub: scene, trial, phase, end) in the order the
session sent them, and from the shared-memory slot the loop writes. The frames of the current
trial stay here, one small record per report, and leave in one reply when the session ends the
trial: the session's process does nothing per display frame.
"""

from __future__ import annotations

import math
import time
from typing import Any

from protocol.display.scene import Segment, phase_now
from protocol.display.slot import State, StateSlot

_perf = time.perf_counter
FrameRecord = tuple[int, float, float, float, float, float]  # page, t, theta, target, latency_ms, frame_ms


class Mirror:
    """Scene, trial and phase as the session last said, the latest state, and this trial's frames."""

    def __init__(self, slot: StateSlot) -> None:
        self.slot = slot
        self.version = 0
        self.scene: dict[str, Any] = {"kind": "ready", "title": "Please wait", "text": "The session starts soon."}
        self.generation = 0
        self.key: str | None = None
        self._segments: list[Segment] = []
        self._duration = 0.0
        self._phase: tuple[str, str, float, float] | None = None
        self.frames: list[FrameRecord] = []
        self.pages = 0  # connected now
        self.connections = 0  # ever connected
        self.most_pages = 0  # the most connected at once during this trial

    # -- the session's messages ---------------------------------------------------------------
    def apply(self, message: tuple) -> tuple | None:
        """One message of the hub's; the reply to send back, if it asks one (the end of a trial)."""
        kind = message[0]
        if kind == "scene":
            self.version, self.scene = message[1], message[2]
        elif kind == "trial":
            _, self.generation, self.key, self._segments, self._duration = message
            self._phase = None
            self.frames = []
            self.most_pages = self.pages
        elif kind == "phase":
            if message[1] == self.generation:
                self._phase = message[2]
        elif kind == "end":
            key = message[1]
            frames, self.frames = (self.frames, []) if key == self.key else ([], self.frames)
            reply = ("frames", key, frames, max(self.most_pages, self.pages))
            if key == self.key:
                self.key = None
                self._segments = []
                self._phase = None
            return reply
        return None

    # -- what the pages get ------------------------------------------------------------------
    def state(self) -> State | None:
        """The loop's latest state when it belongs to the trial shown now (else None)."""
        state = self.slot.read()
        if state is None or state[1] != self.generation or self.scene.get("kind") != "trial":
            return None
        return state

    def phase_at(self, t: float) -> tuple[str, str, float, float]:
        """(phase, cue text, seconds left in it, seconds since it began) of the current trial at trial time t."""
        return phase_now(self._phase, self._segments, self._duration, t)

    def connected(self, change: int) -> None:
        """A page connected (+1) or went away (-1)."""
        self.pages += change
        if change > 0:
            self.connections += 1
            self.most_pages = max(self.most_pages, self.pages)

    # -- what the pages report ---------------------------------------------------------------
    def frame(self, page: int, key: Any, t: Any, theta: Any, target: Any, stamp: Any, frame_ms: Any) -> bool:
        """A page drew the state stamped `stamp` (perf_counter of its tick): kept when it belongs to this trial."""
        values = _floats(t, theta, stamp, frame_ms)
        if values is None or key is None or key != self.key:
            return False
        t_f, theta_f, stamp_f, frame_f = values
        target_f = _float(target)
        latency = (_perf() - stamp_f) * 1e3  # the same CLOCK_MONOTONIC as the loop's process (slot.py)
        if not (0.0 <= latency < 60_000.0 and 0.0 <= frame_f < 60_000.0):
            return False
        self.frames.append((page, t_f, theta_f, math.nan if target_f is None else target_f, latency, frame_f))
        return True


def _float(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return None
    return float(value)


def _floats(*values: Any) -> list[float] | None:
    out = [_float(v) for v in values]
    return None if any(v is None for v in out) else out  # type: ignore[return-value]
