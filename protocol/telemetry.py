"""The per-tick sample record of one trial, buffered in memory (the recorder writes it as parquet).

One tick appends one row to a flat `array.array('d')`, packed by `struct` in one C call (three
times faster than extending the array from the tuple), with amortised growth and no per-tick numpy
scalars. `to_columns` turns the rows into one numpy array per column.
"""

from __future__ import annotations

import math
import struct
from array import array
from dataclasses import dataclass, field

import numpy as np

#: Column names in row order, with units. `tau_hand` is NaN for a real wheel; `current_hw` is the
#: handwheel motor current the device reports (NaN where not measured); `target` is the trial
#: script's target angle (NaN when it sets none); `faults` are the device's Fault flags; `safety`
#: is the supervisor's Phase after the tick.
COLUMNS: tuple[str, ...] = (
    "t",  # tick time [s] (the schedule: index * dt)
    "theta",  # handwheel angle [rad]
    "omega",  # handwheel velocity [rad/s]
    "current_hw",  # handwheel motor current [A]
    "tau_law",  # the feel law's request [N*m]
    "tau_cmd",  # the torque sent after the safety supervisor [N*m]
    "tau_hand",  # the simulated hand torque [N*m]
    "theta_rw",  # roadwheel angle [rad]
    "omega_rw",  # roadwheel velocity [rad/s]
    "tau_rw_motor",  # roadwheel motor torque [N*m]
    "aligning_torque",  # tyre aligning torque [N*m]
    "current_rw",  # roadwheel motor current, true [A]
    "current_measured",  # roadwheel motor current as the sensor measured it [A]
    "lateral_accel",  # vehicle lateral acceleration [m/s^2]
    "target",  # trial target angle [rad]
    "faults",  # device fault flags (integer)
    "safety",  # supervisor phase (integer, protocol.safety.Phase)
    "lateness_us",  # how late the tick started against its deadline [us]
    "compute_us",  # the tick's work from read to command and device step, excluding waiting [us]
)
INTEGER_COLUMNS = frozenset({"faults", "safety"})
#: Columns measured on the host's clock: never bit-identical between two runs.
TIMING_COLUMNS = frozenset({"lateness_us", "compute_us"})
NCOLS = len(COLUMNS)
NAN = math.nan
_PACK_ROW = struct.Struct(f"={NCOLS}d").pack


@dataclass
class TrialTelemetry:
    """The samples of one run of the control loop, plus its overrun and lateness counts."""

    dt: float
    period_us: float = field(init=False)
    overruns: int = 0  # ticks whose compute time exceeded the period
    missed_ticks: int = 0  # deadlines the real-time clock skipped after a long stall
    ended_early: bool = False  # the trial script ended the run before its duration
    _rows: array = field(default_factory=lambda: array("d"), repr=False)

    def __post_init__(self) -> None:
        self.period_us = self.dt * 1e6

    def append(self, row: tuple[float, ...]) -> None:
        """Add one tick's row, values in COLUMNS order."""
        self._rows.frombytes(_PACK_ROW(*row))

    @property
    def n(self) -> int:
        """Number of samples."""
        return len(self._rows) // NCOLS

    def __len__(self) -> int:
        return self.n

    def column(self, name: str) -> np.ndarray:
        """One column as a numpy array (a copy)."""
        table = np.frombuffer(self._rows, dtype=np.float64).reshape(-1, NCOLS)
        values = table[:, COLUMNS.index(name)].copy()
        return values.astype(np.int64) if name in INTEGER_COLUMNS else values

    def to_columns(self) -> dict[str, np.ndarray]:
        """Every column as a numpy array, in COLUMNS order (integers for faults and safety)."""
        return {name: self.column(name) for name in COLUMNS}

    def summary(self) -> dict[str, float | int]:
        """Samples, overruns and lateness/compute statistics [us] for the trial_ended record."""
        if self.n == 0:
            return {"n_samples": 0, "overruns": self.overruns, "missed_ticks": self.missed_ticks,
                    "lateness_p50_us": NAN, "lateness_p99_us": NAN, "lateness_max_us": NAN,
                    "compute_p99_us": NAN, "compute_max_us": NAN}
        late = self.column("lateness_us")
        comp = self.column("compute_us")
        return {
            "n_samples": self.n,
            "overruns": self.overruns,
            "missed_ticks": self.missed_ticks,
            "lateness_p50_us": float(np.percentile(late, 50)),
            "lateness_p99_us": float(np.percentile(late, 99)),
            "lateness_max_us": float(late.max()),
            "compute_p99_us": float(np.percentile(comp, 99)),
            "compute_max_us": float(comp.max()),
        }
