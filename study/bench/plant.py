"""Plant benchmarks: the closed loop's real-time factor and one tick of plant and law.

- sim_realtime_factor: simulated seconds per wall second of `conditions.closed_loop.simulate`
  (handwheel, roadwheel, vehicle, sensor, current-based law, recording) on a sine motion;
  baseline: a bare Python loop of the same tick count doing one float update per tick.
- tick_us_p99: p99 over ticks of one `RoadwheelPlant.step` plus `law.torque(LawInput)` (the
  public per-tick API the control loop calls); baseline: p99 of an empty timed call.
Each figure is the median over repeats.
"""

from __future__ import annotations

import math
import statistics
import time


def _realtime(seconds: float) -> tuple[float, float]:
    from conditions.closed_loop import simulate
    from conditions.laws import make_law
    from conditions.motions import Sine
    from conditions.params import PlantParams

    params = PlantParams()
    law = make_law("current_based")
    t0 = time.perf_counter()
    simulate(law, params, duration=seconds, motion=Sine(math.radians(90), 0.5))
    wall = time.perf_counter() - t0
    n = int(round(seconds / params.dt))
    t0 = time.perf_counter()
    x = 0.0
    for _ in range(n):
        x = 0.999 * x + 0.001
    bare = time.perf_counter() - t0
    return seconds / wall, seconds / bare


def _p99(samples: list[float]) -> float:
    samples.sort()
    return samples[int(0.99 * (len(samples) - 1))]


def _tick(n: int) -> tuple[float, float]:
    from conditions.laws import LawInput, make_law
    from conditions.params import PlantParams
    from conditions.roadwheel import RoadwheelPlant

    plant = RoadwheelPlant(PlantParams())
    law = make_law("current_based")
    clock = time.perf_counter_ns
    ticks, empty = [], []
    speed = plant.params.vehicle.speed
    for k in range(n):
        theta = 1.5 * math.sin(k * 0.003)
        omega = 4.5 * math.cos(k * 0.003)
        t0 = clock()
        out = plant.step(theta, omega)
        law.torque(LawInput(theta, omega, out.current_measured, speed))
        t1 = clock()
        t2 = clock()
        t3 = clock()
        ticks.append((t1 - t0) / 1000.0)
        empty.append((t3 - t2) / 1000.0)
    return _p99(ticks), _p99(empty)


def run(quick: bool) -> dict:
    repeats = 3 if quick else 7
    seconds = 2.0 if quick else 10.0
    rt = [_realtime(seconds) for _ in range(repeats)]
    ticks = [_tick(2000 if quick else 10000) for _ in range(repeats)]
    factor, bare = statistics.median(r[0] for r in rt), statistics.median(r[1] for r in rt)
    tick, empty = statistics.median(t[0] for t in ticks), statistics.median(t[1] for t in ticks)
    return {
        "sim_realtime_factor": {
            "median": round(factor, 1), "unit": "x", "target": ">= 1000", "repeats": repeats,
            "baseline": {"name": "bare Python loop of the same tick count, one float update per tick",
                         "median": round(bare, 1)},
            "ratio": round(bare / factor, 2),
        },
        "tick_us_p99": {
            "median": round(tick, 2), "unit": "us", "target": "<= 50", "repeats": repeats,
            "baseline": {"name": "p99 of an empty timed interval", "median": round(empty, 3)},
            "ratio": round(tick / empty, 1) if empty > 0 else None,
        },
    }
