"""`analyze_demo_s`: the whole `study analyze` of a demo-sized study, imports included, as a subprocess.

The study folder is a simulated one of the demo's shape (6 subjects x 3 conditions, returns from
both sides, both locks, sweeps at 0.1, 0.5 and 2 Hz) written by `analysis.synthetic`. The
baseline is the bare import of the libraries the analysis cannot do without, in the same run.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BASELINE = "import pandas, scipy.stats, matplotlib.figure"


def _seconds(argv: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True)
    return time.perf_counter() - start


def run(quick: bool) -> dict:
    from analysis.synthetic import make_study

    repeats = 1 if quick else 3
    with tempfile.TemporaryDirectory(prefix="bench-analysis-") as tmp:
        study = make_study(Path(tmp) / "demo", subjects=6, seed=0, sweep_hz=(0.1, 0.5, 2.0))
        analyse = [sys.executable, "-m", "study", "analyze", str(study.dir), "--out", str(Path(tmp) / "out")]
        baseline = [sys.executable, "-c", BASELINE]
        times, base = [], []
        for _ in range(repeats):
            base.append(_seconds(baseline))
            times.append(_seconds(analyse))
    median, base_median = statistics.median(times), statistics.median(base)
    return {"analyze_demo_s": {
        "median": round(median, 3), "unit": "s", "target": "a few seconds (<= 5)", "repeats": repeats,
        "baseline": {"name": f"python -c '{BASELINE}'", "median": round(base_median, 3)},
        "ratio": round(median / base_median, 2),
    }}
