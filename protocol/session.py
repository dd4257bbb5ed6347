"""The session runner: one subject's session, every condition in its order, resumable after any stop.

For each condition of the subject's order: the trials of `protocol.trials` (familiarisation,
returns, locks, sweeps) through the control loop, then the ratings. The journal is the source of
truth: every event is fsynced before the runner goes on, telemetry files are written before the
`trial_ended` that names them, and the tables are derived from the journal. A session that was
interrupted (kill -9, power cut, e-stop, exception) is resumed at a trial boundary: completed and
skipped trials and given ratings are kept exactly once, an interrupted trial runs again as its next
attempt (a new telemetry file, the old one is never touched), and a changed configuration refuses
the resume.

Safety: the whole configuration is validated (laws, plant, walls, limits, wall passivity) before
the driver is opened; every trial arms a fresh supervisor (soft start) and the loop sends zero
torque on every way out; the session runs inside `zero_torque_on_exit`, which turns SIGTERM and
SIGHUP into an orderly stop with the wheel limp. A latched fault ends the trial: with a person at
the console the session waits until the operator re-arms (or aborts); with the simulated wheel and
participant the trial is marked failed and re-run as the next attempt.

Pacing: before every trial, on every wheel, a ready step (`protocol.phases.Confirmation`: a console
key, a line on stdin, the display page, or the simulated participant); then the trial's pacer
(`protocol.pacing`) moves it through its phases as things happen at the wheel, each wait with a
timeout; a trial that timed out waiting ends `incomplete` and runs again, up to max_attempts. Every
phase change goes to every listener of `self.phases` (the console, the participant's display).

Determinism: with the in-process simulated wheel a trial is a pure function of the configuration
and the seeds recorded in its `trial_started` event (fresh plant and supervisor, wheel reset to
rest at centre, simulated clock), which is what `study replay --check` verifies.
"""

from __future__ import annotations

import hashlib
import math
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from conditions.laws import make_law
from conditions.laws.base import LawInput
from conditions.metrics import profile_error
from conditions.roadwheel import RoadwheelPlant
from protocol import schedule
from protocol.clock import RealTimeClock, SimulatedClock
from protocol.console import Console
from protocol.display.desk import RatingDesk
from protocol.display.frames import summarize as display_summary
from protocol.display.frames import write_frames
from protocol.display.hub import DONE_SCREEN, DisplayHub
from protocol.display.server import DisplayServer
from protocol.handwheel.canbus import free_log_path
from protocol.handwheel.registry import CAN_DRIVERS, open_driver
from protocol.loop import ControlLoop, zero_torque_on_exit
from protocol.pacing import COMPLETED, INCOMPLETE, PacedLaw, TrialPacer, make_pacer
from protocol.participant import BEHAVIOURS, Behaviour, DriverModelParams, HandModel, Rater, derive_seed
from protocol.phases import Confirmation, Phase, PhaseBus, PhaseEvent
from protocol.progress import Progress
from protocol.ratings import Answer, PromptClosed, collect_ratings, from_config
from protocol.recorder import write_tables, write_telemetry
from protocol.safety import FaultKind, SafetySupervisor
from protocol.timing import clock_text, estimate, remaining
from protocol.trials import AutoReturnTrial, SweepTrial, Trial, build_trials
from study import provenance
from study.errors import StudyError
from study.integrity import snapshot_problem
from study.journal import RECOVERED, Journal, JournalBusy, journal_in_use, read_journal
from study.statuses import SessionStatus, TrialStatus
from study.store import (
    SessionExists,
    StudyPaths,
    check_study,
    check_subject,
    check_writable,
    create_session,
    ensure_dir,
    init_study,
    json_bytes,
    read_json,
    remove_stale_temporaries,
    session_label,
    session_status,
    sha256_file,
    update_participants,
    write_session_info,
)

OPERATOR_ESTOP = "operator e-stop"  # the reason of a trial ended by the e-stop key
REHEARSAL_DRILL = "rehearsal drill"  # the detail of the fault a rehearsal trips for the operator to re-arm
UPDATE_EVERY = 20  # ticks between console updates and key polls (50 Hz at 1 kHz)
BUS_EVERY = 1000  # ticks between bus-health updates on the console (1 s at 1 kHz)
OVERRUN_S = 0.25  # the loop runs this much past a trial's longest duration: a pacer always ends it first


@dataclass
class RunRequest:
    """What `study run` asks for (validated by `SessionRunner` before anything touches the wheel)."""

    subject: str
    session: int | str = 1
    study_dir: Path | None = None  # default data/<study name>
    handwheel: str = "sim"
    driver_options: dict[str, Any] = field(default_factory=dict)
    participant: str = "simulated"  # or "human"
    speed: float | None = 1.0  # pace of simulated wheels: x real time, None = as fast as possible
    order: list[str] | None = None  # an override of the counterbalanced order ...
    order_reason: str | None = None  # ... with its reason (required with an override)
    max_attempts: int = 3  # attempts of one trial (a fault on a simulated wheel, an incomplete trial) before it is left
    behaviour: str = "cooperative"  # the simulated participant's behaviour (protocol.participant.BEHAVIOURS)
    pilot: bool = False  # mark this session a pilot (also when the study's [study] pilot is true)
    rehearse: bool = False  # a real-rig dry run on the simulated wheel: every prompt of a real session
    can_log_format: str = "blf"  # raw CAN frame log: blf, asc or log (candump)
    display: bool = False  # serve the participant's page (`study run` turns it on for a human participant)
    display_host: str = "127.0.0.1"  # loopback unless the page is opened on another device (a tablet)
    display_port: int = 0  # 0: any free port
    display_cpus: Any = "auto"  # the display process's CPUs: "auto", "any" or CPU numbers (protocol.display.affinity)
    display_server: Any = None  # a running DisplayServer to show this session on (the demo's, for every subject)


@dataclass
class SessionPlan:
    """A session's fixed choices, from its `session_started` event."""

    order: list[str]
    codes: dict[str, str]  # condition id -> code shown
    seed: int
    slot: Any = None


@dataclass(frozen=True)
class TrialSlot:
    """One trial's place in the session: its condition and the code shown, the block, and its number of the total."""

    condition: str
    code: str  # the condition's neutral code, as shown to the subject
    block: int  # the condition's position in the order, from 1
    trial: Trial
    index: int  # the trial's number in the whole session, from 1
    total: int  # trials in the whole session


class OperatorAbort(Exception):
    """The operator aborted the session."""


def utc_iso(t: float | None = None) -> str:
    when = datetime.now(timezone.utc) if t is None else datetime.fromtimestamp(t, timezone.utc)
    return when.isoformat(timespec="microseconds")


def trial_seed(session_seed: int, condition: str, trial_id: str, attempt: int) -> int:
    """The seed of one trial attempt (its participant's tremor and anything else random)."""
    return derive_seed(session_seed, condition, trial_id, attempt)


def reference_torque(law, columns: Mapping[str, np.ndarray], speed_mps: float) -> np.ndarray:
    """A law's torque evaluated on recorded motion (theta, omega and the measured roadwheel current)."""
    torque = law.torque
    return np.array([
        torque(LawInput(th, om, cu, speed_mps)) if th == th else math.nan
        for th, om, cu in zip(columns["theta"].tolist(), columns["omega"].tolist(),
                              columns["current_measured"].tolist())
    ])  # fmt: skip


class Setup:
    """Everything built from a validated configuration: laws, plant parameters, limits, trials."""

    def __init__(self, config) -> None:
        self.config = config
        self.mapping = config.to_mapping()
        self.plant_params = config.plant_params()
        self.dt = float(self.plant_params.dt)
        self.limits = config.safety_limits()
        self.laws = {cid: config.make_law(cid) for cid in config.conditions.ids}
        self.speed_mps = config.speed_mps
        self.lock_angle = math.radians(config.lock_angle_deg)
        self.steering_ratio = float(self.plant_params.roadwheel.steering_ratio)
        self.trials = build_trials(self.mapping["trials"], self.lock_angle)
        self.pacing = config.trials.pacing
        self.factors, self.scale, self.allow_change = from_config(self.mapping["ratings"])
        self._reference = None

    @property
    def reference(self):
        """The hydraulic-power-steering reference law (what 'realistic' is measured against)."""
        if self._reference is None:
            self._reference = make_law("hps", None, walls=self.config.wall_params())
        return self._reference

    def plant(self):
        return RoadwheelPlant(self.plant_params)

    def supervisor(self, on_fault=None):
        return SafetySupervisor(self.limits, self.dt, on_fault=on_fault)

    def clock(self, realtime: bool, speed: float | None):
        return RealTimeClock(self.dt) if realtime else SimulatedClock(self.dt, speed=speed)

    def pacer(self, trial: Trial, **kwargs) -> TrialPacer:
        """A fresh pacer for one attempt of the trial (protocol.pacing)."""
        return make_pacer(trial, self.pacing, self.plant_params.handwheel, self.dt, **kwargs)

    def run_trial(self, driver, condition: str, trial: Trial, seed: int, clock, *, on_fault=None, watch=None,
                  supervisor=None, estop_requested=None, pacer: TrialPacer | None = None,
                  behaviour: Behaviour | None = None, publish=None):
        """One trial attempt through the control loop: (telemetry, supervisor).

        A fresh plant and supervisor (unless one is given), the wheel reset to rest at centre
        where it can be, the simulated participant's hand on a simulated wheel, soft-start
        arming, the trial's pacer (a fresh one unless given) stepped each tick and its target
        recorded, and the drive disarmed again at the end. The run ends when the pacer finishes,
        the supervisor latches or `watch(ctx)` (the console's hook) returns True. `estop_requested()` is asked right after arming: an e-stop pressed while
        the drive was arming (which the arming would otherwise clear) latches again before the
        first tick. `publish(t, theta, omega, target)` (the participant display's latest-state
        slot) is called every tick and only stores. With a simulated wheel and clock this is a pure
        function of (configuration, condition, trial, seed): replay relies on it.
        """
        supervisor = supervisor if supervisor is not None else self.supervisor(on_fault)
        pacer = pacer if pacer is not None else self.pacer(trial, behaviour=behaviour)
        driver.reset(0.0, 0.0, t=0.0)  # a simulated wheel at rest at centre, no hand torque carried over
        if driver.simulated:
            driver.attach_hand(HandModel(DriverModelParams(), pacer.plan, seed=seed, duration_s=trial.duration_s,
                                         dt=self.dt))
        law = self.laws[condition]
        if isinstance(trial, AutoReturnTrial):
            law = PacedLaw(law, pacer)  # the motor positions the wheel itself, then hands it to the law
        loop = ControlLoop(driver, self.plant(), law, supervisor, clock, speed_mps=self.speed_mps)
        step = pacer.step

        def on_tick(ctx) -> bool:
            finished = step(ctx.t, ctx.state, ctx.tau_cmd)
            ctx.target = pacer.target
            if publish is not None:
                state = ctx.state
                if state is not None:
                    publish(ctx.t, state.theta, state.omega, ctx.target)
            if finished:
                return True
            if watch is not None and watch(ctx):
                return True
            return supervisor.latched is not None

        driver.arm()
        supervisor.arm(0.0)
        if estop_requested is not None and estop_requested():
            supervisor.estop(0.0, "operator e-stop key (pressed while arming)")
        try:
            telemetry = loop.run(trial.duration_s + OVERRUN_S, on_tick=on_tick)
        finally:
            driver.disarm()  # the power stage is off between trials: the wheel is limp while people talk
            if driver.simulated:
                driver.attach_hand(None)
        return telemetry, supervisor

    def summarize(self, trial: Trial, columns: Mapping[str, np.ndarray]) -> dict:
        """The trial's measures (conditions.metrics, as in metrics.tsv), plus the sweeps' distance from HPS."""
        summary = trial.summarize(columns, self.lock_angle, steering_ratio=self.steering_ratio)
        if isinstance(trial, SweepTrial):
            ref = reference_torque(self.reference, columns, self.speed_mps)
            summary["hps_profile_error"] = profile_error(columns["tau_law"], ref)
        return summary


#: The rater's inputs (protocol.participant.felt_scores): (trial type, summary key, factor to its unit).
RATER_INPUTS = {
    "profile_error": ("sweep", "hps_profile_error", 1.0),
    "residual_deg": ("return", "residual_angle_rad", 180.0 / math.pi),
    "return_time_s": ("return", "return_time_s", 1.0),
    "overshoot_deg": ("return", "overshoot_rad", 180.0 / math.pi),
    "oscillations": ("return", "oscillations", 1.0),
    "wall_stiffness": ("lock", "wall_stiffness_nm_per_rad", 1.0),
}


def rater_measures(summaries: list[tuple[str, dict]]) -> dict[str, list[float]]:
    """The rater's inputs from a condition's (trial_type, summary) pairs: one value per trial of the type."""
    out: dict[str, list[float]] = {k: [] for k in RATER_INPUTS}
    for kind, s in summaries:
        for name, (trial_type, key, factor) in RATER_INPUTS.items():
            if kind == trial_type:
                value = s.get(key)
                out[name].append(math.nan if value is None else float(value) * factor)
    return out


class SessionRunner:
    """Runs (or resumes) one subject's session; `run()` returns the exit status (0 = completed)."""

    def __init__(self, request: RunRequest, console: Console, config: Any) -> None:
        """`config` is the validated study.config.StudyConfig, built by the caller (protocol never imports it)."""
        self.request = request
        self.console = console
        if request.participant not in ("human", "simulated"):
            raise StudyError(f"--participant must be human or simulated, got {request.participant!r}")
        if request.speed is not None and not (math.isfinite(request.speed) and request.speed > 0):
            raise StudyError(f"--speed must be a positive factor or 'max', got {request.speed!r}")
        check_subject(request.subject)
        session_label(request.session)
        self.config = config
        try:
            self.setup = Setup(self.config)  # the laws, plant, walls and limits: all checked before the wheel
        except ImportError as exc:  # pragma: no cover - a broken installation
            raise StudyError(f"the installation is incomplete: {exc}") from None
        ids = list(self.config.conditions.ids)
        if request.order is not None:
            if sorted(request.order) != sorted(ids):
                raise StudyError(f"--order must list each condition once ({', '.join(ids)}), "
                                 f"got {','.join(request.order)}")
            if not (request.order_reason or "").strip():
                raise StudyError("--order needs --order-reason: an override of the counterbalanced order is "
                                 "recorded with its reason")
        elif request.order_reason:
            raise StudyError("--order-reason is only used with --order")
        if request.behaviour not in BEHAVIOURS:
            raise StudyError(f"--behaviour must be one of {', '.join(BEHAVIOURS)}, got {request.behaviour!r}")
        if request.behaviour != "cooperative" and request.participant != "simulated":
            raise StudyError("--behaviour describes the simulated participant: use it with --participant simulated")
        if request.rehearse and (request.handwheel != "sim" or request.participant != "human"):
            raise StudyError("--rehearse is the operator's dry run of a real session on the simulated wheel: "
                             "use it with --handwheel sim and --participant human (the defaults)")
        self.behaviour = BEHAVIOURS[request.behaviour]
        self.pilot = bool(request.pilot or request.rehearse or self.config.study.pilot)
        self.phases = PhaseBus([console])  # the console hears every phase; the participant's display joins here
        self.confirmation = Confirmation()  # "ready": a console key, a line on stdin or the display page
        self._drilled = False  # a rehearsal trips one fault, once, for the operator to re-arm
        study_dir = Path(request.study_dir) if request.study_dir else Path("data") / self.config.study.name
        self.study = StudyPaths(study_dir)
        self.paths = self.study.session(request.subject, request.session)
        self.simulated_participant = request.participant == "simulated"
        self.journal = None
        self._held_events: list[dict] | None = []  # None once the session journal takes them
        self._journal_lock = threading.Lock()
        self.driver = None
        self.realtime = False
        self.display_on = bool(request.display) or request.display_server is not None
        port = request.display_port
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise StudyError(f"--display-port must be a port number from 0 to 65535, got {port!r}")
        if not isinstance(request.display_host, str) or not request.display_host.strip():
            raise StudyError("--display-host must be a host name or address, e.g. 127.0.0.1")
        self.display: DisplayServer | None = None
        self.hub: DisplayHub | None = None

    # ------------------------------------------------------------------ journal helpers
    def log(self, event: str, **fields: Any) -> dict:
        with self._journal_lock:  # the CAN driver reports from its receive thread too
            return self.journal.append({"event": event, **fields})

    def _driver_event(self, event: dict) -> None:
        """A driver's own report (rejected frames, bus errors, a refused arm) into the session journal.

        Reports made while the driver is opened and checked, before the session may write, are held
        and journalled once the session has started or resumed.
        """
        with self._journal_lock:
            if self._held_events is not None:  # the session has not started or resumed yet
                self._held_events.append(dict(event))
                return
        fields = {k: v for k, v in event.items() if k != "event"}
        self.data(str(event.get("event", "driver_event")), **fields)

    def _flush_driver_events(self) -> None:
        with self._journal_lock:
            held, self._held_events = self._held_events or [], None
        for event in held:
            self._driver_event(event)

    def _journal_raw_log(self) -> None:
        """The raw CAN log's SHA-256, once the driver has closed it (a file_written event)."""
        path = self.driver.raw_log_path
        if path is None or not Path(path).is_file():
            return
        try:
            self.log("file_written", file=str(Path(path).relative_to(self.paths.dir)), sha256=sha256_file(path))
        except (StudyError, OSError, ValueError):
            pass  # the journal closed on a write failure, or the log lies elsewhere: nothing to record

    def data(self, event: str, **fields: Any) -> dict:
        """A data event, marked simulated when the wheel or the participant is."""
        return self.log(event, **fields, simulated=self.simulated)

    # ------------------------------------------------------------------ the session
    def run(self) -> int:
        """The order of writes (docs/safety.md): nothing durable before the driver is open and checked
        and the session's lock is held; on every way out the derived tables are rewritten."""
        status = session_status(self.paths)
        if status.finished:
            if derived_files_stale(self.paths) or snapshot_stale(self.paths, status):  # it ended just before
                # its tables or session.json were written: finish them
                settle(self.study, self.paths, status)
            create_session(self.study, self.paths.subject, self.paths.session)  # refuses in one sentence
        check_writable(self.study.dir, self.study.dataset_description, self.study.ledger, self.paths.dir.parent,
                       self.paths.dir, self.paths.telemetry_dir, self.paths.journal, self.paths.session_json)
        self.driver = self._open_driver()
        try:
            self.simulated = bool(self.driver.simulated or self.simulated_participant)
            self.realtime = not self.driver.lockstep  # a free-running device is paced by the wall clock
            if self.simulated_participant and not self.driver.simulated:
                raise StudyError("--participant simulated needs a simulated handwheel: a real wheel is held by a person")
            if self.realtime and self.request.speed != 1.0:
                raise StudyError("--speed only paces a simulated handwheel stepped in lockstep; this one runs in real time")
            if status is SessionStatus.INTERRUPTED and journal_in_use(self.paths.journal):
                raise StudyError(f"{self.paths.subject} {self.paths.session} is being run by another `study run`; "
                                 "nothing was written by this one")
            started = None if status is SessionStatus.NEW else self._check_resumable()
            check_study(self.study.dir, self.config.study.name)  # a folder of another study: refused, unwritten
            self._open_display()  # before anything durable: an address in use refuses the run in one sentence
            self.driver.connect()  # opened and checked (a CAN bus that will not open stops here, nothing written)
            self.journal = self._lock(status)  # the session's lock, before anything of the session is written
            init_study(self.study.dir, name=self.config.study.name, description=self.config.study.description,
                       pilot=self.config.study.pilot, simulated=self.simulated)
            if status is SessionStatus.NEW:
                plan, done = self._start()
            else:
                plan, done = self._resume(started)
            return self._run_conditions(plan, done)
        finally:
            try:
                self.driver.close()  # zero torque, disarm, release the bus (a CAN driver journals its counters)
            finally:
                if self.hub is not None:
                    self.hub.on_lost = None  # a display that ends from here on is this session's no more
                if self.display is not None and self.request.display_server is None:
                    self.display.stop()
                if self.journal is not None:
                    self._journal_raw_log()
                    self._close_journal()

    def _lock(self, status: SessionStatus) -> Journal:
        """The session's journal, locked: created (new) or recovered (resume); a second runner is refused.

        Under the lock the status is read again: a run of the same session started at the same
        moment may have started (or even finished) it meanwhile, and this one then writes nothing.
        Then the temporary files a killed writer left in the session's folders are removed.
        """
        where = f"{self.paths.subject} {self.paths.session}"
        if status is SessionStatus.NEW:
            try:
                create_session(self.study, self.paths.subject, self.paths.session)
                journal = Journal(self.paths.journal)
            except SessionExists as exc:
                raise StudyError(f"{where} was started by another `study run` at the same moment ({exc.status} now); "
                                 "nothing was written by this one") from None
            except JournalBusy:
                raise StudyError(f"{where} is being run by another `study run`; nothing was written by this one") \
                    from None
        else:
            journal = Journal.open_for_resume(self.paths.journal)
        try:
            # a journal whose only event is the recovery of a first write cut short is still a new session
            events = [e for e in read_journal(self.paths.journal).events if e["event"] != RECOVERED]
            now = session_status(self.paths) if events or status is not SessionStatus.NEW else SessionStatus.NEW
            if now != status:
                what = "started" if status is SessionStatus.NEW else now
                raise StudyError(f"{where} was {what} by another `study run` at the same moment; nothing was "
                                 "written by this one (run it again to resume it)")
            for folder in (self.paths.dir, self.paths.telemetry_dir):
                remove_stale_temporaries(folder)
        except BaseException:
            journal.close()
            raise
        return journal

    def _close_journal(self) -> None:
        """Rewrite the tables from the journal (on every way out: an answer journalled is in ratings.tsv), then close."""
        try:
            if self.paths.journal.exists():
                self._tables()
        except StudyError:
            pass  # e.g. the disk is full: the journal keeps every event and the next run derives the tables
        finally:
            self.journal.close()

    def _open_display(self) -> None:
        """The participant's page (served by a process of its own), its address told to the operator."""
        if not self.display_on:
            return
        server = self.request.display_server
        if server is None:
            server = DisplayServer(DisplayHub(self.config.display), self.request.display_host,
                                   self.request.display_port, cpus=self.request.display_cpus).start()
        self.display, self.hub = server, server.hub
        self.hub.on_lost = self._display_lost  # its process may die: the session goes on, and says so
        self.phases.add(self.hub)  # the page hears every phase change
        self.hub.confirm_ready = self.confirmation.confirm  # and its "I'm ready" answers the ready step
        self.console.status.display_url = server.url()
        self.console.say(f"Participant's screen: open {server.url()} full-screen on the participant's "
                         "monitor or tablet (the key in it is this session's own).")
        if self.hub.lost is not None:
            self._display_lost(self.hub.lost)

    def _display_lost(self, why: str) -> None:
        """The display's process ended (told from its link's thread): said, and journalled as display_lost."""
        self.console.status.display_url = "lost: the session goes on without it"
        self.console.say(f"Participant's screen: {why}.")
        self._driver_event({"event": "display_lost", "reason": why})  # held until the journal is open

    def _open_driver(self):
        options = dict(self.request.driver_options)
        options.setdefault("params", self.setup.plant_params.handwheel)
        options.setdefault("dt", self.setup.dt)
        if self.request.handwheel in CAN_DRIVERS:
            options.setdefault("log_path", free_log_path(self.paths.can_log_file(self.request.can_log_format)))
            options.setdefault("journal", self._driver_event)
        if self.request.handwheel in self.config.handwheel:  # the drive's [handwheel.<name>] table of study.toml
            options.setdefault(self.request.handwheel, self.config.handwheel[self.request.handwheel])
        return open_driver(self.request.handwheel, options)

    def _start(self) -> tuple[SessionPlan, Progress]:
        """A new session, under its lock: ledger slot, session.json, then session_started with its digest."""
        cfg = self.config
        assignment = schedule.assign(self.study, self.paths.subject, self.paths.session,
                                     conditions=list(cfg.conditions.ids), study_seed=cfg.study.seed,
                                     order=self.request.order, reason=self.request.order_reason)
        codes = schedule.condition_codes(list(cfg.conditions.ids), list(cfg.conditions.codes), assignment.seed,
                                         cfg.conditions.code_assignment)
        plan = SessionPlan(list(assignment.order), codes, int(assignment.seed), getattr(assignment, "slot", None))
        digest = self._write_snapshot(plan)
        self.data("session_started", subject=self.paths.subject, session=self.paths.session,
                  config_sha256=cfg.sha256, seed=plan.seed, order=plan.order, codes=plan.codes, slot=plan.slot,
                  simulated_handwheel=bool(self.driver.simulated), simulated_participant=self.simulated_participant,
                  participant=self.request.participant, driver=self.request.handwheel, attempt=1,
                  pilot=self.pilot, rehearsal=self.request.rehearse,
                  behaviour=self.request.behaviour if self.simulated_participant else None,
                  session_json_sha256=digest)
        if self.request.order is not None:
            self.data("order_override", order=plan.order, reason=self.request.order_reason)
        self.console.say(f"{self.paths.subject} {self.paths.session}: new session, order "
                         f"{' '.join(plan.codes[c] for c in plan.order)} (codes as shown to the subject).")
        return plan, Progress()

    def _write_snapshot(self, plan: SessionPlan) -> str:
        """session.json (provenance and the runner's fields, status interrupted); returns its SHA-256."""
        info = provenance.collect(self.config, self.driver.settings(), simulated_handwheel=bool(self.driver.simulated),
                                  simulated_participant=self.simulated_participant, session_seed=plan.seed)
        info.update(self._session_fields(plan, SessionStatus.INTERRUPTED))
        return write_session_info(self.paths, info)

    def _session_fields(self, plan: SessionPlan, status: str) -> dict:
        return {
            "participant_id": self.paths.subject,
            "session": self.paths.session,
            "status": status,
            "order": plan.order,
            "codes": plan.codes,
            "seed": plan.seed,
            "slot": plan.slot,
            "participant": self.request.participant,
            "simulated_handwheel": bool(self.driver.simulated),
            "simulated_participant": self.simulated_participant,
            "simulated": self.simulated,
            "pilot": self.pilot,
            "rehearsal": self.request.rehearse,
            "behaviour": self.request.behaviour if self.simulated_participant else None,
        }

    def _check_resumable(self) -> dict[str, Any]:
        """Every precondition of resuming *and completing* the session, checked before anything is written.

        The journal's session_started against this run (configuration, participant, handwheel,
        order), session.json against the journal, and the ledger's slot that completing confirms.
        """
        where = f"{self.paths.subject} {self.paths.session}"
        state = read_journal(self.paths.journal)
        started = next((e for e in state.events if e["event"] == "session_started"), None)
        if started is None:
            raise StudyError(f"{self.paths.journal} has no session_started event, so the session cannot be resumed")
        missing = [k for k in ("config_sha256", "order", "codes", "seed") if k not in started]
        if missing:
            raise StudyError(f"the session_started event of {self.paths.journal} lacks {', '.join(missing)}, so the "
                             "session cannot be resumed")
        if started["config_sha256"] != self.config.sha256:
            raise StudyError(
                f"{where} was started with another configuration "
                f"(sha256 {started['config_sha256'][:12]}, now {self.config.sha256[:12]}); resume it with the "
                "configuration it started with (its text is in session.json)"
            )
        if bool(started.get("simulated_participant")) != self.simulated_participant:
            raise StudyError(f"{where} was started with --participant {started.get('participant')}; resume it the same way")
        if started.get("driver") not in (None, self.request.handwheel):
            raise StudyError(f"{where} was started with --handwheel {started['driver']}; resume it on the same handwheel")
        was_simulated = started.get("simulated_handwheel")
        if was_simulated is not None and bool(was_simulated) != bool(self.driver.simulated):
            kind = "a simulated" if was_simulated else "a real"
            raise StudyError(f"{where} was started on {kind} handwheel; resume it "
                             "on the same kind (a session never mixes real and simulated trials)")
        if self.request.order is not None and list(self.request.order) != list(started["order"]):
            raise StudyError("--order cannot change the order of a session that has started; it keeps "
                             f"{','.join(started['order'])}")
        if self.paths.session_json.exists():
            found = snapshot_problem(read_json(self.paths.session_json), state.events)
            if found:
                raise StudyError(f"{where} cannot be resumed: its {found}; restore its session.json from a backup")
        self._check_ledger(where)
        return {"started": started, "before": state}

    def _check_ledger(self, where: str) -> None:
        """Completing confirms the session's ledger slot: a ledger without it is refused now, not after the trials."""
        state = schedule.read_ledger(self.study)
        if state is None:
            raise StudyError(f"{where} cannot be resumed: the counterbalancing ledger {self.study.ledger} is missing "
                             "or empty, so the session could never be completed; restore the ledger from a backup")
        entry = state.sessions.get((self.paths.subject, self.paths.session))
        if entry is None:
            raise StudyError(f"{where} cannot be resumed: the counterbalancing ledger {self.study.ledger} holds no "
                             "assignment for it, so it could never be completed; restore the ledger from a backup")

    def _resume(self, checked: dict[str, Any]) -> tuple[SessionPlan, Progress]:
        started, state = checked["started"], checked["before"]  # the journal as it was before any recovery
        done = Progress.from_events(read_journal(self.paths.journal).events)
        plan = SessionPlan(list(started["order"]), dict(started["codes"]), int(started["seed"]), started.get("slot"))
        if not self.paths.session_json.exists():  # stopped between the journal and the snapshot: written again
            digest = self._write_snapshot(plan)
            self.log("file_written", file="session.json", sha256=digest)
        self.data("session_resumed", from_seq=state.last_seq, config_sha256=self.config.sha256,
                  truncated_tail=state.truncated_tail, bad_lines=state.bad_lines)
        self.console.say(f"{self.paths.subject} {self.paths.session}: resuming after {done.n_finished} finished "
                         "trials.")
        return plan, done

    def _run_conditions(self, plan: SessionPlan, done: Progress) -> int:
        total = len(plan.order) * len(self.setup.trials)
        index = 0
        status = self.console.status
        status.subject, status.session = self.paths.subject, self.paths.session
        status.span_deg = self.config.lock_angle_deg + 15.0
        status.simulated_wheel, status.simulated_participant = bool(self.driver.simulated), self.simulated_participant
        status.rehearsal, status.pilot = self.request.rehearse, self.pilot
        status.torque_limit_nm = float(self.setup.limits.max_torque_nm)
        status.driver = self.request.handwheel
        if status.banners():  # said once in words too, for a plain terminal or a transcript
            self.console.say(" | ".join(status.banners()))
        self._announce_estimate(plan, done)
        try:
            with zero_torque_on_exit(self.driver):
                self._flush_driver_events()  # what the driver reported while it was opened, before the journal
                status.drive = "connected"
                # what only a connected driver knows (the raw log's path, the device's heartbeat)
                self.log("driver_connected", settings=self.driver.settings())
                if self.display is not None:
                    self.log("display_started", host=self.display.host, port=self.display.port,
                             cpus=self.display.cpus, settings=self.config.display.to_mapping())
                for block, condition in enumerate(plan.order, start=1):
                    code = plan.codes[condition]
                    finished = done.trials.setdefault(condition, set())
                    summaries = done.summaries.setdefault(condition, {})
                    for trial in self.setup.trials:
                        index += 1
                        if trial.trial_id in finished:
                            continue
                        self._show_progress(plan, done, condition)
                        slot = TrialSlot(condition, code, block, trial, index, total)
                        outcome, summary = self._run_until_done(plan, done, slot)
                        if outcome.done:
                            finished.add(trial.trial_id)
                            if outcome is TrialStatus.COMPLETED:
                                summaries[trial.trial_id] = (trial.trial_type, summary)
                    self._show_progress(plan, done, condition)
                    self.phases.on_phase(PhaseEvent(Phase.RATING, "", code, "Rate this steering feel", 0.0))
                    self._ratings(plan, condition, code, done.ratings.setdefault(condition, {}),
                                  list(summaries.values()))
                    self.phases.on_phase(PhaseEvent(Phase.REST, "", code, "Rest: the wheel is limp", 0.0))
        except OperatorAbort as exc:
            self.phases.on_phase(PhaseEvent(Phase.DONE, "", "", "The session has ended", 0.0))
            self._finish(plan, SessionStatus.ABORTED, str(exc))
            return 1
        self.phases.on_phase(PhaseEvent(Phase.DONE, "", "", "The session has ended. Thank you!", 0.0))
        self._finish(plan, SessionStatus.COMPLETED)
        return 0

    def _announce_estimate(self, plan: SessionPlan, done: Progress) -> None:
        """The session's expected duration from the configuration, before anything moves."""
        setup = self.setup
        full = estimate(setup.trials, len(plan.order), len(setup.factors))
        left, _ = remaining(setup.trials, plan.order, done.trials, done.ratings, len(setup.factors))
        self._clock0 = time.monotonic()
        self.console.say(f"Estimated duration {clock_text(full.total_s)} (trials {clock_text(full.trials_s)}, "
                         f"ready steps {clock_text(full.ready_s)}, ratings {clock_text(full.ratings_s)}, breaks "
                         f"{clock_text(full.breaks_s)})" + (f"; {clock_text(left)} left to run" if left < full.total_s
                                                             else "") + ".")

    def _show_progress(self, plan: SessionPlan, done: Progress, condition: str) -> None:
        """Elapsed and remaining for the session and the present condition, on the console."""
        left, per = remaining(self.setup.trials, plan.order, done.trials, done.ratings, len(self.setup.factors))
        s = self.console.status
        s.session_elapsed_s = time.monotonic() - self._clock0
        s.session_left_s, s.condition_left_s = left, per[condition]
        s.condition_index, s.condition_count = plan.order.index(condition) + 1, len(plan.order)

    def _run_until_done(self, plan: SessionPlan, done: Progress, slot: TrialSlot) -> tuple[TrialStatus, dict]:
        condition, trial = slot.condition, slot.trial
        attempts = done.attempts
        key = (condition, trial.trial_id)
        failures = 0
        while True:
            attempt = attempts.get(key, 0) + 1
            while self.paths.telemetry_file(condition, trial.trial_id, attempt).exists():
                attempt += 1  # a file the journal does not account for (an unreadable line): never reuse it
            status, reason, summary = self._run_trial(plan, slot, attempt)
            if status is TrialStatus.DECLINED:  # the operator did not start it: no attempt was made
                self._paused()
                continue
            attempts[key] = attempt
            if status.done:
                return status, summary
            if status in (TrialStatus.FAILED, TrialStatus.INCOMPLETE):
                failures += 1
                alone = status is TrialStatus.INCOMPLETE or self._retries_alone
                if failures >= self.request.max_attempts and alone:
                    self.console.say(f"    {trial.trial_id} ended {status} {failures} times; it is left {status}.")
                    return status, summary
                if alone:
                    continue
                self._wait_for_rearm(reason)
            elif status is TrialStatus.PAUSED:
                self._paused()
            elif status is TrialStatus.ABORTED:
                raise OperatorAbort(reason)

    def _run_trial(self, plan: SessionPlan, slot: TrialSlot, attempt: int) -> tuple[TrialStatus, str, dict]:
        condition, code, block, trial, index, total = (slot.condition, slot.code, slot.block, slot.trial, slot.index,
                                                       slot.total)
        seed = trial_seed(plan.seed, condition, trial.trial_id, attempt)
        console = self.console
        driver = self.driver
        hub = self.hub
        console.begin_trial(code, trial.trial_id, index, total, trial.instruction, trial.duration_s)
        if self._ready(code, trial) is None:
            return TrialStatus.DECLINED, "the operator did not start the trial", {}
        self.data("trial_started", condition=condition, code=code, block=block, trial_id=trial.trial_id,
                  trial_type=trial.trial_type, target=trial.target, attempt=attempt, seed=seed,
                  duration_s=trial.duration_s)
        console.status.state = "running"
        if hub is not None:
            hub.begin_trial(trial, code=code, attempt=attempt, index=index, count=total,
                            lock_deg=self.config.lock_angle_deg)
        faults: list = []

        def on_fault(event) -> None:
            faults.append(event)
            self.data("fault", t=event.t, kind=str(getattr(event.kind, "value", event.kind)), detail=event.detail,
                      condition=condition, trial_id=trial.trial_id, attempt=attempt)

        action: list[str] = []
        supervisor = self.setup.supervisor(on_fault)
        pacer = self.setup.pacer(trial, code=code, listener=self.phases, behaviour=self.behaviour)
        seen: list = []  # the loop's tick context (one object, updated in place) once a tick has run
        drill_at = self._drill_time(trial)
        drilled: list[float] = []
        on_bus = bool(driver.stats())  # a driver with a bus reports its counters: the console shows its health

        def watch(ctx) -> bool:
            """Console updates and operator keys, 50 times a second."""
            if not seen:
                seen.append(ctx)
            if ctx.t >= drill_at and not drilled and supervisor.latched is None:
                drilled.append(ctx.t)
                supervisor.trip(ctx.t, FaultKind.STALE_STATUS, f"{REHEARSAL_DRILL}: the status frames stopped")
            if ctx.index % UPDATE_EVERY:
                return False
            if on_bus and ctx.index % BUS_EVERY == 0:
                console.bus(driver.stats(), driver.bus_state, ctx.t)
            state = ctx.state
            if state is not None:
                console.update(ctx.t, state.theta, ctx.tau_cmd, ctx.target, pacer.phase, pacer.time_left(ctx.t))
            key = console.poll_key()
            if key is None:
                return bool(action)  # an e-stop from the key reader's thread ends the trial too
            action.append(key)
            if key == "estop":
                supervisor.estop(ctx.t, "operator e-stop key")
            return True

        def estop_now() -> None:
            """The e-stop key, from the key reader's thread: latch at once (effective by the next tick)."""
            action.append("estop")
            supervisor.estop(seen[0].t if seen else 0.0, "operator e-stop key")

        clock = self.setup.clock(self.realtime, self.request.speed)
        console.estop_hook = estop_now
        console.status.drive = "armed"
        try:
            telemetry, _ = self.setup.run_trial(driver, condition, trial, seed, clock, supervisor=supervisor,
                                                watch=watch, estop_requested=lambda: "estop" in action,
                                                pacer=pacer, publish=None if hub is None else hub.tick)
        finally:
            console.estop_hook = None
            console.status.drive = "limp"
            shown = hub.end_trial(seen[0].t if seen else 0.0) if hub is not None else None
        if drilled:
            self._drilled = True
        columns = telemetry.to_columns()
        status, reason = TrialStatus.COMPLETED, ""
        if action:
            status, reason = self._operator_action(action[0], trial)
        elif supervisor.latched is not None:
            fault = supervisor.latched
            status, reason = TrialStatus.FAILED, f"{getattr(fault.kind, 'value', fault.kind)}: {fault.detail}"
        elif not pacer.finished:
            status, reason = TrialStatus.FAILED, "the trial ended early"
        elif pacer.outcome != COMPLETED:
            status, reason = TrialStatus.INCOMPLETE, INCOMPLETE[pacer.outcome]
        rel = self.paths.telemetry_file(condition, trial.trial_id, attempt)
        written = write_telemetry(rel, columns, {
            "participant_id": self.paths.subject, "session": self.paths.session, "condition": condition,
            "code": code, "trial_id": trial.trial_id, "trial_type": trial.trial_type, "attempt": attempt,
            "seed": seed, "dt": self.setup.dt, "simulated": self.simulated, "status": status,
        })  # fmt: skip
        summary = self.setup.summarize(trial, columns) if status is TrialStatus.COMPLETED and telemetry.n else {}
        stats = telemetry.summary()
        journal_status = status.journaled
        shown_fields = {} if shown is None else self._display_record(shown, condition, code, trial, attempt)
        self.data("trial_ended", condition=condition, trial_id=trial.trial_id, attempt=attempt,
                  status=journal_status, reason=reason or None,
                  telemetry=str(rel.relative_to(self.paths.dir)), telemetry_sha256=sha256_file(written),
                  n_samples=stats["n_samples"],
                  overruns=stats["overruns"], lateness_p99_us=stats["lateness_p99_us"], summary=summary,
                  pacing=pacer.record(), **shown_fields)
        console.end_trial(journal_status, reason)
        if status is TrialStatus.FAILED and supervisor.latched is not None:  # after the outcome: the banner last
            fault = supervisor.latched
            console.fault(str(getattr(fault.kind, "value", fault.kind)), fault.detail, estop=reason == OPERATOR_ESTOP)
        self.phases.on_phase(PhaseEvent(Phase.REST, trial.trial_id, code, "Rest: the wheel is limp", 0.0))
        self._tables()
        return status, reason, summary

    def _display_record(self, shown, condition: str, code: str, trial: Trial, attempt: int) -> dict:
        """The cues journalled, the page's frames written: the display fields of trial_ended."""
        audio = self.config.display.audio
        for cue in shown.cues:
            self.data("cue", condition=condition, trial_id=trial.trial_id, attempt=attempt, cue=cue.name, t=cue.t,
                      at=utc_iso(cue.wall), audio=audio)
        fields: dict[str, Any] = {"display": display_summary(shown)}
        if shown.frames:
            path = write_frames(self.paths.display_file(condition, trial.trial_id, attempt), shown, {
                "participant_id": self.paths.subject, "session": self.paths.session, "condition": condition,
                "code": code, "trial_id": trial.trial_id, "attempt": attempt, "simulated": self.simulated,
            })  # fmt: skip
            fields["display_frames"] = str(path.relative_to(self.paths.dir))
            fields["display_frames_sha256"] = sha256_file(path)
        return fields

    @property
    def _retries_alone(self) -> bool:
        """A faulted trial runs again by itself only with nobody at the console: simulated wheel and participant."""
        return bool(self.driver.simulated) and self.simulated_participant and not self.request.rehearse

    def _drill_time(self, trial: Trial) -> float:
        """The trial time a rehearsal trips its one fault drill (just after the countdown of the first trial it runs)."""
        if not self.request.rehearse or self._drilled:
            return math.inf
        return trial.countdown_s + 0.1

    def _ready(self, code: str, trial: Trial) -> str | None:
        """The ready step before every trial, on every wheel: who confirmed, or None (the operator declined)."""
        hands_off = isinstance(trial, AutoReturnTrial)
        ask = ("Hands off the wheel? The motor will turn it by itself" if hands_off
               else "Ready? The subject has centred the wheel")
        self.phases.on_phase(PhaseEvent(Phase.READY, trial.trial_id, code,
                                        ("Take your hands off the wheel. " if hands_off else "Centre the wheel. ")
                                        + trial.instruction + " Say when you are ready.", 0.0))
        reminder = self.setup.pacing.ready_reminder_s

        def remind(waited: float) -> None:
            self.data("ready_reminder", trial_id=trial.trial_id, waited_s=round(waited, 3))
            self.console.say(f"    still waiting for 'ready' after {waited:.0f} s ({trial.trial_id}).")

        if self.simulated_participant and not self.request.rehearse:
            waited = self.behaviour.ready_after_s  # simulated time: nothing sleeps, the journal says how long
            if waited > reminder:
                remind(reminder)
            self.data("ready", trial_id=trial.trial_id, source="simulated participant", waited_s=waited)
            return "simulated participant"
        started = time.monotonic()
        source = self.console.wait_ready(self.confirmation, f"{ask}. Start the trial", reminder, remind,
                                         others=self.hub is not None)
        if source is not None:
            self.data("ready", trial_id=trial.trial_id, source=source, waited_s=round(time.monotonic() - started, 3))
        return source

    def _operator_action(self, key: str, trial: Trial) -> tuple[TrialStatus, str]:
        if key == "estop":
            self.driver.estop()  # latch the device too, until the next arm
            self.data("estop", trial_id=trial.trial_id, reason="operator e-stop key")
            return TrialStatus.FAILED, OPERATOR_ESTOP
        if key == "pause":
            return TrialStatus.PAUSED, "paused by the operator"
        if key == "skip":
            while True:
                reason = self.console.ask("Reason for skipping this trial: ")
                if reason is None:
                    return TrialStatus.SKIPPED, "skipped by the operator (no reason given: input ended)"
                if reason.strip():
                    return TrialStatus.SKIPPED, reason.strip()
                self.console.say("A reason is required to skip a trial.")
        return TrialStatus.ABORTED, "aborted by the operator"

    def _paused(self) -> None:
        self.data("pause")
        answer = self.console.ask("Paused: the wheel is limp. Press Enter to resume or type 'a' to abort: ")
        if answer is None or answer.strip().lower() in ("a", "abort"):
            raise OperatorAbort("aborted by the operator while paused")
        self.data("resume")

    def _wait_for_rearm(self, reason: str) -> None:
        while True:  # the console's fault banner has said what tripped
            answer = self.console.ask("Type 'r' to re-arm and repeat the trial, or 'a' to abort: ")
            if answer is None or answer.strip().lower() in ("a", "abort"):
                raise OperatorAbort(f"aborted by the operator after a fault ({reason})")
            if answer.strip().lower() in ("r", "rearm", "re-arm"):
                self.data("resume", reason=f"operator re-armed after: {reason}")
                self.console.clear_fault()
                return

    def _ratings(self, plan: SessionPlan, condition: str, code: str, given: dict, summaries: list) -> None:
        setup = self.setup
        if all(f.id in given for f in setup.factors):
            return
        scale = setup.scale

        def record(answer: Answer, source: str | None = None) -> None:
            self.data("rating", condition=condition, code=code, factor=answer.factor, rating=answer.rating,
                      scale_min=scale.low, scale_max=scale.high, previous=answer.previous,
                      prompt_started=utc_iso(answer.prompt_started), answered=utc_iso(answer.answered),
                      source=source or ("simulated" if self.simulated_participant else "console"))
            given[answer.factor] = answer.rating

        hub = self.hub
        if hub is not None and not self.simulated_participant and hub.page_present():  # answered on the page
            desk = RatingDesk(hub, setup.factors, scale, code, record, prompt=f"{code}-{len(given)}-{plan.seed}",
                              allow_change=setup.allow_change, already=dict(given))
            try:
                desk.run(self.console)
            except PromptClosed as exc:
                raise StudyError(f"{exc}; the answers so far are kept and `study run` with the same subject "
                                 "resumes at the missing ratings") from None
            self._tables()
            self.console.say(f"[{code}] rated: " + ", ".join(f"{f.id}={given[f.id]}" for f in setup.factors))
            return
        if self.simulated_participant:
            rater = Rater(derive_seed(plan.seed, "rater"))
            values = rater.rate(code, rater_measures(summaries), [f.id for f in setup.factors], (scale.low, scale.high))
            answers = iter([str(values[f.id]) for f in setup.factors if f.id not in given])

            def ask(prompt: str) -> str:
                return next(answers, "")  # then Enter: no change
            say = self._quiet
        else:
            ask, say = self.console.ask, self.console.say
        try:
            collect_ratings(setup.factors, scale, code, ask, say, record, allow_change=setup.allow_change,
                            already=dict(given))
        except PromptClosed as exc:
            raise StudyError(f"{exc}; the answers so far are kept and `study run` with the same subject "
                             "resumes at the missing ratings") from None
        self._tables()
        if hub is not None:  # a watched simulated session: the page shows the rater's answers
            RatingDesk(hub, setup.factors, scale, code, record, prompt=code, already=dict(given)).show_confirmed()
        self.console.say(f"[{code}] rated: " + ", ".join(f"{f.id}={given[f.id]}" for f in setup.factors))

    def _quiet(self, text: str) -> None:
        """The simulated rater's prompt text is not echoed."""

    def _finish(self, plan: SessionPlan, status: SessionStatus, reason: str = "") -> None:
        """Close the ledger slot first, then journal the end: a crash in between only leaves a resumable session."""
        if self.hub is not None:
            self.hub.show("done", **DONE_SCREEN)
        digest = final_snapshot_digest(self.paths, status)  # journalled before settle rewrites session.json
        if status is SessionStatus.COMPLETED:
            schedule.confirm(self.study, self.paths.subject, self.paths.session)
            self.data("session_completed", session_json_sha256=digest)
        else:
            schedule.release(self.study, self.paths.subject, self.paths.session)
            self.data("session_aborted", reason=reason, session_json_sha256=digest)
        settle(self.study, self.paths, status)
        self.console.say(f"{self.paths.subject} {self.paths.session}: session {status}"
                         + (f" ({reason})" if reason else "") + f"; data in {self.paths.dir}")

    def _tables(self) -> None:
        """Re-derive trials.tsv and ratings.tsv from the journal (after each trial and each rating prompt)."""
        write_tables(self.paths)


def final_snapshot(paths, status: SessionStatus) -> dict | None:
    """session.json as it reads once the session has ended with `status` (None when there is none)."""
    if not paths.session_json.exists():
        return None
    info = read_json(paths.session_json)
    info["status"] = status
    return info


def final_snapshot_digest(paths, status: SessionStatus) -> str | None:
    """The SHA-256 session.json will have once `settle` has written the end status into it."""
    info = final_snapshot(paths, status)
    return None if info is None else hashlib.sha256(json_bytes(info)).hexdigest()


def snapshot_stale(paths, status: SessionStatus) -> bool:
    """True when session.json does not yet say how the session ended."""
    info = final_snapshot(paths, status)
    return info is not None and read_json(paths.session_json) != info


def settle(study, paths, status: SessionStatus) -> None:
    """The files derived from a finished session's journal: tables, session.json status, participants.tsv."""
    write_tables(paths)
    if snapshot_stale(paths, status):
        write_session_info(paths, final_snapshot(paths, status))
    update_participants(study)


def derived_files_stale(paths) -> bool:
    """True when the journal has changed since the tables were last derived from it."""
    journal = paths.journal.stat().st_mtime_ns
    return any(not f.exists() or f.stat().st_mtime_ns < journal for f in (paths.trials_tsv, paths.ratings_tsv))


def run_session(request: RunRequest, console: Console, config: Any) -> int:
    """Validate, then run or resume the session of a validated configuration; 0 completed, 1 operator abort."""
    return SessionRunner(request, console, config).run()
