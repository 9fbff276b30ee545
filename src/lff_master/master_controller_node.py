"""The ``master_controller`` node: the master side of the teleoperation loop at ``rate_hz`` (1 kHz).

Per tick, exactly like the offline lockstep simulation (``lff_bringup.offline.lockstep``), one call of the core's
:meth:`~lff_master.core.controller.MasterController.step` with the parameter snapshot in force:

- inputs: the newest handle F/T sample (``None`` when no new sample arrived since the last tick: the
  conditioner holds), the newest device twist V_m, and the newest slave data received (F_c, F_e, E_in^S),
  each validated on arrival (:mod:`lff_common.safety`; rejected samples are counted, the last good
  value is held);
- safety: the supervisor's fade (F/T / twist watchdogs, e-stop), slave_fade, alpha_scale and
  extra damping (slave-data watchdog fallback) go into ``MasterInputs``;
- outputs: the force command, what the slave receives (V_m, F_h, the master port energy with x_m as the
  position; x_m is integrated by the core from V_m) and ``MasterState`` (every tick, every field).

Topics (absolute, remappable): subscribes ``/lff/master/ft_wrench`` (``types.ft_wrench``: WrenchStamped in
frame ``ft_frame_id``, or Wrench), ``/lff/master/device_twist`` (``types.device_twist``: Twist or TwistStamped,
in ``command_frame_id``), ``/lff/master/device_position`` (``types.device_position``: PoseStamped in
``command_frame_id`` or Point; only when not ``none``: the measured x_m), ``/lff/master/from_slave/{wrench,
coupling_wrench, energy, twist}`` (the energy's position is x_s; x_s and the twist V_s feed the four-channel
coupling), ``/lff/estop``; publishes ``/lff/master/force_command`` (``types.force_command``: WrenchStamped,
Wrench or Float64MultiArray), ``/lff/master/to_slave/{twist, wrench, energy}``, ``/lff/master/state``.
Services ``~/estop``, ``~/reset``. See docs/nodes.md and docs/hardware.md (the driver types).
"""

from __future__ import annotations

import math
import time
import traceback
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import Twist, WrenchStamped
from rclpy._rclpy_pybind11 import RCLError
from rclpy.node import Node

from lff_common.driver_msgs import NO_POSITION, check_position_dof, command_encoder
from lff_common.msg_convert import (
    MasterStatePacker,
    PortEnergyPacker,
    TwistPacker,
    WrenchStampedPacker,
    driver_input_parser,
    message_class,
    parse_twist,
    parse_wrench_stamped,
)
from lff_common.node_support import ControlNode, EstopInterface, energy_callback, raw_publish, run_node, sample_callback
from lff_common.qos import CONTROL_PUB_QOS, CONTROL_SUB_QOS, DIAGNOSTICS_QOS
from lff_common.ros_params import ParamSnapshot, Snapshot
from lff_interfaces.msg import MasterState, PortEnergy

from .core.controller import MasterController, MasterInputs, MasterParams
from .core.controller import warm_up as warm_up_kernels
from lff_common.safety import InputValidator, SafetyParams, SafetySupervisor, SeqWindow
from .params import MASTER_CONTROLLER_PARAMS, master_params_from_values, safety_params_from_values

__all__ = ["MasterControllerNode", "MasterConfig", "build_master_config", "TRACE_FIELDS", "main"]

# clean shutdown: how long the node waits for reliable readers of the force command to acknowledge the
# ramp and the final zero (returns as soon as they have; best-effort readers, the control path, never wait)
ACK_WAIT_S = 1.0

TOPICS = {
    "ft": "/lff/master/ft_wrench",
    "twist": "/lff/master/device_twist",
    "position": "/lff/master/device_position",
    "command": "/lff/master/force_command",
    "slave_wrench": "/lff/master/from_slave/wrench",
    "slave_coupling": "/lff/master/from_slave/coupling_wrench",
    "slave_energy": "/lff/master/from_slave/energy",
    "slave_twist": "/lff/master/from_slave/twist",
    "to_slave_twist": "/lff/master/to_slave/twist",
    "to_slave_wrench": "/lff/master/to_slave/wrench",
    "to_slave_energy": "/lff/master/to_slave/energy",
    "state": "/lff/master/state",
}
LOCAL_INPUTS = ("ft", "twist")
REMOTE_INPUTS = ("slave_wrench", "slave_coupling", "slave_energy")
TRACE_FIELDS = (
    "t", "f_h", "f_e_received", "f_c_received", "alpha", "alpha_dot", "gamma", "p_obs", "e_obs_gain", "beta",
    "x_m", "v_m", "force_command", "f_m", "fade", "slave_fade",
)


@dataclass(frozen=True)
class MasterConfig:
    master: MasterParams
    safety: SafetyParams


def build_master_config(v: Mapping[str, Any]) -> MasterConfig:
    """The node's snapshot; raises ValueError (with the reason) on inconsistent values."""
    check_position_dof(str(v["types.device_position"]), int(v["n_dof"]))
    if float(v["ft.saturation"]) > float(v["ft.max_abs"]):
        raise ValueError(
            f"ft.saturation ({v['ft.saturation']} N) must not exceed ft.max_abs ({v['ft.max_abs']} N): "
            "samples beyond ft.max_abs are rejected, so the saturation would never act"
        )
    return MasterConfig(master=master_params_from_values(v), safety=safety_params_from_values(v))


class MasterControllerNode(ControlNode, Node):
    """Master controller at ``rate_hz``; see the module docstring and docs/nodes.md."""

    TRACE_FIELDS = TRACE_FIELDS

    def __init__(self, *, node_name: str = "master_controller", **kwargs: Any) -> None:
        super().__init__(node_name, MASTER_CONTROLLER_PARAMS, build_master_config, **kwargs)
        self._params: ParamSnapshot[MasterConfig]
        v = self._params.current.values
        cfg = self._params.current.built
        n = self.n_dof
        self.controller = MasterController(n, self.dt)
        warm_up_kernels(n)  # compiled (or loaded from the cache) here, not in the first control tick
        self._frame_id = str(v["frame_id"])
        self._command_frame = str(v["command_frame_id"])

        # validators (one per subscribed stream) and the supervisor
        self._val = {
            "ft": InputValidator("ft_wrench", n),
            "twist": InputValidator("device_twist", n),
            "slave_wrench": InputValidator("slave wrench F_e", n),
            "slave_coupling": InputValidator("slave coupling F_c", n),
            "slave_energy": InputValidator("slave energy", n),
            "slave_twist": InputValidator("slave twist V_s", n),
            "position": InputValidator("device_position", n),
        }
        self.types = {k: str(v[f"types.{k}"]) for k in ("ft_wrench", "device_twist", "force_command", "device_position")}
        self._has_position = self.types["device_position"] != NO_POSITION
        self._configure_validators(v, cfg)
        self.supervisor = SafetySupervisor(LOCAL_INPUTS, REMOTE_INPUTS, cfg.safety, remote_label="slave data")
        self._state_out = self.supervisor.update(time.monotonic(), cfg.safety)
        self._out_of_order = 0
        self._controller_errors = 0

        # newest accepted samples (held between arrivals; each accepted sample is a new array, so a new
        # F/T sample is recognised by identity)
        zero = np.zeros(n)
        self._ft: np.ndarray = zero.copy()
        self._ft_used: np.ndarray | None = self._ft
        self._v_m = zero.copy()
        self._x_meas: np.ndarray = zero.copy()  # newest measured device position, new array per sample
        self._x_meas_used: np.ndarray | None = self._x_meas
        self._x_measured_ticks = 0
        self._f_e = zero.copy()
        self._f_c = zero.copy()
        self._e_s = zero.copy()
        self._x_s = zero.copy()  # delayed slave position and velocity (four-channel)
        self._v_s = zero.copy()
        self._e_seq = SeqWindow(self.rate_hz)
        self._zero = zero
        self._last_step = None
        self._t_tick = 0.0
        self._last_cmd: np.ndarray = zero   # the last force command published, and when (steady clock)
        self._last_cmd_s: float | None = None
        self._shutdown_fade: dict[str, Any] | None = None
        self._stop_s: float | None = None      # steady time of the stop request, and of the first zero after it
        self._zero_s: float | None = None

        # publishers: everything at 1 kHz is serialised here (raw CDR bytes, msg_convert), MasterState too
        self._pub_cmd = self.create_publisher(message_class(self.types["force_command"]), TOPICS["command"],
                                              CONTROL_PUB_QOS)
        self._pub_twist = self.create_publisher(Twist, TOPICS["to_slave_twist"], CONTROL_PUB_QOS)
        self._pub_wrench = self.create_publisher(WrenchStamped, TOPICS["to_slave_wrench"], CONTROL_PUB_QOS)
        self._pub_energy = self.create_publisher(PortEnergy, TOPICS["to_slave_energy"], CONTROL_PUB_QOS)
        self._pub_state = self.create_publisher(MasterState, TOPICS["state"], DIAGNOSTICS_QOS)
        self._pack_cmd = command_encoder(self.types["force_command"], self._command_frame, n)
        self._pack_twist = TwistPacker()
        self._pack_wrench = WrenchStampedPacker(self._frame_id)
        self._pack_energy = PortEnergyPacker(self._frame_id, n)
        self._pack_state = MasterStatePacker(self._frame_id, n)
        self._send_cmd, self._send_twist, self._send_wrench, self._send_energy, self._send_state = (
            raw_publish(p) for p in (self._pub_cmd, self._pub_twist, self._pub_wrench, self._pub_energy, self._pub_state))

        # subscriptions: raw CDR (parsed in msg_convert), one-argument callbacks (a (msg, info) callback
        # crashes the EventsExecutor)
        # the device's driver inputs in their declared types (parsers return no stamp/frame for the types
        # without a header: then no frame check, and the arrival time feeds the watchdog)
        self._on_ft = sample_callback(self, "ft", "_ft", driver_input_parser(self.types["ft_wrench"]))
        self._on_twist = sample_callback(self, "twist", "_v_m", driver_input_parser(self.types["device_twist"]))
        # the measured position: validated, no watchdog of its own (without new samples x_m integrates V_m)
        self._on_position = sample_callback(self, "position", "_x_meas",
                                            driver_input_parser(self.types["device_position"]), feed=False) \
            if self._has_position else None
        self._on_slave_wrench = sample_callback(self, "slave_wrench", "_f_e", parse_wrench_stamped)
        self._on_slave_coupling = sample_callback(self, "slave_coupling", "_f_c", parse_wrench_stamped)
        self._on_slave_energy = energy_callback(self, "slave_energy", self._e_seq, self._energy_plausible,
                                                self._accept_energy)
        # V_s of the four-channel coupling: validated, held, no watchdog of its own (the slave's wrench,
        # coupling and energy streams carry the slave's liveness)
        self._on_slave_twist = sample_callback(self, "slave_twist", "_v_s", parse_twist, stamped=False, feed=False)
        # (V_s only with the four-channel architecture, read-only: a 1 kHz subscription P-Fc does not need
        # costs every tick of a composed graph)
        four_channel = cfg.master.architecture == "four_channel"
        for key, mtype, cb in (
            ("ft", message_class(self.types["ft_wrench"]), self._on_ft),
            ("twist", message_class(self.types["device_twist"]), self._on_twist),
            ("slave_wrench", WrenchStamped, self._on_slave_wrench),
            ("slave_coupling", WrenchStamped, self._on_slave_coupling),
            ("slave_energy", PortEnergy, self._on_slave_energy),
        ) + ((("slave_twist", Twist, self._on_slave_twist),) if four_channel else ()) + (
            (("position", message_class(self.types["device_position"]), self._on_position),) if self._has_position else ()):
            self.create_subscription(mtype, TOPICS[key], cb, CONTROL_SUB_QOS, raw=True)
        self.estop = EstopInterface(self, self.supervisor)

        self._timer = self._steady_timer(self._tick)
        self.get_logger().info(
            f"master controller: {n} DoF at {self.rate_hz:g} Hz, schedule {cfg.master.schedule.kind}, "
            f"passivity {cfg.master.passivity.method}, {cfg.master.architecture} C2 {cfg.master.c2:g}; expecting F/T in frame "
            f"{v['ft_frame_id']!r}; driver types: F/T {self.types['ft_wrench']}, twist {self.types['device_twist']}, "
            f"command {self.types['force_command']}, position {self.types['device_position']}; "
            f"state {self._state_out.state} ({self._state_out.reason})"
        )

    # ------------------------------------------------------------------ parameters
    def _configure_validators(self, v: Mapping[str, Any], cfg: MasterConfig) -> None:
        ft_frame, slave_frame = str(v["ft_frame_id"]), str(v["safety.slave_frame_id"])
        max_age, slave_age = float(v["safety.max_age_s"]), float(v["safety.slave_max_age_s"])
        f_slave = float(v["safety.max_slave_force"])
        self._val["ft"].configure(limit=cfg.master.ft.max_abs_N, max_age_s=max_age, frame_id=ft_frame)
        # (frame and age act only where the declared type has a header: TwistStamped, PoseStamped)
        self._val["twist"].configure(limit=float(v["safety.max_velocity"]), max_age_s=max_age,
                                     frame_id=str(v["command_frame_id"]))
        self._val["position"].configure(limit=float(v["safety.max_position"]), max_age_s=max_age,
                                        frame_id=str(v["command_frame_id"]))
        self._val["slave_wrench"].configure(limit=f_slave, max_age_s=slave_age, frame_id=slave_frame)
        self._val["slave_coupling"].configure(limit=f_slave, max_age_s=slave_age, frame_id=slave_frame)
        self._val["slave_energy"].configure(max_age_s=slave_age, frame_id=slave_frame)
        self._val["slave_twist"].configure(limit=float(v["safety.max_velocity"]))

    def _on_params_changed(self, old: Snapshot[MasterConfig], new: Snapshot[MasterConfig], changed: list[str]) -> None:
        self._configure_validators(new.values, new.built)
        text = ""
        a, b = old.built.master, new.built.master
        if (a.schedule.kind, a.passivity.method) != (b.schedule.kind, b.passivity.method):
            text = (f" (method {a.schedule.kind}/{a.passivity.method} -> {b.schedule.kind}/{b.passivity.method}"
                    + ("; gain-port observers reset" if a.passivity.method != b.passivity.method else "") + ")")
        self._log_params_changed(new, changed, text)

    # ------------------------------------------------------------------ inputs (node_support callbacks)
    def _energy_plausible(self, e_in: Any, _t: float) -> float | None:
        p_max = self.params.master.max_channel_power_W
        return None if self.controller.channel.plausible(e_in, self.controller.time_s, p_max) else p_max

    def _accept_energy(self, e_in: Any, x_s: Any) -> None:
        self._e_s = np.array(e_in)
        # PortEnergy.position is the slave's x_s (four-channel coupling); a wrong length keeps the last one,
        # the core rejects non-finite or absurd values
        if len(x_s) == self.n_dof:
            self._x_s = np.array(x_s)

    # ------------------------------------------------------------------ control tick
    def _tick(self) -> None:
        if not self.context.ok():
            return
        t_begin = self._stats.begin()
        cfg = self._params.current.built  # one snapshot per tick
        now = time.monotonic()
        out = self.supervisor.update(now, cfg.safety)
        if out.transition is not None:
            self._log_transition(out.transition)
        self._state_out = out

        ft = self._ft
        f_h_raw = ft if ft is not self._ft_used else None  # None: no new sample since the last tick
        self._ft_used = ft
        # a silent twist stream must not keep integrating x_m with a held velocity
        twist_ok = not self.supervisor.watchdog("twist").expired(now, cfg.safety.input_timeout_s)
        v_m = self._v_m if twist_ok else self._zero
        x_meas = self._x_meas
        x_new = x_meas if x_meas is not self._x_meas_used else None  # a new measured position since the last tick
        self._x_meas_used = x_meas
        try:
            step = self.controller.step(
                cfg.master,
                MasterInputs(
                    f_h_raw, v_m, self._f_c, self._f_e, self._e_s,
                    fade=out.fade, slave_fade=out.slave_fade, alpha_scale=out.alpha_scale,
                    extra_damping_Ns_m=out.extra_damping_Ns_m, x_s_received=self._x_s, v_s_received=self._v_s,
                    x_m_measured=x_new,
                ),
                self._stats.elapsed,  # periods since the last tick: x_m spans the time that passed
            )
            if not all(map(math.isfinite, step.force_command.tolist())):
                raise FloatingPointError(f"non-finite force command {step.force_command}")
        except Exception as exc:  # never let a fault reach the actuator: zero, latch, report
            self._controller_errors += 1
            if self.estop.trigger(f"controller error: {type(exc).__name__}: {exc}"):
                self.get_logger().error(traceback.format_exc())
            self._publish_zero_command()
            self._last_cmd, self._last_cmd_s = self._zero, now
            self._stats.end(t_begin)
            return
        self._last_step = step
        if step.x_measured:
            self._x_measured_ticks += 1
        try:
            self._publish(step, out, cfg)
        except RCLError:
            if self.context.ok():
                raise
            return  # shutting down (SIGINT handler invalidated the context mid-tick)
        self._last_cmd, self._last_cmd_s = step.force_command, now
        if self._stop_s is not None and self._zero_s is None and not step.force_command.any():
            self._zero_s = now
        if self._trace is not None:
            self._trace.record(
                self._t_tick, step.f_h[0], self._f_e[0], self._f_c[0], step.alpha[0], step.alpha_dot[0],
                step.gamma[0], step.p_obs[0], step.e_obs_gain[0], step.beta[0], step.x_m[0], step.v_m[0],
                step.force_command[0], step.f_m[0], out.fade, out.slave_fade,
            )
        self._stats.end(t_begin)

    def _publish_zero_command(self) -> None:
        sec, nsec = divmod(self._now_ns(), 1_000_000_000)
        self._send_cmd(self._pack_cmd.pack(sec, nsec, self._zero))

    def _publish(self, step: Any, out: Any, cfg: MasterConfig) -> None:
        ns = self._now_ns()
        self._t_tick = ns * 1e-9
        sec, nsec = divmod(ns, 1_000_000_000)
        self._send_cmd(self._pack_cmd.pack(sec, nsec, step.force_command))
        self._send_twist(self._pack_twist.pack(step.v_m))
        self._send_wrench(self._pack_wrench.pack(sec, nsec, step.f_h))
        self._send_energy(self._pack_energy.pack(sec, nsec, self.controller.ticks, step.e_in, step.e_out, step.x_m))

        # MasterState: every field, in the message's order (msg_convert.MASTER_STATE_ARRAYS for the arrays)
        self._send_state(self._pack_state.pack(
            sec, nsec, self.controller.ticks, out.state, cfg.master.schedule.kind, cfg.master.passivity.method,
            (step.alpha, step.alpha_dot, step.gamma, step.p_obs, step.e_obs_gain, step.w_m, step.beta, step.f_h,
             self._f_e, step.f_m, step.force_command, step.x_m, step.v_m),
            step.pc_active, self.rejected_samples, out.reason))

    # ------------------------------------------------------------------ clean shutdown
    def request_stop(self, reason: str) -> None:
        """A stop is a safety event: from the next tick the command fades to an exact zero over
        ``safety.fade_time_s`` while the loop keeps running (state ``stopping``), so the device is never
        left holding a command while the rest of the process shuts down. Safe to call from a signal
        handler (it only sets flags); idempotent (the first request's time counts)."""
        if self.supervisor.stop(reason):
            self._stop_s = time.monotonic()

    @property
    def command_zeroed(self) -> bool:
        """After :meth:`request_stop`: a tick has published an exact zero command."""
        return self._zero_s is not None

    @property
    def stop_fade_bound_s(self) -> float:
        """How long the fade after a stop request may take: ``fade_time_s`` plus one period."""
        return float(self.params.safety.fade_time_s) + self.dt

    def stop_report(self) -> dict[str, Any]:
        """The stop fade as measured: request to the first exact zero [ms] (None: no zero yet)."""
        if self._stop_s is None:
            return {}
        zero_ms = None if self._zero_s is None else (self._zero_s - self._stop_s) * 1e3
        return {"reason": self.supervisor.stop_reason, "request_to_zero_ms": zero_ms,
                "bound_ms": self.stop_fade_bound_s * 1e3}

    def fade_out_command(self) -> dict[str, Any]:
        """Ramp the force command from the last one published to zero, then publish an exact zero: the
        device is never left with a nonzero last command when this node stops (SIGINT/SIGTERM in its
        runner, or :meth:`destroy_node`). The ramp is anchored at the last control tick: u(t) = u_last
        (1 - (t - t_last) / safety.fade_time_s), published every tick period until that reaches 0, so the
        zero comes at most ``fade_time_s`` (+ one period) after the last tick however long the executor
        took to stop (a late stop only starts lower on the ramp, never above the last command). Blocks
        for at most ``fade_time_s`` + ``ACK_WAIT_S`` (reliable readers acknowledging the zero); idempotent. Returns
        what it did (also logged): u_last, the number of ramp commands, the time from the last tick to
        the zero, and the zero command's stamp."""
        if self._shutdown_fade is not None:
            return self._shutdown_fade
        t_fade = self.params.safety.fade_time_s
        u0, t0 = self._last_cmd, self._last_cmd_s
        info: dict[str, Any] = {"u_last_N": float(np.max(np.abs(u0), initial=0.0)), "fade_time_s": t_fade,
                                "ramp_commands": 0, "published_zero": False}
        self._shutdown_fade = info
        if not self.context.ok():
            info["skipped"] = "context already shut down"
            return info
        sleep, monotonic = time.sleep, time.monotonic
        try:
            if t0 is not None and info["u_last_N"] > 0.0:
                next_s = monotonic()
                while True:
                    scale = 1.0 - (monotonic() - t0) / t_fade
                    if scale <= 0.0:
                        break
                    ns = self._now_ns()
                    self._send_cmd(self._pack_cmd.pack(*divmod(ns, 1_000_000_000), u0 * scale))
                    info["ramp_commands"] += 1
                    next_s += self.dt
                    delay = next_s - monotonic()
                    if delay > 0.0:
                        sleep(delay)
            ns = self._now_ns()
            self._send_cmd(self._pack_cmd.pack(*divmod(ns, 1_000_000_000), self._zero))
            info["published_zero"] = True
            info["zero_stamp_s"] = ns * 1e-9
            info["last_tick_stamp_s"] = self._t_tick
            info["last_tick_to_zero_ms"] = (monotonic() - t0) * 1e3 if t0 is not None else 0.0
            try:  # let reliable readers (a recorder) have the ramp and the zero before the writer goes: samples
                # in flight die with their writer (a reader 0.4 s behind lost the whole ramp with a 0.2 s bound)
                from rclpy.duration import Duration

                info["acked"] = bool(self._pub_cmd.wait_for_all_acked(Duration(seconds=ACK_WAIT_S)))
            except Exception:  # noqa: BLE001  (best effort)
                info["acked"] = None
        except RCLError as exc:  # the context went away under us
            info["error"] = str(exc)
        self.get_logger().info(
            f"shutdown: force command faded from {info['u_last_N']:.3f} N to 0 "
            f"({info['ramp_commands']} ramp commands, zero {info.get('last_tick_to_zero_ms', math.nan):.1f} ms after "
            f"the last tick, fade_time_s {t_fade * 1e3:.0f} ms); final zero "
            + (f"published, stamp {info['zero_stamp_s']:.6f}, last tick stamp {info['last_tick_stamp_s']:.6f}, "
               f"acknowledged by every reliable reader: {info.get('acked')}"
               if info["published_zero"] else f"NOT published: {info.get('error', '')}"))
        return info

    def destroy_node(self) -> None:
        try:
            self.fade_out_command()
        except Exception:  # noqa: BLE001  (never keep the node from being destroyed)
            self.get_logger().error(f"shutdown fade failed: {traceback.format_exc()}")
        super().destroy_node()

    # ------------------------------------------------------------------ public API
    @property
    def state(self) -> str:
        return self._state_out.state

    @property
    def params(self) -> MasterConfig:
        return self._params.current.built

    def stats(self) -> dict[str, Any]:
        out = self._state_out
        d = self._stats.as_dict()
        d.update(self._rejection_stats())
        d.update(
            accepted_samples={k: v.accepted for k, v in self._val.items()},
            out_of_order=self._out_of_order,
            controller_errors=self._controller_errors,
            driver_types=dict(self.types),
            x_measured_ticks=self._x_measured_ticks,
            state=out.state,
            fault_reason=out.reason,
            fade=out.fade,
            slave_fade=out.slave_fade,
            transitions=self.supervisor.transitions,
            param_rejections=self._params.rejections,
            param_version=self._params.current.version,
            gain_schedule=self.params.master.schedule.kind,
            passivity_method=self.params.master.passivity.method,
        )
        if self._stop_s is not None:
            d["stop_fade"] = self.stop_report()
        step = self._last_step
        if step is not None:
            d.update(alpha=float(step.alpha[0]), x_m=float(step.x_m[0]), force_command=float(step.force_command[0]))
        return d


def main(args: list[str] | None = None) -> None:
    """``lff-master-controller [--ros-args ...]``"""
    run_node(MasterControllerNode, args)


if __name__ == "__main__":
    main()
