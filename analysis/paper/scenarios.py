"""The paper's simulations (Figs. 8-17) as runs of the closed loop, and the numbers read off them.

Every run states its motion; every number names the run it comes from. Nothing here is tuned to
the paper's figures: the plant and laws are the documented defaults (docs/model.md).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from conditions import metrics
from conditions.closed_loop import HoldingHand, SimResult, simulate
from conditions.laws import make_law
from conditions.motions import Sine, Triangle
from conditions.params import PlantParams
from conditions.walls import WallParams, wall_torque

DEG = math.pi / 180.0

# The stated motions (each figure and number says which one it used).
TRACK = Sine(90 * DEG, 0.2)  # Fig. 8 and the hysteresis of Fig. 12
PROFILE = Triangle(90 * DEG, 90 * DEG)  # Figs. 9-11, 13: constant-rate sweeps
SWEEP_AMPLITUDE = 45 * DEG  # Fig. 14
SWEEP_HZ = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0)
RELEASE_ANGLE = 90 * DEG  # Figs. 15-16
HOLD_S, RELEASE_S = 2.0, 5.0
WALL_OVERTRAVEL = 6 * DEG  # Fig. 17: pushed this far past each lock
COMPARED = ("current_based", "torque_map", "hps", "spring")  # Fig. 12


@dataclass
class Run:
    """One simulation and the slice of it the figure and the metrics use (the steady part)."""

    name: str
    motion: str
    result: SimResult
    start: int = 0  # first sample of the analysed part
    extra: dict[str, Any] = field(default_factory=dict)

    def part(self, name: str) -> np.ndarray:
        return getattr(self.result, name)[self.start:]


def _steady(law_id: str, plant: PlantParams, motion, period: float, cycles: int, name: str,
            law_params: dict | None = None, walls: WallParams | None = None) -> Run:
    """Run `cycles` periods; analyse all but the first (start-up)."""
    result = simulate(make_law(law_id, law_params, walls=walls), plant, duration=cycles * period, motion=motion)
    start = int(round(period / plant.dt))
    return Run(name, motion.describe(), result, start)


def _no_contact(plant: PlantParams) -> PlantParams:
    return plant.replace(vehicle=dataclasses.replace(plant.vehicle, tyre_contact=False))


RAW = {"assist": False, "kfc": 0.0, "walls": False}  # eq. (6) with the current alone (Figs. 9-10)


def tracking(plant: PlantParams, cycles: int) -> dict[str, Run]:
    """Fig. 8: the roadwheel following the handwheel, with and without tyre contact."""
    period = 1.0 / TRACK.frequency
    return {
        "contact": _steady("current_based", plant, TRACK, period, cycles, "tyre contact"),
        "no_contact": _steady("current_based", _no_contact(plant), TRACK, period, cycles, "no tyre contact"),
    }


def profiles(plant: PlantParams, cycles: int) -> dict[str, Run]:
    """Figs. 9-11 and 13: the force-feedback profile, built up term by term."""
    period = PROFILE.period
    runs = {
        "fig09": _steady("current_based", _no_contact(plant), PROFILE, period, cycles, "current only, no tyre contact", RAW),
        "fig10": _steady("current_based", plant, PROFILE, period, cycles, "current only, tyre contact", RAW),
        "fig11": _steady("current_based", plant, PROFILE, period, cycles, "with assist (eq. 7)",
                         {"kfc": 0.0, "walls": False}),
    }
    for kfc in (0.01, 0.02, 0.03):
        runs[f"fig13_kfc_{kfc:g}"] = _steady("current_based", plant, PROFILE, period, cycles, f"K_fc = {kfc:g}",
                                             {"kfc": kfc, "walls": False})
    return runs


def comparison(plant: PlantParams, cycles: int) -> dict[str, Run]:
    """Fig. 12: the proposed law against the torque map, the HPS reference and the spring."""
    period = 1.0 / TRACK.frequency
    return {law: _steady(law, plant, TRACK, period, cycles, law) for law in COMPARED}


def frequency(plant: PlantParams, freqs: tuple[float, ...]) -> dict[str, dict[float, Run]]:
    """Fig. 14: the handwheel frequency's effect, current-based and torque map."""
    out: dict[str, dict[float, Run]] = {}
    for law in ("current_based", "torque_map"):
        out[law] = {f: _steady(law, plant, Sine(SWEEP_AMPLITUDE, f), 1.0 / f, 2, f"{f:g} Hz") for f in freqs}
    return out


def release(plant: PlantParams) -> dict[str, Run]:
    """Figs. 15-16: held at 90 deg by a stiff hand for 2 s, then released hands-off."""
    runs = {}
    for key, kfc in (("without_tfc", 0.0), ("with_tfc", 0.02)):
        law = make_law("current_based", {"kfc": kfc})
        hand = HoldingHand(RELEASE_ANGLE, 100.0, 2.0, until=HOLD_S)
        result = simulate(law, plant, duration=HOLD_S + RELEASE_S, hand=hand, theta0=RELEASE_ANGLE)
        start = int(round(HOLD_S / plant.dt))
        motion = f"held at {RELEASE_ANGLE / DEG:.0f} deg for {HOLD_S:g} s, released hands-off for {RELEASE_S:g} s"
        runs[key] = Run(f"K_fc = {kfc:g}", motion, result, start)
    return runs


def walls(plant: PlantParams) -> Run:
    """Fig. 17: one constant-rate cycle pushed past each lock by WALL_OVERTRAVEL."""
    w = WallParams()
    motion = Triangle(w.lock_angle + WALL_OVERTRAVEL, 90 * DEG)
    r = simulate(make_law("current_based", walls=w), plant, duration=motion.period, motion=motion)
    run = Run("current-based with walls", motion.describe(), r)
    run.extra["wall"] = np.array([wall_torque(th, om, w) for th, om in zip(r.theta, r.omega)])
    run.extra["walls"] = w
    return run


@dataclass
class PaperRuns:
    tracking: dict[str, Run]
    profiles: dict[str, Run]
    comparison: dict[str, Run]
    frequency: dict[str, dict[float, Run]]
    release: dict[str, Run]
    walls: Run


def run_all(plant: PlantParams | None = None, *, quick: bool = False) -> PaperRuns:
    """Every simulation of Figs. 8-17 (quick: fewer cycles and sweep frequencies, for smoke tests)."""
    plant = plant or PlantParams()
    cycles = 2 if quick else 3
    freqs = (0.2, 1.0, 2.0) if quick else SWEEP_HZ
    return PaperRuns(
        tracking=tracking(plant, cycles),
        profiles=profiles(plant, 2),
        comparison=comparison(plant, cycles),
        frequency=frequency(plant, freqs),
        release=release(plant),
        walls=walls(plant),
    )


def _deg(x: float) -> float:
    return round(math.degrees(x), 3) if math.isfinite(x) else math.nan


def hysteresis(run: Run, torque: str) -> float:
    """Hysteresis half-width [rad] of the run's analysed part against `torque` ("tau_law" or "tau_hand")."""
    return metrics.hysteresis_half_width(run.part("theta"), run.part(torque))


def _amplitude_ratio(run: Run) -> float:
    """Peak roadwheel angle over peak commanded angle (theta_hw / N): 1 when the roadwheel follows."""
    command = np.max(np.abs(run.part("theta"))) / run.result.steering_ratio
    return float(np.max(np.abs(run.part("theta_rw"))) / command)


def numbers(runs: PaperRuns) -> dict[str, Any]:
    """paper.json: our numbers, each with the motion it was measured at."""
    tr = runs.tracking["contact"]
    n = tr.result.steering_ratio
    peak, rms = metrics.tracking_error(tr.part("theta") / n, tr.part("theta_rw"))
    nc = runs.tracking["no_contact"]
    peak_nc, rms_nc = metrics.tracking_error(nc.part("theta") / n, nc.part("theta_rw"))
    comp = runs.comparison
    prof = runs.profiles
    sweep = runs.frequency
    rel = runs.release
    wall = runs.walls
    contact_part = wall.extra["wall"][wall.start:]

    def torque_at(run: Run, angle: float) -> float:
        """|tau_law| where the rising branch passes `angle` (interpolated)."""
        th, tau, om = run.part("theta"), run.part("tau_law"), run.part("omega")
        up = om > 0
        if not np.any(up):
            return math.nan
        order = np.argsort(th[up])
        return float(abs(np.interp(angle, th[up][order], tau[up][order])))

    fig13 = {k.split("_")[-1]: round(torque_at(r, 90 * DEG - 1e-3), 4) for k, r in prof.items() if k.startswith("fig13")}
    return {
        "tracking_error_rad": round(peak, 5),
        "tracking_error_rms_rad": round(rms, 5),
        "tracking_error_no_contact_rad": round(peak_nc, 5),
        "tracking_error_no_contact_rms_rad": round(rms_nc, 5),
        "tracking_error_handwheel_frame_rad": round(peak * n, 5),
        "tracking_amplitude_ratio": round(_amplitude_ratio(tr), 4),
        "tracking_amplitude_ratio_no_contact": round(_amplitude_ratio(nc), 4),
        "hysteresis_deg": {law: _deg(hysteresis(r, "tau_law")) for law, r in comp.items()},
        "hysteresis_felt_deg": {law: _deg(hysteresis(r, "tau_hand")) for law, r in comp.items()},
        "hysteresis_by_frequency_deg": {
            law: {f"{f:g}": _deg(hysteresis(r, "tau_hand")) for f, r in runs_f.items()} for law, runs_f in sweep.items()
        },
        "rectangularity_no_contact": round(metrics.rectangularity(prof["fig09"].part("theta"), prof["fig09"].part("tau_law")), 4),
        "rectangularity_contact": round(metrics.rectangularity(prof["fig10"].part("theta"), prof["fig10"].part("tau_law")), 4),
        "feedback_at_45_90_deg_nm": {
            key: [round(torque_at(prof[key], a), 4) for a in (45 * DEG, 90 * DEG - 1e-3)] for key in ("fig10", "fig11")
        },
        "feedback_at_90_deg_by_kfc_nm": fig13,
        "free_control_overshoot_deg": {k: _deg(metrics.overshoot(r.part("theta"))) for k, r in rel.items()},
        "free_control_residual_deg": {k: _deg(metrics.residual_angle(r.part("theta"))) for k, r in rel.items()},
        "free_control_return_time_s": {
            k: round(metrics.return_time(r.part("t"), r.part("theta"), 0.1), 4) for k, r in rel.items()
        },
        "wall_peak_torque_nm": round(metrics.peak_abs(contact_part), 4),
        "wall_penetration_deg": round(WALL_OVERTRAVEL / DEG, 3),
        "peak_lateral_accel_g": round(metrics.peak_abs(tr.part("lateral_accel")) / 9.81, 4),
        "motions": {
            "tracking_error_rad": f"{tr.motion}, current-based, tyre contact at {tr.result.speed * 3.6:g} km/h; "
                                  "peak of theta_hw/N - delta (roadwheel frame) after the first cycle",
            "tracking_error_no_contact_rad": f"{nc.motion}, tyre contact off",
            "tracking_amplitude_ratio": "the same runs (with and without tyre contact): peak |delta| over peak |theta_hw|/N",
            "hysteresis_deg": f"{comp['current_based'].motion}, half-width at zero handwheel-motor torque, after the first cycle",
            "hysteresis_felt_deg": f"{comp['current_based'].motion}, half-width at zero hand torque (law plus handwheel dynamics)",
            "hysteresis_by_frequency_deg": f"sine +-{SWEEP_AMPLITUDE / DEG:.0f} deg, second cycle, zero hand torque",
            "rectangularity": f"{prof['fig09'].motion}, loop area over its bounding box, current only",
            "feedback_at_45_90_deg_nm": f"{prof['fig10'].motion}, |motor torque| on the rising branch",
            "free_control_overshoot_deg": rel["with_tfc"].motion + "; largest excursion past centre",
            "wall_peak_torque_nm": f"{wall.motion}, peak |tau_ll| (eq. 10) with K_lock = {wall.extra['walls'].k_lock:g}",
        },
    }


def claims(nums: dict[str, Any]) -> list[dict[str, str]]:
    """The table printed by `study paper`: each claim of the paper beside our number and a verdict."""
    h, hf = nums["hysteresis_deg"], nums["hysteresis_felt_deg"]
    fo = nums["free_control_overshoot_deg"]
    by_f = nums["hysteresis_by_frequency_deg"]["current_based"]
    f_lo, f_hi = min(by_f, key=float), max(by_f, key=float)
    fb10, fb11 = nums["feedback_at_45_90_deg_nm"]["fig10"], nums["feedback_at_45_90_deg_nm"]["fig11"]
    kfc = nums["feedback_at_90_deg_by_kfc_nm"]

    def verdict(ok: bool) -> str:
        return "reproduced" if ok else "NOT reproduced"

    return [
        {"figure": "8", "claim": "tracking error about 0.06 rad",
         "ours": f"{nums['tracking_error_rad']:.3f} rad peak, {nums['tracking_error_rms_rad']:.3f} rms (roadwheel frame); "
                 f"{nums['tracking_error_no_contact_rad']:.3f} without tyre contact",
         "verdict": verdict(0.03 <= nums["tracking_error_rad"] <= 0.09)},
        {"figure": "8", "claim": "a good position tracking is achieved (the roadwheel follows the handwheel)",
         "ours": f"the roadwheel reaches {100 * nums['tracking_amplitude_ratio']:.0f} % of the commanded angle under "
                 f"tyre load ({100 * nums['tracking_amplitude_ratio_no_contact']:.0f} % without), peak over peak",
         "verdict": verdict(nums["tracking_amplitude_ratio"] >= 0.9)},
        {"figure": "9", "claim": "rectangular profile without tyre contact",
         "ours": f"rectangularity {nums['rectangularity_no_contact']:.2f} (1 = rectangle; {nums['rectangularity_contact']:.2f} with contact)",
         "verdict": verdict(nums["rectangularity_no_contact"] > 0.85)},
        {"figure": "10", "claim": "feedback grows with angle (tyre contact)",
         "ours": f"{fb10[0]:.2f} N m at 45 deg, {fb10[1]:.2f} at 90 deg",
         "verdict": verdict(fb10[1] > fb10[0])},
        {"figure": "11", "claim": "assist lightens the wheel at larger angle",
         "ours": f"{fb11[1]:.2f} vs {fb10[1]:.2f} N m at 90 deg",
         "verdict": verdict(fb11[1] < fb10[1])},
        {"figure": "12", "claim": "hysteresis of the proposed method +-5 deg",
         "ours": f"+-{h['current_based']:.1f} deg (motor torque), +-{hf['current_based']:.1f} deg (felt)",
         "verdict": verdict(2.5 <= h["current_based"] <= 7.5)},
        {"figure": "12", "claim": "hysteresis of the torque map +-10 deg",
         "ours": f"+-{h['torque_map']:.1f} deg (motor torque: a static map has none), +-{hf['torque_map']:.1f} deg (felt)",
         "verdict": verdict(5.0 <= hf["torque_map"] <= 15.0) + " (felt torque only)"},
        {"figure": "12", "claim": "the proposed method has less hysteresis than the torque map",
         "ours": f"motor torque {h['current_based']:.1f} vs {h['torque_map']:.1f} deg, "
                 f"felt {hf['current_based']:.1f} vs {hf['torque_map']:.1f} deg",
         "verdict": verdict(hf["current_based"] < hf["torque_map"])},
        {"figure": "13", "claim": "K_fc 0.01/0.02/0.03 changes the feedback magnitude",
         "ours": ", ".join(f"{k}: {v:.2f} N m" for k, v in kfc.items()) + " at 90 deg",
         "verdict": verdict(max(kfc.values()) > 1.05 * min(kfc.values()))},
        {"figure": "14", "claim": "steering torque significantly affected by handwheel frequency",
         "ours": f"felt hysteresis +-{by_f[f_lo]:.1f} deg at {f_lo} Hz, +-{by_f[f_hi]:.1f} deg at {f_hi} Hz",
         "verdict": verdict(by_f[f_hi] > 2 * by_f[f_lo])},
        {"figure": "15-16", "claim": "free-control torque significantly reduces the oscillation",
         "ours": f"overshoot {fo['without_tfc']:.2f} deg without, {fo['with_tfc']:.2f} deg with T_fc",
         "verdict": verdict(fo["with_tfc"] < 0.5 * fo["without_tfc"])},
        {"figure": "17", "claim": "walls give a bigger torque at the lock",
         "ours": f"{nums['wall_peak_torque_nm']:.2f} N m at {nums['wall_penetration_deg']:g} deg past the lock",
         "verdict": verdict(nums["wall_peak_torque_nm"] > 1.0)},
    ]
