"""The ODrive handwheel driver (`--handwheel odrive`): an ODrive axis in torque control over CANSimple.

The messages come from odrive.dbc through cantools (protocol.handwheel.cansimple). Connect asks
for the firmware version (a remote Get_Version, recorded in session.json), puts the axis in IDLE,
sets torque control with passthrough input and the current and velocity limits, and waits for
the first encoder estimate and heartbeat. Each cycle sends Set_Input_Torque (the wheel torque
through the gear: tau_motor = tau_wheel / (ratio x efficiency)), which also feeds the ODrive's
watchdog; the ODrive sends the encoder estimates and Iq every cycle and its heartbeat (axis state
and errors) at the rates configured in it. Before any torque can be commanded, connect confirms the
ODrive's watchdog (`watchdog_check`, on by default): it arms the axis at zero torque, stops sending
for the watchdog time plus a margin, requires a heartbeat reporting the axis disarmed with
WATCHDOG_TIMER_EXPIRED, then clears the errors and leaves it in IDLE. `arm` clears the errors and requests closed-loop
control, confirmed by a heartbeat within a time limit; `disarm` and `close` request IDLE, `estop`
sends Estop. Axis errors become fault flags that the safety supervisor latches.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict
from typing import Any

import can

from protocol.handwheel import cansimple as cs
from protocol.handwheel.base import Fault, HandwheelState
from protocol.handwheel.drive import DriveHandwheel, open_drive
from protocol.handwheel.drive_params import PERIOD_S, OdriveConfig
from protocol.handwheel.odrive_node import OdriveFirmware, SimOdriveConfig
from study.errors import StudyError

#: the silence of the watchdog check beyond the ODrive's watchdog time [ms]
WATCHDOG_CHECK_MARGIN_MS = 5


class OdriveHandwheel(DriveHandwheel):
    """An ODrive axis in torque control over CANSimple; see docs/hardware.md section 11."""

    name = "odrive"
    config_class = OdriveConfig
    frame_checks = frozenset()  # CANSimple frames carry no checksum or counter: the bus's CRC guards them

    def __init__(self, bus_options: Mapping[str, Any] | None = None, *, sim_watchdog: bool = True,
                 **options: Any) -> None:
        self.sim_watchdog = bool(sim_watchdog)  # the simulated axis's enable_watchdog (False: a lab's omission)
        self.watchdog_check: dict[str, Any] = {"enabled": False}
        super().__init__(bus_options, **options)
        node = self.config.node_id
        self._torque_id = cs.frame_id(node, "Set_Input_Torque")
        self.command_ids = frozenset({self._torque_id})
        self.version: dict[str, int] | None = None
        self.heartbeats = 0
        self._axis_error = 0
        self._axis_state = 0
        self._pos = self._vel = 0.0
        self._iq = math.nan
        self._estop_request = False

    @property
    def max_speed_rad_s(self) -> float:  # type: ignore[override]
        """Vel_Estimate is a float32 of motor rev/s: far beyond any wheel speed."""
        return 3.4e38 * self.config.rad_per_rev

    @property
    def device_watchdog_ms(self) -> float:
        """The ODrive's watchdog time plus one heartbeat: when the host can know the axis disarmed."""
        return float(self.config.watchdog_timeout_ms + self.config.heartbeat_rate_ms)

    def _heartbeat_period_s(self) -> float:
        return self.config.heartbeat_rate_ms * 1e-3

    # -- connection ------------------------------------------------------------------------------

    def make_node(self, bus: can.BusABC) -> OdriveFirmware:
        cfg = self.config
        sim = SimOdriveConfig(wheel=self.wheel, node_id=cfg.node_id, period_s=PERIOD_S, gear_ratio=cfg.gear_ratio,
                              gear_efficiency=cfg.gear_efficiency, torque_constant_nm_a=cfg.torque_constant_nm_a,
                              counts_per_rev=cfg.counts_per_rev, watchdog_timeout_s=cfg.watchdog_timeout_ms * 1e-3,
                              encoder_rate_ms=cfg.encoder_rate_ms, iq_rate_ms=cfg.iq_rate_ms,
                              heartbeat_rate_ms=cfg.heartbeat_rate_ms, enable_watchdog=self.sim_watchdog)
        return OdriveFirmware(sim, theta0=self.theta0)

    def _bring_up(self) -> None:
        """Ask the version, IDLE, torque control with passthrough, the limits; await estimates, heartbeat, version."""
        self._connected = True
        self._t0 = time.monotonic()
        node, cfg = self.config.node_id, self.config
        self._send_remote("Get_Version")
        self._send_frame("Set_Axis_State", Axis_Requested_State=cs.AXIS_STATE_IDLE)
        self._send_frame("Set_Controller_Mode", Control_Mode=cs.CONTROL_MODE_TORQUE,
                         Input_Mode=cs.INPUT_MODE_PASSTHROUGH)
        self._send_frame("Set_Limits", Velocity_Limit=cfg.velocity_limit_rev_s, Current_Limit=cfg.current_limit_a)
        deadline = time.monotonic() + self.connect_timeout_s
        while self._cycle() is None or self.heartbeats == 0 or self.version is None:
            if time.monotonic() > deadline:
                bus = self.link.config
                missing = [what for what, ok in (("encoder estimates", self._state is not None),
                                                 ("heartbeat", self.heartbeats > 0),
                                                 ("version", self.version is not None)) if not ok]
                raise StudyError(f"no {', '.join(missing)} from ODrive node {node} on {bus['interface']} channel "
                                 f"{bus['channel']!r} within {self.connect_timeout_s:g} s: check its power, "
                                 "axis.config.can.node_id, the cyclic message rates, the termination and the bitrate.")
        if cfg.watchdog_check:
            self._confirm_watchdog()

    def _confirm_watchdog(self) -> None:
        """Arm at zero torque, fall silent, require the watchdog's disarm; clear it and leave the axis IDLE."""
        cfg, node = self.config, self.config.node_id
        silence_ms = cfg.watchdog_timeout_ms + WATCHDOG_CHECK_MARGIN_MS
        self.watchdog_check = {"enabled": True, "confirmed": False, "silence_ms": silence_ms}
        if not self._request_closed_loop():
            self._go_idle()
            raise StudyError(f"ODrive node {node} refused closed-loop control (axis error 0x{self._axis_error:08X}: "
                             f"{', '.join(cs.error_names(self._axis_error)) or 'none'}), so its watchdog could not "
                             "be confirmed at connect: release the e-stop and clear the axis's errors in odrivetool.")
        self._silent_for(silence_ms * 1e-3)
        seen = self.heartbeats
        self._silent_for(3 * self._heartbeat_period_s(), until=lambda: self.heartbeats > seen)
        tripped = (self.heartbeats > seen and self._axis_state != cs.AXIS_STATE_CLOSED_LOOP_CONTROL
                   and bool(self._axis_error & cs.WATCHDOG_TIMER_EXPIRED))
        self._go_idle()
        self.watchdog_check |= {"confirmed": tripped, "axis_state": self._axis_state,
                                "axis_error": f"0x{self._axis_error:08X}", "errors": cs.error_names(self._axis_error)}
        self.link.note({"event": "odrive_watchdog_check", **self.watchdog_check})
        if not tripped:
            raise StudyError(f"ODrive node {node} stayed armed through {silence_ms} ms without input, so its watchdog "
                             "is off: set axis.config.watchdog_timeout (e.g. "
                             f"{cfg.watchdog_timeout_ms * 1e-3:g} s) and axis.config.enable_watchdog = True in "
                             "odrivetool, save the configuration and reconnect (docs/hardware.md section 11).")
        self._clear_after_check()

    def _go_idle(self) -> None:
        """Zero torque and IDLE, awaiting (silently) a heartbeat that reports the axis out of closed loop."""
        self._shut_down()
        seen = self.heartbeats
        self._silent_for(3 * self._heartbeat_period_s(), until=lambda: self.heartbeats > seen and
                         self._axis_state != cs.AXIS_STATE_CLOSED_LOOP_CONTROL)

    def _clear_after_check(self) -> None:
        """Clear the watchdog's error and await a heartbeat reporting it gone (zero-torque cycles, IDLE)."""
        self._send_frame("Clear_Errors", Identify=0)
        seen = self.heartbeats
        limit_s = 3 * self._heartbeat_period_s()
        deadline = time.monotonic() + limit_s
        for _ in range(math.ceil(limit_s / self.period) if self.lockstep else 1 << 30):
            self._cycle()
            if self.heartbeats > seen and not self._axis_error:
                return
            if not self.lockstep and time.monotonic() > deadline:
                break
        raise StudyError(f"ODrive node {self.config.node_id} kept axis error 0x{self._axis_error:08X} after "
                         "Clear_Errors following the watchdog check: check its e-stop input and errors in odrivetool.")

    def _silent_for(self, seconds: float, until: Callable[[], bool] | None = None) -> None:
        """Let `seconds` pass sending no input torque (the frames of the drive are read), or until `until()`."""
        deadline = time.monotonic() + seconds
        for _ in range(math.ceil(seconds / self.period - 1e-9) if self.lockstep else 1 << 30):
            if self.lockstep:
                self.step(self.period)
            else:
                time.sleep(self.period)
            self.read()
            if until is not None and until():
                return
            if not self.lockstep and time.monotonic() > deadline:
                return

    def _shut_down(self) -> None:
        """Zero torque, then IDLE."""
        self._send_frame("Set_Input_Torque", Input_Torque=0.0)
        self._send_frame("Set_Axis_State", Axis_Requested_State=cs.AXIS_STATE_IDLE)

    # -- frames ----------------------------------------------------------------------------------

    def _send_frame(self, name: str, **signals: Any) -> None:
        frame_id, data = cs.encode(self.config.node_id, name, **signals)
        self.link.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, is_rx=False))

    def _send_remote(self, name: str) -> None:
        message = cs.database().get_message_by_name(name)
        self.link.send(can.Message(arbitration_id=cs.frame_id(self.config.node_id, name), is_remote_frame=True,
                                   dlc=message.length, is_extended_id=False, is_rx=False))

    def _on_frame(self, msg: can.Message) -> None:
        decoded = cs.decode(msg.arbitration_id, msg.data)
        if decoded is None:
            node, _ = cs.split(msg.arbitration_id)
            if node == self.config.node_id and not msg.is_extended_id:
                self._reject(msg.arbitration_id, "unknown_or_wrong_length")
            return
        node, name, sig = decoded
        if node != self.config.node_id:
            return
        if name == "Get_Encoder_Estimates":
            self._pos, self._vel = sig["Pos_Estimate"], sig["Vel_Estimate"]
            self._fresh = True
        elif name == "Get_Iq":
            self._iq = sig["Iq_Measured"]
        elif name == "Heartbeat":
            self.heartbeats += 1
            error, state = int(sig["Axis_Error"]), int(sig["Axis_State"])
            if error != self._axis_error and error:
                self.link.note({"event": "odrive_axis_error", "axis_error": f"0x{error:08X}",
                                "errors": cs.error_names(error), "axis_state": state})
            self._axis_error, self._axis_state = error, state
            self._fresh = True
        elif name == "Get_Version":
            self.version = {k.lower(): int(v) for k, v in sig.items()}

    def _decode(self) -> HandwheelState:
        cfg = self.config
        faults = cs.faults_of(self._axis_error)
        if self._axis_state != cs.AXIS_STATE_CLOSED_LOOP_CONTROL:
            faults |= Fault.NOT_ARMED
        if self._estop_request:
            faults |= Fault.ESTOP
        if self.link.health.error:
            faults |= Fault.BUS
        return HandwheelState(self._time(), self._pos * cfg.rad_per_rev, self._vel * cfg.rad_per_rev, self._iq,
                              faults, self.statuses & 0xFF)

    def _send_setpoint(self, tau: float) -> None:
        """Set_Input_Torque with the motor torque behind the gear (float32: any finite value encodes)."""
        data = cs.database().get_message_by_name("Set_Input_Torque").encode(
            {"Input_Torque": tau / self.config.wheel_per_motor_nm})
        self.link.send(can.Message(arbitration_id=self._torque_id, data=data, is_extended_id=False, is_rx=False))

    # -- operator actions ------------------------------------------------------------------------

    def arm(self) -> None:
        """Clear errors, torque control, request CLOSED_LOOP_CONTROL; confirmed by a heartbeat within
        three heartbeat periods. A refusal (an error it keeps, e.g. a held e-stop) is journalled and the
        axis is sent to IDLE; its status then keeps the torque at zero."""
        if self._closed or not self._connected:
            return
        self._estop_request = False
        if self._request_closed_loop():
            return
        self.link.note({"event": "odrive_arm_refused", "axis_state": self._axis_state,
                        "axis_error": f"0x{self._axis_error:08X}", "errors": cs.error_names(self._axis_error)})
        self._send_frame("Set_Axis_State", Axis_Requested_State=cs.AXIS_STATE_IDLE)

    def _request_closed_loop(self) -> bool:
        """Clear errors, torque control, CLOSED_LOOP_CONTROL at zero torque; True once a heartbeat confirms it."""
        self._send_frame("Clear_Errors", Identify=0)
        self._send_frame("Set_Controller_Mode", Control_Mode=cs.CONTROL_MODE_TORQUE,
                         Input_Mode=cs.INPUT_MODE_PASSTHROUGH)
        self._send_frame("Set_Axis_State", Axis_Requested_State=cs.AXIS_STATE_CLOSED_LOOP_CONTROL)
        limit_s = 3 * self.config.heartbeat_rate_ms * 1e-3
        deadline = time.monotonic() + limit_s
        seen = self.heartbeats
        for _ in range(math.ceil(limit_s / self.period) if self.lockstep else 1 << 30):
            self._cycle()
            if self.heartbeats > seen:
                return self._axis_state == cs.AXIS_STATE_CLOSED_LOOP_CONTROL and not self._axis_error
            if not self.lockstep and time.monotonic() > deadline:
                break
        return False

    def disarm(self) -> None:
        if not self._closed and self._connected:
            self._send_setpoint(0.0)
            self._send_frame("Set_Axis_State", Axis_Requested_State=cs.AXIS_STATE_IDLE)

    def estop(self) -> None:
        """Estop now (the axis latches ESTOP_REQUESTED until Clear_Errors at the next arm)."""
        self._estop_request = True
        if not self._closed and self._connected:
            self._send_frame("Estop")

    # -- provenance ------------------------------------------------------------------------------

    def stats(self) -> dict[str, Any]:
        return {**super().stats(), "heartbeats": self.heartbeats}

    def settings(self) -> dict:
        return {
            "driver": "odrive", "simulated": self.simulated, **self.link.describe(),
            "drive": asdict(self.config) | {"max_wheel_torque_nm": self.config.max_wheel_torque_nm},
            "identity": dict(self.version or {}),
            "watchdog_check": dict(self.watchdog_check),
            "dbc_sha256": hashlib.sha256(cs.DBC_PATH.read_bytes()).hexdigest(),
        }


def open_odrive(options: Mapping[str, Any]) -> OdriveHandwheel:
    """The registry's factory (protocol.handwheel.drive.open_drive)."""
    return open_drive(OdriveHandwheel, options)
