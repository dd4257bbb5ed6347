"""The participant display's figures, in a real browser (Chromium through Playwright).

The loop runs in this thread pinned to one CPU (as `taskset -c 0 study run ...` would pin a
session); the display's server runs in its own process, which by default (`--display-cpus auto`)
keeps off that CPU. Blocks of 1 s are interleaved, so every figure and its baseline see the same
machine load:
- display_lateness_cost_us: p99 lateness of the 1 kHz loop (bench.loop's real parts, paced by
  RealTimeClock) publishing every tick into the display with a page connected and drawing, minus
  the same loop with no display publishing, with Chromium's processes kept off the loop's CPU:
  the browser where a lab should put it, on a tablet or another computer (target <= 50 us).
- display_lateness_cost_same_cpu_us: the same with Chromium free to run on every CPU, the loop's
  included: the worst case of a browser on the loop's own 2-core computer (informational).
- display_latency_ms_p99: from a state's tick to the page's report of drawing it in
  requestAnimationFrame (the stamp the page echoes back; an upper bound of tick-to-draw), p99
  over the connected blocks with the browser off the loop's CPU (the placement the lateness
  target is measured in; all blocks when it cannot be pinned), at the default 60 Hz (target <=
  25 ms); baseline: the page's own median frame interval measured in the same frames.
- display_latency_same_cpu_ms_p99: the same over the blocks with the browser free on every CPU
  (informational, as display_lateness_cost_same_cpu_us).
- display_publish_us: what the loop pays per tick to publish its state (DisplayHub.tick: one
  seqlock write into the shared block); baseline: the reference store it replaced, same run.
The browser figures carry the 1-minute load average at the start and the end of their run.
Without Chromium or Playwright they say why they were skipped.
"""

from __future__ import annotations

import math
import os
import statistics
import time
from pathlib import Path

import numpy as np

from protocol.clock import RealTimeClock
from protocol.display.affinity import can_pin
from protocol.display.hub import DisplayHub
from protocol.display.server import DisplayServer
from protocol.display.shots import chromium_path
from protocol.trials import SweepTrial
from study.bench.loop import PERIOD, _loop

BROWSER_KEYS = ("display_lateness_cost_us", "display_lateness_cost_same_cpu_us", "display_latency_ms_p99",
                "display_latency_same_cpu_ms_p99")
AWAY = "the browser's processes pinned off the loop's CPU (emulating a tablet or another computer)"
SAME = "the browser's processes free to run on every CPU, the loop's included (a browser on the loop's computer)"


def _lateness_p99_us(seconds: float, hub: DisplayHub | None) -> float:
    loop = _loop(RealTimeClock(PERIOD))
    on_tick = None
    if hub is not None:
        tick = hub.tick

        def on_tick(ctx) -> bool:
            state = ctx.state
            tick(ctx.t, state.theta, state.omega, math.nan)
            return False

    telemetry = loop.run(seconds, on_tick=on_tick)
    return float(np.percentile(telemetry.column("lateness_us")[1:], 99))


def _publish_us(repeats: int, n: int = 100_000) -> dict:
    """Per-tick publish cost into an attached hub against the earlier in-process reference store."""
    hub = DisplayHub()

    class Ref:
        value: object = None

    ref, perf = Ref(), time.perf_counter

    def store(t: float, theta: float, omega: float, target: float) -> None:
        ref.value = (t, theta, target, perf())

    def timed(call) -> float:
        start = perf()
        for i in range(n):
            call(i * 1e-3, 0.1, 0.0, 0.2)
        return (perf() - start) / n * 1e6

    with DisplayServer(hub, port=0):
        tick_us, store_us = [], []
        for _ in range(repeats):
            tick_us.append(timed(hub.tick))
            store_us.append(timed(store))
    tick, base = statistics.median(tick_us), statistics.median(store_us)
    return {"display_publish_us": {
        "median": tick, "unit": "us", "target": "< 1", "repeats": repeats,
        "description": "DisplayHub.tick per call (a seqlock write into the shared block, and the cue check), "
                       "timed over 100000 calls, including the loop of the timing itself",
        "baseline": {"name": "the in-process reference store the display used before, same loop", "median": base},
        "ratio": tick / base if base else math.inf,
    }}  # fmt: skip


def _descendants(root: int) -> list[int]:
    """Every process below `root` (from /proc)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat[stat.rindex(")") + 2:].split()[1])
        children.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [root]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def _pin_browser(cpus: set[int], skip: set[int]) -> int:
    """Every thread of this process's child processes but `skip` (the display's) on `cpus`; how many threads."""
    pinned = 0
    for pid in _descendants(os.getpid()):
        if pid in skip:
            continue
        try:
            tasks = [int(t.name) for t in Path(f"/proc/{pid}/task").iterdir()]
        except OSError:
            continue
        for task in tasks:
            try:
                os.sched_setaffinity(task, cpus)
                pinned += 1
            except OSError:
                pass  # the thread has just ended
    return pinned


def _load() -> float | None:
    """The 1-minute load average (the machine's other work shows in every lateness figure)."""
    try:
        return round(os.getloadavg()[0], 2)
    except (AttributeError, OSError):
        return None


def _skipped(reason: str) -> dict:
    return {key: {"skipped": reason} for key in BROWSER_KEYS}


def _cost(with_page: list[float], without: list[float], repeats: int, what: str, target: str | None) -> dict:
    late, base = statistics.median(with_page), statistics.median(without)
    out = {
        "median": late - base, "unit": "us", "repeats": repeats, "with_page_us": late,
        "description": f"1 kHz loop lateness p99 with a connected, drawing page minus without, {what}",
        "baseline": {"name": "loop lateness p99 without a display publishing, same run, same browser placement",
                     "median": base, "blocks_us": [round(v, 1) for v in without]},
        "ratio": late / base if base else math.inf, "blocks_us": [round(v, 1) for v in with_page],
    }  # fmt: skip
    if target is not None:
        out["target"] = target
    return out


def _latency(latency: list[float], frames: list[float], repeats: int, what: str, target: str | None) -> dict:
    p99 = float(np.percentile(latency, 99)) if latency else math.nan
    frame_median = statistics.median(frames) if frames else math.nan
    out = {
        "median": p99, "unit": "ms", "repeats": repeats, "frames": len(latency),
        "description": f"tick to the page's report of its draw, p99, {what}",
        "baseline": {"name": "the page's median frame interval, same frames", "median": frame_median},
        "ratio": p99 / frame_median if frame_median else math.inf,
    }  # fmt: skip
    if target is not None:
        out["target"] = target
    return out


def run(quick: bool = False) -> dict:
    repeats = 2 if quick else 6
    figures = _publish_us(3 if quick else 5)
    try:
        from playwright.sync_api import sync_playwright  # a test extra: only this benchmark needs it
    except ImportError:
        return figures | _skipped("the playwright package is not installed (pip install -e '.[test]')")
    chromium = chromium_path()
    if chromium is None:
        return figures | _skipped("no Chromium (apt-get install chromium, or set STUDY_CHROMIUM)")
    return figures | _browser_figures(sync_playwright, chromium, repeats, 0.5 if quick else 1.0)


def _browser_figures(sync_playwright, chromium: str, repeats: int, seconds: float) -> dict:
    allowed = os.sched_getaffinity(0) if can_pin() else set()
    loop_cpu = min(allowed) if len(allowed) >= 2 else None
    modes = ("away", "same") if loop_cpu is not None else ("same",)
    hub = DisplayHub()
    trial = SweepTrial("sweep", "sweep", 3600.0, "Follow the target", frequency_hz=0.5, amplitude=0.5)
    with_page: dict[str, list[float]] = {m: [] for m in modes}
    without: dict[str, list[float]] = {m: [] for m in modes}
    latency: dict[str, list[float]] = {m: [] for m in modes}
    frames: dict[str, list[float]] = {m: [] for m in modes}
    load = [_load()]
    try:
        if loop_cpu is not None:
            os.sched_setaffinity(0, {loop_cpu})  # this thread: the loop's CPU (the display's process keeps off it)
        with DisplayServer(hub, port=0) as server, sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, args=["--no-sandbox", "--disable-gpu"])
            page = browser.new_page(bypass_csp=True)
            page.goto(server.url())
            page.wait_for_function("window.displayShown.phase !== 'connecting'", timeout=20_000)
            for _ in range(repeats):  # interleaved blocks: every figure and its baseline see the same load
                for mode in modes:
                    if loop_cpu is not None:
                        _pin_browser(allowed - {loop_cpu} if mode == "away" else allowed, {server.process.pid})
                    without[mode].append(_lateness_p99_us(seconds, None))
                    hub.begin_trial(trial, code="A", attempt=1, index=1, count=1, lock_deg=120.0)
                    page.wait_for_function("window.displayShown.phase === 'follow'", timeout=10_000)
                    with_page[mode].append(_lateness_p99_us(seconds, hub))
                    page.wait_for_timeout(100)  # the last frames' reports come back
                    record = hub.end_trial(seconds)
                    latency[mode] += [f.latency_ms for f in record.frames]
                    frames[mode] += [f.frame_ms for f in record.frames if f.frame_ms > 0]
            browser.close()
    finally:
        if loop_cpu is not None:
            os.sched_setaffinity(0, allowed)
    load.append(_load())
    out = {
        "display_lateness_cost_same_cpu_us": _cost(with_page["same"], without["same"], repeats, SAME, None),
        "display_latency_ms_p99": _latency(latency[modes[0]], frames[modes[0]], repeats,
                                           AWAY if modes[0] == "away" else SAME, "<= 25"),
        "display_latency_same_cpu_ms_p99": _latency(latency["same"], frames["same"], repeats, SAME, None),
    }
    for key in ("display_lateness_cost_same_cpu_us", "display_latency_ms_p99", "display_latency_same_cpu_ms_p99"):
        out[key]["load_average"] = load
    if "away" in modes:
        out["display_lateness_cost_us"] = _cost(with_page["away"], without["away"], repeats, AWAY, "<= 50")
        out["display_lateness_cost_us"]["load_average"] = load
    else:
        out["display_lateness_cost_us"] = {"skipped": "keeping the browser off the loop's CPU needs Linux and 2 CPUs"}
    return out
