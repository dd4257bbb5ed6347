"""Ratings from the page and the console: each accepted answer recorded once, changes with their history."""

from __future__ import annotations

import io
import math

import pytest

from protocol.console import Console
from protocol.display.desk import RatingDesk
from protocol.display.hub import DisplayHub
from protocol.display.mirror import Mirror
from protocol.display.scene import cue_times, segment_at, segments
from protocol.display.slot import SIZE, StateSlot
from protocol.ratings import Factor, PromptClosed, Scale
from protocol.trials import LockTrial, ReturnTrial, SweepTrial

FACTORS = [Factor("realism", "Realism", "Real?"), Factor("stability", "Stability", "Stable?")]


def _desk(**kw):
    recorded = []
    hub = DisplayHub()
    desk = RatingDesk(hub, FACTORS, Scale(1, 10), "A", lambda a, src: recorded.append((a, src)), prompt="p", **kw)
    return desk, hub, recorded


def test_an_answer_sent_again_or_unchanged_is_recorded_once():
    desk, hub, recorded = _desk()
    assert desk.apply("realism", 7, "page", "id-1")
    assert desk.apply("realism", 7, "page", "id-1") == ""  # the same message again (reconnect, second tab)
    assert desk.apply("realism", 7, "page", "id-2") == ""  # the same value: no change
    assert [(a.factor, a.rating, a.previous, src) for a, src in recorded] == [("realism", 7, [], "page")]
    assert hub.scene()[1]["values"] == {"realism": 7}  # the page learns the value it resumes from


def test_a_change_keeps_the_history_and_a_console_answer_counts_the_same():
    desk, _, recorded = _desk()
    desk.apply("realism", 7, "page", "a")
    desk.apply("realism", "5", "console")
    desk.apply("realism", 6, "page", "b")
    assert [(a.rating, a.previous, src) for a, src in recorded] == [(7, [], "page"), (5, [7], "console"),
                                                                    (6, [7, 5], "page")]


@pytest.mark.parametrize("factor, value", [("realism", 11), ("realism", 0), ("realism", "7.5"), ("realism", True),
                                           ("realism", None), ("colour", 5), ("realism", "x")])
def test_bad_answers_are_refused_with_a_sentence(factor, value):
    desk, _, recorded = _desk()
    assert desk.apply(factor, value, "page", "id").endswith(".")
    assert recorded == []


def test_no_change_when_the_study_forbids_it():
    desk, _, recorded = _desk(allow_change=False)
    desk.apply("realism", 7, "page", "a")
    assert "does not allow changes" in desk.apply("realism", 3, "page", "b")
    assert len(recorded) == 1


def test_run_ends_on_the_page_confirmation_and_the_operator_accepts():
    desk, hub, recorded = _desk(already={"realism": 4})
    hub.answer({"type": "confirm", "code": "A", "prompt": "p"})  # too early: a factor is missing, ignored
    hub.answer({"type": "rate", "code": "B", "prompt": "p", "factor": "stability", "value": 9, "answer_id": "old"})
    hub.answer({"type": "rate", "code": "A", "prompt": "p", "factor": "stability", "value": 8, "answer_id": "s"})
    hub.answer({"type": "confirm", "code": "A", "prompt": "p"})
    console = Console(io.StringIO(), io.StringIO("stability=9\n\n"))
    assert desk.run(console, poll_s=0.001) == {"realism": 4, "stability": 9}  # the operator changed one at the end
    assert [(a.factor, a.rating, src) for a, src in recorded] == [("stability", 8, "page"), ("stability", 9, "console")]
    assert hub.scene()[1]["confirmed"] is True


def test_before_its_first_phase_event_a_trial_shows_its_planned_phases():
    trial = ReturnTrial("r", "return", 9.0, "", countdown_s=2.0, angle=math.radians(45), ramp_speed=math.radians(90),
                        hold_s=1.0)
    assert [(s.start, s.phase) for s in segments(trial)] == [(0.0, "countdown"), (2.0, "steer"), (2.5, "hold"),
                                                             (3.5, "let_go")]
    assert cue_times(trial) == {"start": 2.0, "end": 9.0}
    seg, left = segment_at(segments(trial), 1.5, trial.duration_s)
    assert seg.phase == "countdown" and left == pytest.approx(0.5)
    assert [s.phase for s in segments(LockTrial("l", "lock", 4.0, ""))] == ["lock", "let_go"]
    assert [s.phase for s in segments(SweepTrial("s", "sweep", 2.0, ""))] == ["follow"]


class _Event:
    """A phase event as protocol.phases publishes it (the attributes the hub reads)."""

    def __init__(self, phase, t=0.0, left=float("nan"), text="", code="A", trial_id="t"):
        self.phase, self.t, self.time_left_s, self.instruction = phase, t, left, text
        self.condition_code, self.trial_id, self.target_rad = code, trial_id, None


class _Wire:
    """The hub's link, delivering each message straight to the display process's mirror (no process)."""

    def __init__(self, mirror):
        self.mirror = mirror

    def send(self, message):
        self.mirror.apply(message)

    def request(self, message, kind, key, timeout):
        return self.mirror.apply(message)


def test_phase_events_drive_the_trial_screen_and_the_let_go_cue():
    hub = DisplayHub()
    buffer = bytearray(SIZE)
    mirror = Mirror(StateSlot(buffer))
    hub.attach(_Wire(mirror), buffer)  # what the page is told goes through the hub's messages, as across processes
    trial = ReturnTrial("r", "return", 9.0, "", angle=math.radians(45), ramp_speed=math.radians(90), hold_s=1.0)
    hub.begin_trial(trial, code="A", attempt=1, index=1, count=1, lock_deg=120.0)
    assert mirror.phase_at(0.2)[0] == "steer"  # before any event: the trial's planned segments
    hub.on_phase(_Event("countdown", t=0.0, left=0.5, text="Get ready"))  # the pacer's first tick
    hub.tick(0.0, 0.0, 0.0, 0.0)
    assert mirror.phase_at(0.2)[:3] == ("countdown", "Get ready", pytest.approx(0.3))
    hub.on_phase(_Event("steer", t=0.5, left=5.0, text="Turn"))
    hub.on_phase(_Event("hold", t=0.6, left=3.0, text="Hold it"))
    assert mirror.phase_at(1.6) == ("hold", "Hold it", pytest.approx(2.0), pytest.approx(1.0))
    hub.tick(1.6, 0.7, 0.0, 0.78)  # the planned let-go (1.5 s) is not a cue once events pace the trial...
    hub.on_phase(_Event("let_go", t=2.4, left=5.0, text="Let go"))  # ... the event is
    record = hub.end_trial(4.0)
    assert [(c.name, c.t) for c in record.cues] == [("start", 0.5), ("let_go", 2.4), ("end", 4.0)]
    hub.on_phase(_Event("ready", left=3.0, text="Centre the wheel", trial_id=""))
    scene = hub.scene()[1]
    assert scene["kind"] == "ready" and scene["left"] == 0.0 and scene["can_confirm"] is False
    hub.confirm_ready = lambda source: source.startswith("display page")
    assert hub.ready(2) is True


def test_when_the_page_goes_away_the_operator_types_the_rest(monkeypatch):
    import protocol.display.desk as desk_module

    monkeypatch.setattr(desk_module, "RECONNECT_GRACE_S", 0.05)
    desk, hub, recorded = _desk()
    hub.connections = 1  # a page was connected, and is gone (pages == 0)
    hub.answer({"type": "rate", "code": "A", "prompt": "p", "factor": "realism", "value": 6, "answer_id": "r"})
    console = Console(io.StringIO(), io.StringIO("stability=11\nstability=3\n\n"))
    assert desk.run(console, poll_s=0.001) == {"realism": 6, "stability": 3}
    assert [(a.factor, a.rating, src) for a, src in recorded] == [("realism", 6, "page"), ("stability", 3, "console")]
    assert "outside the scale" in console.out.getvalue()


def test_when_the_page_is_gone_and_nobody_types_the_console_asks_and_keeps_what_was_given(monkeypatch):
    import protocol.display.desk as desk_module

    monkeypatch.setattr(desk_module, "RECONNECT_GRACE_S", 0.05)
    desk, hub, recorded = _desk()
    hub.connections = 1
    console = Console(io.StringIO(), io.StringIO(""))
    with pytest.raises(PromptClosed):
        desk.run(console, poll_s=0.001)
    assert "not connected" in console.out.getvalue() and recorded == []
