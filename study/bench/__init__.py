"""Benchmarks behind `study bench`: one module per area, each with ``run(quick: bool) -> dict``.

A figure is reported beside the baseline it was measured with in the same run, e.g.
``{"sim_realtime_factor": {"median": 2400.0, "target": ">= 1000", "baseline": {...}}}``, so that a
noisy shared machine still gives comparable ratios. Modules are discovered; add a file to add one.
"""

from __future__ import annotations

import importlib
import pkgutil


def modules() -> list[str]:
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))


def run_all(quick: bool = False, only: list[str] | None = None) -> dict:
    results: dict = {}
    for name in modules():
        if only and name not in only:
            continue
        module = importlib.import_module(f"{__name__}.{name}")
        results.update(module.run(quick=quick))
    return results
