"""Objective metrics per trial from telemetry, and their rank correlation with the ratings.

Definitions (also in docs/data-format.md, section Derivatives):
- Return (free control), measured from the release (the last sample the hand torque exceeds
  RELEASE_TORQUE, or the start): return time = first time |theta| <= 5 % of the release angle;
  overshoot = largest excursion past centre on the opposite side (rad, and as a ratio of the
  release angle); settling time = last time theta is outside a +-2 % band (of the release angle)
  around the residual angle; residual angle = mean angle over the last RESIDUAL_S seconds;
  oscillations = centre crossings whose excursion on the far side exceeds 2 % of the release angle.
- Lock: wall penetration = deepest excursion past the lock angle on the trial's side; peak wall
  torque = largest torque pushing the wheel back out of the wall while in contact; rebound =
  largest retreat inside the lock angle within REBOUND_WINDOW_S after the first contact ends;
  wall contacts = number of separate entries into the wall.
- Sweep: hysteresis half-width = half the distance between the angles at which the torque crosses
  zero rising and falling; loop area = |closed integral of tau d(theta)| per whole cycle (J/cycle,
  the energy the motor exchanges with the hand per cycle).
- Tracking: error = theta - theta_rw (the roadwheel angle referred to the handwheel); peak |error|
  and RMS over the trial.
Angles in rad, torques in N m, times in s.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

RELEASE_TORQUE = 0.05  # N m: the hand torque below which the wheel counts as released
RETURN_BAND = 0.05
SETTLE_BAND = 0.02
RESIDUAL_S = 0.2
REBOUND_WINDOW_S = 1.0
METRIC_COLUMNS = [
    "return_time_s", "overshoot_rad", "overshoot_ratio", "settling_time_s", "residual_angle_rad",
    "oscillations", "wall_penetration_rad", "peak_wall_torque_nm", "rebound_rad", "wall_contacts",
    "hysteresis_half_width_rad", "loop_area_j", "tracking_error_peak_rad", "tracking_error_rms_rad",
]
SWEEP_METRICS = ("hysteresis_half_width_rad", "loop_area_j")


def release_index(tau_hand: np.ndarray | None, threshold: float = RELEASE_TORQUE) -> int:
    """Index of the first sample after the last one with |tau_hand| above the threshold (0 if none)."""
    if tau_hand is None:
        return 0
    held = np.flatnonzero(np.abs(np.nan_to_num(np.asarray(tau_hand, float))) > threshold)
    return int(held[-1] + 1) if held.size else 0


def return_metrics(t: np.ndarray, theta: np.ndarray, residual_s: float = RESIDUAL_S) -> dict[str, float]:
    """Free-control measures of a release from theta[0] at t[0] (see the module docstring)."""
    t = np.asarray(t, float) - float(t[0])
    theta = np.asarray(theta, float)
    theta0 = float(theta[0])
    nan = {k: math.nan for k in ("return_time_s", "overshoot_rad", "overshoot_ratio", "settling_time_s",
                                 "residual_angle_rad", "oscillations")}
    if theta.size < 2 or theta0 == 0.0:
        return nan
    side = math.copysign(1.0, theta0)
    a0 = abs(theta0)
    inside = np.flatnonzero(np.abs(theta) <= RETURN_BAND * a0)
    return_time = float(t[inside[0]]) if inside.size else math.nan
    overshoot = max(0.0, float(np.max(-side * theta)))
    residual = float(np.mean(theta[t >= t[-1] - residual_s]))
    outside = np.flatnonzero(np.abs(theta - residual) > SETTLE_BAND * a0)
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] + 1 < t.size:
        settling = float(t[outside[-1] + 1])
    else:
        settling = math.nan  # still outside the band at the end of the recording
    return {"return_time_s": return_time, "overshoot_rad": overshoot, "overshoot_ratio": overshoot / a0,
            "settling_time_s": settling, "residual_angle_rad": residual,
            "oscillations": float(count_crossings(theta, SETTLE_BAND * a0, side))}


def count_crossings(x: np.ndarray, band: float, start_side: float) -> int:
    """Centre crossings with hysteresis: a crossing counts once x passes `band` on the far side."""
    state, count = start_side, 0
    beyond = np.flatnonzero(np.abs(x) > band)
    for i in beyond:
        if x[i] * state < 0:
            state, count = -state, count + 1
    return count


def lock_metrics(t: np.ndarray, theta: np.ndarray, tau: np.ndarray, lock_angle: float, side: float) -> dict[str, float]:
    """Wall measures of a lock trial on `side` (+1 counter-clockwise/left, -1 right)."""
    t, x, tau = (np.asarray(a, float) for a in (t, theta, tau))
    depth = side * x - lock_angle
    contact = depth > 0
    out = {"wall_penetration_rad": max(0.0, float(depth.max())) if depth.size else math.nan,
           "peak_wall_torque_nm": 0.0, "rebound_rad": 0.0, "wall_contacts": 0.0}
    if not contact.any():
        return out
    out["peak_wall_torque_nm"] = max(0.0, float(np.max(-side * tau[contact])))
    entries = np.flatnonzero(contact[1:] & ~contact[:-1]) + 1
    out["wall_contacts"] = float(entries.size + (1 if contact[0] else 0))
    first_in = int(np.argmax(contact))
    exits = np.flatnonzero(~contact[first_in:])
    if exits.size:
        start = first_in + int(exits[0])
        window = (t >= t[start]) & (t <= t[start] + REBOUND_WINDOW_S)
        out["rebound_rad"] = max(0.0, float(np.max(-depth[window])))
    return out


def zero_crossings(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x at the zero crossings of y (linear interpolation), split into (rising, falling)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    s = np.signbit(y)
    idx = np.flatnonzero(s[:-1] != s[1:])
    frac = y[idx] / (y[idx] - y[idx + 1])
    xc = x[idx] + frac * (x[idx + 1] - x[idx])
    rising = y[idx + 1] > y[idx]
    return xc[rising], xc[~rising]


def hysteresis_half_width(theta: np.ndarray, tau: np.ndarray) -> float:
    """Half the angular distance between the zero-torque crossings of the rising and falling branches."""
    up, down = zero_crossings(theta, tau)
    if up.size == 0 or down.size == 0:
        return math.nan
    return abs(float(np.mean(up)) - float(np.mean(down))) / 2.0


def loop_area(theta: np.ndarray, tau: np.ndarray, cycles: float = 1.0) -> float:
    """|closed integral of tau d(theta)| divided by the number of cycles the arrays span."""
    theta, tau = np.asarray(theta, float), np.asarray(tau, float)
    if theta.size < 3 or cycles <= 0:
        return math.nan
    closed_theta = np.append(theta, theta[0])
    closed_tau = np.append(tau, tau[0])
    return abs(float(np.trapezoid(closed_tau, closed_theta))) / cycles


def dominant_frequency(t: np.ndarray, x: np.ndarray) -> float:
    """The frequency of the largest non-zero FFT bin of x (Hz), for sweeps without a stated frequency."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    if t.size < 4:
        return math.nan
    dt = float(np.median(np.diff(t)))
    spectrum = np.abs(np.fft.rfft(x - x.mean()))
    freqs = np.fft.rfftfreq(x.size, dt)
    return float(freqs[1 + int(np.argmax(spectrum[1:]))])


def sweep_metrics(t: np.ndarray, theta: np.ndarray, tau: np.ndarray, frequency: float) -> dict[str, float]:
    """Hysteresis half-width and loop area per cycle over the whole cycles of a sweep at `frequency`."""
    t = np.asarray(t, float) - float(t[0])
    n_cycles = math.floor((t[-1] + np.median(np.diff(t))) * frequency + 1e-9) if t.size > 1 else 0
    if n_cycles < 1:
        return {"hysteresis_half_width_rad": math.nan, "loop_area_j": math.nan}
    keep = t < n_cycles / frequency
    theta, tau = np.asarray(theta, float)[keep], np.asarray(tau, float)[keep]
    return {"hysteresis_half_width_rad": hysteresis_half_width(theta, tau),
            "loop_area_j": loop_area(theta, tau, n_cycles)}


def tracking_error(theta: np.ndarray, theta_rw: np.ndarray) -> tuple[float, float]:
    """(peak |e|, RMS e) of the roadwheel tracking error e = theta - theta_rw, ignoring missing samples."""
    e = np.asarray(theta, float) - np.asarray(theta_rw, float)
    e = e[np.isfinite(e)]
    if e.size == 0:
        return math.nan, math.nan
    return float(np.max(np.abs(e))), float(np.sqrt(np.mean(e * e)))


def trial_side(target: dict, theta: np.ndarray) -> float:
    """The lock side of a trial: +1 left (counter-clockwise), -1 right; from its target, else the data."""
    side = target.get("side")
    if isinstance(side, str):
        return {"left": 1.0, "ccw": 1.0, "right": -1.0, "cw": -1.0}.get(side.lower(), math.nan)
    if isinstance(side, (int, float)) and side != 0:
        return math.copysign(1.0, side)
    return math.copysign(1.0, float(theta[np.argmax(np.abs(theta))])) if theta.size else math.nan


def sweep_frequency(target: dict, t: np.ndarray, theta: np.ndarray) -> float:
    """The sweep frequency stated in the trial's target, else the dominant frequency of theta."""
    for key in ("frequency_hz", "freq_hz", "frequency", "f_hz"):
        value = target.get(key)
        if isinstance(value, (int, float)) and value > 0:
            return float(value)
    return dominant_frequency(t, theta)


def trial_metrics(trial_type: str, telemetry: Any, target: dict, lock_angle: float | None) -> dict[str, float]:
    """All metrics that apply to one trial (a telemetry DataFrame with the documented columns)."""
    row = {k: math.nan for k in METRIC_COLUMNS}
    row["frequency_hz"] = math.nan
    t = telemetry["t"].to_numpy(float)
    theta = telemetry["theta"].to_numpy(float)
    if t.size < 2:
        return row
    tau = telemetry["tau_cmd"].to_numpy(float) if "tau_cmd" in telemetry else np.full(t.size, math.nan)
    if "theta_rw" in telemetry:
        row["tracking_error_peak_rad"], row["tracking_error_rms_rad"] = tracking_error(
            theta, telemetry["theta_rw"].to_numpy(float))
    if trial_type == "return":
        start = release_index(telemetry["tau_hand"].to_numpy(float) if "tau_hand" in telemetry else None)
        if start < t.size - 1:
            row.update(return_metrics(t[start:], theta[start:]))
    elif trial_type == "lock" and lock_angle:
        side = trial_side(target, theta)
        if side == side:
            row.update(lock_metrics(t, theta, tau, lock_angle, side))
    elif trial_type == "sweep":
        freq = sweep_frequency(target, t, theta)
        row["frequency_hz"] = freq
        if freq == freq and freq > 0:
            row.update(sweep_metrics(t, theta, tau, freq))
    return row


def metrics_table(data: Any, on_trial: Any = None):
    """One row per completed trial (the last completed attempt) with its metrics, as a DataFrame.

    `on_trial(record, telemetry, values)` is called for each trial read (the figures use it, so each
    telemetry file is read once).
    """
    import pandas as pd

    from analysis.tidy import target_of
    from study.store import read_telemetry

    trials = data.trials
    keys = ["participant_id", "session", "condition", "trial_id", "trial_type", "attempt"]
    columns = keys + ["frequency_hz"] + METRIC_COLUMNS
    if trials.empty or "telemetry_path" not in trials:
        return pd.DataFrame(columns=columns)
    done = trials[trials["status"].astype(str) == "completed"] if "status" in trials else trials
    done = done.sort_values("attempt").drop_duplicates(["participant_id", "session", "condition", "trial_id"],
                                                       keep="last")
    rows = []
    for rec in done.to_dict("records"):
        path = rec.get("telemetry_path")
        if not isinstance(path, str):
            continue
        telemetry = read_telemetry(path)
        values = trial_metrics(str(rec.get("trial_type")), telemetry, target_of(rec.get("target")), data.lock_angle)
        rows.append({**{k: rec.get(k) for k in keys}, **values})
        if on_trial:
            on_trial(rec, telemetry, values)
    out = pd.DataFrame(rows, columns=columns)
    order = {c: i for i, c in enumerate(data.conditions)}
    out["_c"] = out["condition"].map(order)
    return out.sort_values(["participant_id", "session", "_c", "trial_type", "trial_id"]).drop(columns="_c").reset_index(drop=True)


def metric_cells(metrics):
    """Per subject x condition means of each metric, long: participant_id, condition, metric, value.

    Sweep metrics are kept apart per frequency (e.g. `loop_area_j@0.5Hz`).
    """
    import pandas as pd

    if metrics.empty:
        return pd.DataFrame(columns=["participant_id", "condition", "metric", "value"])
    long = metrics.melt(id_vars=["participant_id", "condition", "trial_type", "frequency_hz"],
                        value_vars=METRIC_COLUMNS, var_name="metric", value_name="value").dropna(subset=["value"])
    sweep = long["metric"].isin(SWEEP_METRICS) & long["frequency_hz"].notna()
    long.loc[sweep, "metric"] = [f"{m}@{f:g}Hz" for m, f in zip(long.loc[sweep, "metric"], long.loc[sweep, "frequency_hz"])]
    return long.groupby(["participant_id", "condition", "metric"], sort=False, as_index=False)["value"].mean()


def metric_rating_correlations(metrics, ratings):
    """Spearman rank correlation of each metric with each rating factor over subject x condition cells."""
    import pandas as pd
    from scipy.stats import spearmanr

    columns = ["metric", "factor", "n", "rho", "p"]
    cells = metric_cells(metrics)
    if cells.empty or ratings.empty:
        return pd.DataFrame(columns=columns)
    r = ratings.dropna(subset=["rating"]).groupby(["participant_id", "condition", "factor"], as_index=False)["rating"].mean()
    rows = []
    for metric, m in cells.groupby("metric", sort=False):
        for factor, f in r.groupby("factor", sort=False):
            joined = m.merge(f, on=["participant_id", "condition"])
            n = len(joined)
            rho = p = math.nan
            if n >= 3 and joined["value"].nunique() > 1 and joined["rating"].nunique() > 1:
                res = spearmanr(joined["value"], joined["rating"])
                rho, p = float(res.statistic), float(res.pvalue)
            rows.append({"metric": metric, "factor": factor, "n": n, "rho": rho, "p": p})
    return pd.DataFrame(rows, columns=columns)
