"""Objective metrics per trial from telemetry, and their rank correlation with the ratings.

The shared definitions are `conditions.metrics` (docs/model.md): overshoot, return_time,
settling_time, residual_angle, hysteresis_half_width, loop_area, tracking_error. This module picks
the part of each trial they apply to and adds what is specific to recorded trials
(docs/data-format.md, section Derivatives, lists every column):
- Return (free control), from the release: the first sample whose `target` is missing after the
  hold (the runner's let-go cue), else the first sample after the hand torque last exceeded
  RELEASE_TORQUE, else the start. Return time to RETURN_FRACTION of the release angle; overshoot;
  settling time in a +-SETTLE_BAND (of the release angle) band around the residual angle; residual
  angle (mean |theta| over the last 100 samples); oscillations = centre crossings whose excursion
  on the far side exceeds that band.
- Lock: wall penetration = deepest excursion past the lock angle on the trial's side; peak wall
  torque = largest torque pushing the wheel back out of the wall while in contact; rebound =
  largest retreat out of the wall between the first contact and a renewed contact within
  REBOUND_WINDOW_S (a bounce; 0 without one); restitution = exit speed / entry speed of the first
  contact; wall contacts = number of separate entries into the wall.
- Sweep: hysteresis half-width at zero torque and loop area per whole cycle (J/cycle).
- Tracking: e = theta - N * theta_rw (the roadwheel steer angle referred to the handwheel by the
  steering ratio N of the configuration); peak |e| and RMS over the trial.
Angles in rad, torques in N m, times in s.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from conditions import metrics as shared

RELEASE_TORQUE = 0.05  # N m: the hand torque below which the wheel counts as released
RETURN_FRACTION = 0.1  # conditions.metrics.return_time's default
SETTLE_BAND = 0.02
RESIDUAL_SAMPLES = 100
REBOUND_WINDOW_S = 1.0
METRIC_COLUMNS = [
    "return_time_s", "overshoot_rad", "overshoot_ratio", "settling_time_s", "residual_angle_rad",
    "oscillations", "wall_penetration_rad", "peak_wall_torque_nm", "rebound_rad", "restitution",
    "wall_contacts", "hysteresis_half_width_rad", "loop_area_j", "tracking_error_peak_rad",
    "tracking_error_rms_rad",
]
SWEEP_METRICS = ("hysteresis_half_width_rad", "loop_area_j")


def release_index(target: np.ndarray | None = None, tau_hand: np.ndarray | None = None,
                  threshold: float = RELEASE_TORQUE) -> int:
    """Index of the release: where the target ends (let-go cue), else after the hand's last push, else 0."""
    if target is not None:
        finite = np.isfinite(np.asarray(target, float))
        if finite.any() and not finite.all():
            last = int(np.flatnonzero(finite)[-1])
            if last + 1 < finite.size:
                return last + 1
    if tau_hand is not None:
        held = np.flatnonzero(np.abs(np.nan_to_num(np.asarray(tau_hand, float))) > threshold)
        if held.size:
            return int(held[-1] + 1)
    return 0


def return_metrics(t: np.ndarray, theta: np.ndarray) -> dict[str, float]:
    """Free-control measures of a release from theta[0] at t[0] (see the module docstring)."""
    t = np.asarray(t, float)
    theta = np.asarray(theta, float)
    keys = ("return_time_s", "overshoot_rad", "overshoot_ratio", "settling_time_s", "residual_angle_rad",
            "oscillations")
    if theta.size < 2 or theta[0] == 0.0 or not np.isfinite(theta).all():
        return dict.fromkeys(keys, math.nan)
    a0 = abs(float(theta[0]))
    side = math.copysign(1.0, float(theta[0]))
    residual = shared.residual_angle(theta, RESIDUAL_SAMPLES)
    overshoot = shared.overshoot(theta)
    return {"return_time_s": shared.return_time(t, theta, RETURN_FRACTION), "overshoot_rad": overshoot,
            "overshoot_ratio": overshoot / a0,
            "settling_time_s": shared.settling_time(t, theta, SETTLE_BAND * a0, float(np.mean(theta[-RESIDUAL_SAMPLES:]))),
            "residual_angle_rad": residual,
            "oscillations": float(count_crossings(theta, SETTLE_BAND * a0, side))}


def count_crossings(x: np.ndarray, band: float, start_side: float) -> int:
    """Centre crossings with hysteresis: a crossing counts once x passes `band` on the far side."""
    state, count = start_side, 0
    beyond = np.flatnonzero(np.abs(x) > band)
    for i in beyond:
        if x[i] * state < 0:
            state, count = -state, count + 1
    return count


def lock_metrics(t: np.ndarray, theta: np.ndarray, tau: np.ndarray, lock_angle: float, side: float,
                 omega: np.ndarray | None = None) -> dict[str, float]:
    """Wall measures of a lock trial on `side` (+1 counter-clockwise/left, -1 right)."""
    t, x, tau = (np.asarray(a, float) for a in (t, theta, tau))
    w = np.gradient(x, t) if omega is None else np.asarray(omega, float)
    depth = side * x - lock_angle
    contact = depth > 0
    out = {"wall_penetration_rad": max(0.0, float(depth.max())) if depth.size else math.nan,
           "peak_wall_torque_nm": 0.0, "rebound_rad": 0.0, "restitution": math.nan, "wall_contacts": 0.0}
    if not contact.any():
        return out
    out["peak_wall_torque_nm"] = max(0.0, float(np.max(-side * tau[contact])))
    entries = np.flatnonzero(contact[1:] & ~contact[:-1]) + 1
    out["wall_contacts"] = float(entries.size + (1 if contact[0] else 0))
    first_in = int(np.argmax(contact))
    exits = np.flatnonzero(~contact[first_in:])
    if exits.size:
        first_out = first_in + int(exits[0])
        v_in = abs(float(w[first_in]))
        if first_in > 0 and v_in > 0:
            out["restitution"] = abs(float(w[first_out])) / v_in
        back_in = entries[entries > first_out]
        if back_in.size and t[back_in[0]] - t[first_out] <= REBOUND_WINDOW_S:
            out["rebound_rad"] = max(0.0, float(np.max(-depth[first_out:back_in[0]])))
    return out


def hysteresis_half_width(theta: np.ndarray, tau: np.ndarray) -> float:
    """Half-width of the torque-angle loop at zero torque (conditions.metrics' definition)."""
    return shared.hysteresis_half_width(theta, tau)


def loop_area(theta: np.ndarray, tau: np.ndarray, cycles: float = 1.0) -> float:
    """|closed integral of tau d(theta)| (conditions.metrics, the loop closed back to its first sample) per cycle."""
    theta, tau = np.asarray(theta, float), np.asarray(tau, float)
    if theta.size < 3 or cycles <= 0:
        return math.nan
    return shared.loop_area(np.append(theta, theta[0]), np.append(tau, tau[0])) / cycles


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
    """Hysteresis half-width and loop area per cycle over the whole cycles of a sweep at `frequency`.

    Whole cycles form a closed loop, so the half-width is taken on the loop closed back to its first
    sample: a zero crossing at the seam (a sweep starting at centre) counts like any other.
    """
    t = np.asarray(t, float) - float(t[0])
    n_cycles = math.floor((t[-1] + np.median(np.diff(t))) * frequency + 1e-9) if t.size > 1 else 0
    if n_cycles < 1:
        return {"hysteresis_half_width_rad": math.nan, "loop_area_j": math.nan}
    keep = t < n_cycles / frequency
    theta, tau = np.asarray(theta, float)[keep], np.asarray(tau, float)[keep]
    return {"hysteresis_half_width_rad": hysteresis_half_width(np.append(theta, theta[0]), np.append(tau, tau[0])),
            "loop_area_j": loop_area(theta, tau, n_cycles)}


def tracking_error(theta: np.ndarray, theta_rw_referred: np.ndarray) -> tuple[float, float]:
    """(peak |e|, RMS e) of e = theta - theta_rw referred to the handwheel, over the finite samples."""
    a, b = np.asarray(theta, float), np.asarray(theta_rw_referred, float)
    ok = np.isfinite(a) & np.isfinite(b)
    if not ok.any():
        return math.nan, math.nan
    return shared.tracking_error(a[ok], b[ok])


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


def _column(telemetry: Any, name: str) -> np.ndarray | None:
    return telemetry[name].to_numpy(float) if name in telemetry else None


def trial_metrics(trial_type: str, telemetry: Any, target: dict, lock_angle: float | None,
                  steering_ratio: float | None = None) -> dict[str, float]:
    """All metrics that apply to one trial (a telemetry DataFrame with the documented columns)."""
    row = {k: math.nan for k in METRIC_COLUMNS}
    row["frequency_hz"] = math.nan
    t = telemetry["t"].to_numpy(float)
    theta = telemetry["theta"].to_numpy(float)
    if t.size < 2:
        return row
    tau = _column(telemetry, "tau_cmd")
    tau = np.full(t.size, math.nan) if tau is None else tau
    theta_rw = _column(telemetry, "theta_rw")
    if theta_rw is not None and steering_ratio:
        row["tracking_error_peak_rad"], row["tracking_error_rms_rad"] = tracking_error(theta, steering_ratio * theta_rw)
    if trial_type == "return":
        start = release_index(_column(telemetry, "target"), _column(telemetry, "tau_hand"))
        if start < t.size - 1:
            row.update(return_metrics(t[start:], theta[start:]))
    elif trial_type == "lock" and lock_angle:
        side = trial_side(target, theta)
        if side == side:
            row.update(lock_metrics(t, theta, tau, lock_angle, side, _column(telemetry, "omega")))
    elif trial_type == "sweep":
        freq = sweep_frequency(target, t, theta)
        row["frequency_hz"] = freq
        if freq == freq and freq > 0:
            row.update(sweep_metrics(t, theta, tau, freq))
    return row


def metrics_table(data: Any, on_trial: Any = None, problems: list[str] | None = None):
    """One row per completed trial (the last completed attempt) with its metrics, as a DataFrame.

    `on_trial(record, telemetry, values)` is called for each trial read (the figures use it, so each
    telemetry file is read once). A missing or unreadable telemetry file leaves that trial out and
    adds a sentence to `problems` (the rest of the study is still analysed).
    """
    import pandas as pd

    from analysis.tidy import target_of
    from study.errors import StudyError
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
        try:
            telemetry = read_telemetry(path)
        except StudyError as exc:
            if problems is not None:
                problems.append(f"{rec.get('participant_id')} {rec.get('condition')} {rec.get('trial_id')}: {exc}; "
                                "its metrics are left out.")
            continue
        values = trial_metrics(str(rec.get("trial_type")), telemetry, target_of(rec.get("target")), data.lock_angle,
                               data.steering_ratio)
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
