"""`help_startup_s`: `study --help` in a new process, against the interpreter starting and doing nothing.

The listing imports no command module (each help line is read from the module's source), so it
should cost little beyond Python's own start; `modules` counts what it loads.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time

# What `study --help` loads: the count of sys.modules once the listing is printed.
_COUNT = """
import contextlib, io, sys
from study.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    try:
        main(["--help"])
    except SystemExit:
        pass
print(len(sys.modules))
"""


def _wall_s(args: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, *args], check=True, capture_output=True)
    return time.perf_counter() - start


def run(quick: bool) -> dict:
    repeats = 3 if quick else 9
    helps, bares = [], []
    for _ in range(repeats):  # alternated, so both meet the same machine
        helps.append(_wall_s(["-m", "study", "--help"]))
        bares.append(_wall_s(["-c", "pass"]))
    modules = int(subprocess.run([sys.executable, "-c", _COUNT], check=True, capture_output=True, text=True).stdout)
    help_s, bare_s = statistics.median(helps), statistics.median(bares)
    return {
        "help_startup_s": {
            "median": round(help_s, 3), "unit": "s", "target": "<= 0.3 (no command module imported)",
            "repeats": repeats, "modules": modules,
            "baseline": {"name": "python -c pass in a new process (the interpreter's own start)",
                         "median": round(bare_s, 3)},
            "ratio": round(help_s / bare_s, 1),
        },
    }
