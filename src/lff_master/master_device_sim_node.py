"""The ``master_device_sim`` node: the simulated haptic device (eq. 6) with the scripted operator of the
paper's trajectory and the handle F/T sensor, at ``rate_hz`` (1 kHz). Replaced by the device driver in
hardware mode.

Per tick (the lockstep simulation's device part, ``lff_bringup.offline.lockstep``): integrate the device over the
last tick with the newest force command received (the controller's answer to the previous sensor
sample), then sense and publish the handle F/T wrench F_h (``/lff/master/ft_wrench``, frame
``ft_frame_id``), the device twist V_m (``/lff/master/device_twist``) and the operator's target
(``/lff/operator/target``, with the trajectory phase label ``free``/``contact``), and the command it
applied over that last tick (``/lff/master/applied_command``, frame ``command_frame_id``, same stamp as
the F/T: what ``lff-identify`` pairs with the motion; zero while the command is silent). Subscribes
``/lff/master/force_command`` (WrenchStamped, expected frame ``command_frame_id``). A command silent for
``command_timeout_s`` (or never received) is applied as zero, like a device amplifier's watchdog.

Trajectory time runs in ticks (sim time = ticks x dt), so the simulation is the same whatever the
scheduling jitter. It starts ``trajectory.start_delay`` after the first valid force command
(``trajectory.autostart``) or after :meth:`MasterDeviceSimNode.start` / ``~/start``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import Twist, WrenchStamped
from rclpy._rclpy_pybind11 import RCLError
from rclpy.node import Node
from std_srvs.srv import Trigger

from lff_common.msg_convert import (
    MalformedMessage,
    OperatorTargetPacker,
    TwistPacker,
    WrenchStampedPacker,
    parse_wrench_stamped,
)
from lff_common.node_support import ControlNode, raw_publish, run_node
from lff_common.qos import CONTROL_PUB_QOS, CONTROL_SUB_QOS
from lff_common.ros_params import ParamSnapshot, Snapshot
from lff_interfaces.msg import OperatorTarget

from .core.device_sim import DeviceSim, FTSensorParams, HapticDeviceParams, OperatorParams, Trajectory
from .core.device_sim import warm_up as warm_up_kernels
from lff_common.safety import InputValidator
from .params import MASTER_DEVICE_SIM_PARAMS, device_models_from_values, trajectory_from_values

__all__ = ["MasterDeviceSimNode", "DeviceSimConfig", "build_device_sim_config", "phase_at", "TRACE_FIELDS", "main"]

TOPICS = {
    "ft": "/lff/master/ft_wrench",
    "twist": "/lff/master/device_twist",
    "target": "/lff/operator/target",
    "command": "/lff/master/force_command",
    "applied": "/lff/master/applied_command",
}
TRACE_FIELDS = ("t", "t_traj", "x_d", "x_m", "v_m", "f_h_true", "f_h_meas", "force_command", "phase_contact")


@dataclass(frozen=True)
class DeviceSimConfig:
    device: HapticDeviceParams
    operator: OperatorParams
    sensor: FTSensorParams
    command_timeout_s: float
    command_max_abs: float


def build_device_sim_config(v: Mapping[str, Any]) -> DeviceSimConfig:
    device, operator, sensor = device_models_from_values(v)
    return DeviceSimConfig(device, operator, sensor, float(v["command_timeout_s"]), float(v["command_max_abs"]))


def phase_at(traj: Trajectory, t: float, bounds: list[tuple[float, float, str]] | None = None) -> tuple[str, int]:
    """Phase label and segment index of the trajectory at ``t`` (the start rest belongs to segment 0,
    after the end: the last segment, as the lockstep's phase mask). ``bounds``: ``traj.segment_bounds()``
    if the caller keeps them (the node does: its trajectory is read-only)."""
    if bounds is None:
        bounds = traj.segment_bounds()
    for k, (start, end, label) in enumerate(bounds):
        if t < end:
            return (label if t >= start else bounds[0][2]), k
    return ("free", max(len(bounds) - 1, 0))


class MasterDeviceSimNode(ControlNode, Node):
    """Simulated haptic device + operator + F/T sensor; see the module docstring and docs/nodes.md."""

    TRACE_FIELDS = TRACE_FIELDS

    def __init__(self, *, node_name: str = "master_device_sim", **kwargs: Any) -> None:
        super().__init__(node_name, MASTER_DEVICE_SIM_PARAMS, build_device_sim_config, **kwargs)
        self._params: ParamSnapshot[DeviceSimConfig]
        v = self._params.current.values
        cfg = self._params.current.built
        n = self.n_dof
        self.trajectory: Trajectory = trajectory_from_values(v)
        self._autostart = bool(v["trajectory.autostart"])
        self._start_delay_ticks = int(round(float(v["trajectory.start_delay"]) * self.rate_hz))
        self.sim = DeviceSim(n, cfg.device, cfg.operator, cfg.sensor)
        warm_up_kernels(n)  # compiled (or loaded from the cache) here, not in the first control tick

        self._cmd_val = InputValidator("force_command", n, limit=cfg.command_max_abs,
                                       frame_id=str(v["command_frame_id"]))
        self._val = {"command": self._cmd_val}
        self._u = np.zeros(n)
        self._u_zero = np.zeros(n)
        self._u_last_s: float | None = None
        self._command_timeouts = 0
        self._cmd_silent = False
        self._start_tick: int | None = None
        self._ticks = 0
        self._x_d, self._dx_d = self.trajectory.desired(0.0)
        self._t_traj = -math.inf
        self._last_f: np.ndarray = np.zeros(n)

        self._pub_ft = self.create_publisher(WrenchStamped, TOPICS["ft"], CONTROL_PUB_QOS)
        self._pub_twist = self.create_publisher(Twist, TOPICS["twist"], CONTROL_PUB_QOS)
        self._pub_target = self.create_publisher(OperatorTarget, TOPICS["target"], CONTROL_PUB_QOS)
        self._pub_applied = self.create_publisher(WrenchStamped, TOPICS["applied"], CONTROL_PUB_QOS)
        self._pack_ft = WrenchStampedPacker(str(v["ft_frame_id"]))
        self._pack_twist = TwistPacker()
        self._pack_target = OperatorTargetPacker(str(v["command_frame_id"]))
        self._pack_applied = WrenchStampedPacker(str(v["command_frame_id"]))
        self._send_ft, self._send_twist, self._send_target, self._send_applied = (
            raw_publish(p) for p in (self._pub_ft, self._pub_twist, self._pub_target, self._pub_applied))
        self._bounds = self.trajectory.segment_bounds()
        self.create_subscription(WrenchStamped, TOPICS["command"], self._on_command, CONTROL_SUB_QOS, raw=True)
        self.create_service(Trigger, "~/start", self._on_start)
        self._timer = self._steady_timer(self._tick)
        self.get_logger().info(
            f"device sim: {n} DoF at {self.rate_hz:g} Hz, M {cfg.device.mass_kg:g} kg, B {cfg.device.damping_Ns_m:g} "
            f"N s/m; trajectory {self.trajectory.duration_s:.2f} s, "
            + ("starts %.2f s after the first force command" % (self._start_delay_ticks * self.dt)
               if self._autostart else "waits for ~/start")
        )

    # ------------------------------------------------------------------ parameters / services
    def _on_params_changed(self, old: Snapshot[DeviceSimConfig], new: Snapshot[DeviceSimConfig], changed: list[str]) -> None:
        self._cmd_val.configure(limit=new.built.command_max_abs)
        self._log_params_changed(new, changed)

    def start(self) -> bool:
        """Start the trajectory now (after ``trajectory.start_delay``); False if already started."""
        if self._start_tick is not None:
            return False
        self._start_tick = self._ticks + self._start_delay_ticks
        self.get_logger().info(f"trajectory starts in {self._start_delay_ticks * self.dt:.2f} s "
                               f"({self.trajectory.duration_s:.2f} s long)")
        return True

    def _on_start(self, request: Any, response: Any) -> Any:
        response.success = self.start()
        response.message = "started" if response.success else "already started"
        return response

    def _on_command(self, data: bytes) -> None:
        try:
            stamp, frame, u = parse_wrench_stamped(data, self.n_dof)
        except MalformedMessage as exc:
            self._cmd_val.reject("malformed", str(exc))
            return
        if self._cmd_val.check(u, stamp_s=stamp, frame_id=frame):
            self._u = np.array(u)
            self._u_last_s = time.monotonic()
            if self._autostart and self._start_tick is None:
                self.start()
        else:
            self._reject_log("command")

    # ------------------------------------------------------------------ tick
    def _tick(self) -> None:
        if not self.context.ok():
            return
        t_begin = self._stats.begin()
        cfg = self._params.current.built
        sim = self.sim
        sim.device, sim.operator = cfg.device, cfg.operator  # live model changes at the tick boundary
        if sim.sensor is not cfg.sensor and sim.sensor != cfg.sensor:
            sim.sensor = cfg.sensor  # the noise generator keeps its stream (seed is read-only)

        now = time.monotonic()
        fresh = self._u_last_s is not None and now - self._u_last_s <= cfg.command_timeout_s
        if self._u_last_s is not None and fresh == self._cmd_silent:
            self._cmd_silent = not fresh
            if self._cmd_silent:
                self._command_timeouts += 1
                self.get_logger().warning(f"force command silent > {cfg.command_timeout_s * 1e3:.0f} ms: applying 0")
            else:
                self.get_logger().info("force command back")
        u = self._u if fresh else self._u_zero

        # integrate the last tick with the command answering the previous sample, then sense (lockstep order);
        # after skipped timer periods, one sub-step per period that passed (the device and the operator's
        # trajectory run in real time, the command held)
        for _ in range(self._stats.elapsed):
            sim.step(self._x_d, self._dx_d, u, self.dt)
            self._ticks += 1
            if self._start_tick is not None and self._ticks >= self._start_tick:
                self._t_traj = (self._ticks - self._start_tick) * self.dt
                self._x_d, self._dx_d = self.trajectory.desired(self._t_traj)
        f, vel = sim.sense()
        self._last_f = f
        label, segment = phase_at(self.trajectory, self._t_traj if self._t_traj >= 0.0 else 0.0, self._bounds)

        ns = time.time_ns() if self._system_time else self._ros_clock.now().nanoseconds
        sec, nsec = divmod(ns, 1_000_000_000)
        try:
            self._send_ft(self._pack_ft.pack(sec, nsec, f))
            self._send_twist(self._pack_twist.pack(vel))
            self._send_target(self._pack_target.pack(sec, nsec, self._x_d, self._dx_d, label, segment,
                                                     self._t_traj if self._t_traj >= 0.0 else -1.0))
            self._send_applied(self._pack_applied.pack(sec, nsec, u))
        except RCLError:
            if self.context.ok():
                raise
            return
        if self._trace is not None:
            self._trace.record(
                ns * 1e-9, self._t_traj if self._t_traj >= 0.0 else math.nan, self._x_d,
                sim.x[0], sim.v[0], sim.f_h_true[0], f[0], u[0], 1.0 if label == "contact" and self.started else 0.0,
            )
        self._stats.end(t_begin)

    # ------------------------------------------------------------------ public API
    @property
    def started(self) -> bool:
        return self._start_tick is not None and self._ticks >= self._start_tick

    @property
    def finished(self) -> bool:
        """The trajectory has been played to its end (the operator then rests at the offset)."""
        return self.started and self._t_traj >= self.trajectory.duration_s

    @property
    def trajectory_duration_s(self) -> float:
        return self.trajectory.duration_s

    @property
    def trajectory_time_s(self) -> float:
        return self._t_traj if self._t_traj >= 0.0 else 0.0

    def stats(self) -> dict[str, Any]:
        d = self._stats.as_dict()
        d.update(
            rejected_samples=self._cmd_val.rejected,
            rejected_by_reason=dict(self._cmd_val.reasons),
            last_rejection=self._cmd_val.last_reason,
            commands_accepted=self._cmd_val.accepted,
            command_timeouts=self._command_timeouts,
            started=self.started,
            finished=self.finished,
            trajectory_time_s=self.trajectory_time_s,
            trajectory_duration_s=self.trajectory_duration_s,
            x_m=float(self.sim.x[0]),
            f_h_true=float(self.sim.f_h_true[0]),
            param_rejections=self._params.rejections,
        )
        return d


def main(args: list[str] | None = None) -> None:
    """``lff-master-device-sim [--ros-args ...]``"""
    run_node(MasterDeviceSimNode, args)


if __name__ == "__main__":
    main()
