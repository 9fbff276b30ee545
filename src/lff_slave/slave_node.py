"""The ``slave`` node: the slave controller with the slave side of the channel TDPA at ``rate_hz``.

Per tick, like the lockstep simulation's slave part (``lff_bringup.offline.lockstep``): take the newest master data
(x_cmd = ``PortEnergy.position`` and E_in^M of the newest sample by ``seq``, v_cmd = the newest twist, and
the master's F_h from ``/lff/slave/from_master/wrench`` for the four-channel feedforward ``controller.c3``),
measure the environment force, run :meth:`~lff_slave.core.SlaveController.step`, send V_s, F_e, F_c and the
slave port energy back, then move the slave:

- ``mode: sim``: F_e = the virtual wall's force at the virtual slave's state; the virtual slave is
  integrated over the tick with F_c.
- ``mode: hardware``: F_c goes to the robot driver on ``/lff/slave/command_wrench`` (``types.command``:
  WrenchStamped in ``command_frame_id``, Wrench or Float64MultiArray); V_s comes from
  ``/lff/slave/robot_twist`` (``types.robot_twist``: Twist, or TwistStamped in ``robot_base_frame_id``) and
  F_e from ``/lff/slave/robot_wrench`` (``types.robot_wrench``: WrenchStamped in ``robot_wrench_frame_id``,
  or Wrench); x_s is the robot's measured position from ``/lff/slave/robot_position``
  (``types.robot_position`` PoseStamped or Point, minus its value at the first sample) or, without one, is
  integrated from V_s (also between position samples, except for the pose command, which holds the last
  measured position). The command stays at zero (state ``waiting``) until
  the robot inputs have arrived, validated, in the expected frame.
- ``command: pose`` (a robot behind its own impedance controller): instead of F_c the slave publishes the
  reference x_ref = x_s + F_c / K_p (K_d and C3 unused: :mod:`lff_slave.core`) on ``/lff/slave/command_pose``
  as PoseStamped in ``robot_base_frame_id``: the robot's first measured pose plus x_ref, in its first
  orientation. A fade (watchdog, e-stop) brings the reference to the measured pose (zero spring force).
  In sim mode the virtual slave is driven through a simulated impedance controller.

Safety (:mod:`lff_common.safety`): every sample validated on arrival; master data silent beyond
``safety.master_timeout_s`` -> v_cmd fades to 0 and x_cmd is held (the slave holds its position);
robot inputs silent (hardware) or e-stop (``~/estop``, ``/lff/estop``) -> the applied force fades to 0.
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

from lff_common.driver_msgs import NO_POSITION, PoseStampedEncoder, command_encoder, decode_pose_stamped_full
from lff_common.msg_convert import (
    PortEnergyPacker, SlaveStatePacker, TwistPacker, WrenchStampedPacker, driver_input_parser, message_class, parse_twist,
    parse_wrench_stamped,
)
from lff_common.node_support import ControlNode, EstopInterface, energy_callback, raw_publish, run_node, sample_callback
from lff_common.qos import CONTROL_PUB_QOS, CONTROL_SUB_QOS, DIAGNOSTICS_QOS
from lff_common.ros_params import ParamSnapshot, Snapshot
from lff_interfaces.msg import PortEnergy, SlaveState
from lff_common.safety import InputValidator, SafetyParams, SafetySupervisor, SeqWindow

from .core import SlaveController, SlaveControllerParams, VirtualSlave, VirtualSlaveParams, VirtualWallParams, wall_force
from .core import warm_up as warm_up_kernels
from .params import SLAVE_PARAMS, check_slave_drivers, slave_models_from_values, slave_safety_from_values

__all__ = ["SlaveNode", "SlaveConfig", "build_slave_config", "TRACE_FIELDS", "main"]

TOPICS = {
    "master_twist": "/lff/slave/from_master/twist",
    "master_wrench": "/lff/slave/from_master/wrench",
    "master_energy": "/lff/slave/from_master/energy",
    "to_master_twist": "/lff/slave/to_master/twist",
    "to_master_wrench": "/lff/slave/to_master/wrench",
    "to_master_coupling": "/lff/slave/to_master/coupling_wrench",
    "to_master_energy": "/lff/slave/to_master/energy",
    "state": "/lff/slave/state",
    "robot_command": "/lff/slave/command_wrench",
    "robot_command_pose": "/lff/slave/command_pose",
    "robot_position": "/lff/slave/robot_position",
    "robot_twist": "/lff/slave/robot_twist",
    "robot_wrench": "/lff/slave/robot_wrench",
}
REMOTE_INPUTS = ("master_twist", "master_energy")
HARDWARE_INPUTS = ("robot_twist", "robot_wrench")
TRACE_FIELDS = ("t", "x_cmd", "v_cmd", "x_s", "v_s", "f_e", "f_c", "w_s", "limited", "fade")


@dataclass(frozen=True)
class SlaveConfig:
    controller: SlaveControllerParams
    plant: VirtualSlaveParams
    wall: VirtualWallParams
    safety: SafetyParams


def build_slave_config(v: Mapping[str, Any]) -> SlaveConfig:
    """The node's snapshot; raises ValueError (with the reason) on inconsistent values."""
    check_slave_drivers(v)
    ctrl, plant, wall = slave_models_from_values(v)
    if ctrl.force_limit_N > float(v["safety.max_force"]):
        raise ValueError(
            f"controller.force_limit ({ctrl.force_limit_N} N) must not exceed safety.max_force "
            f"({v['safety.max_force']} N): the master would reject the slave's own coupling force"
        )
    return SlaveConfig(ctrl, plant, wall, slave_safety_from_values(v))


class SlaveNode(ControlNode, Node):
    """Slave controller (sim or hardware mode); see the module docstring and docs/nodes.md."""

    TRACE_FIELDS = TRACE_FIELDS

    def __init__(self, *, node_name: str = "slave", **kwargs: Any) -> None:
        super().__init__(node_name, SLAVE_PARAMS, build_slave_config, **kwargs)
        self._params: ParamSnapshot[SlaveConfig]
        v = self._params.current.values
        cfg = self._params.current.built
        n = self.n_dof
        self.mode = str(v["mode"])
        self.hardware = self.mode == "hardware"
        self.pose_command = str(v["command"]) == "pose"
        self.types = {k: str(v[f"types.{k}"]) for k in ("command", "robot_twist", "robot_wrench", "robot_position")}
        self._has_position = self.hardware and self.types["robot_position"] != NO_POSITION
        self.controller = SlaveController(n)
        self.plant = VirtualSlave(n)
        warm_up_kernels(n)  # compiled (or loaded from the cache) here, not in the first control tick
        frame = str(v["frame_id"])

        self._val = {
            "master_twist": InputValidator("master twist v_cmd", n),
            "master_energy": InputValidator("master energy", n),
            "master_position": InputValidator("master position x_cmd", n),
            "master_wrench": InputValidator("master handle force F_h", n),
            "robot_twist": InputValidator("robot twist", n),
            "robot_wrench": InputValidator("robot wrench F_e", n),
            # pose command: the whole pose, x y z and the orientation quaternion x y z w
            "robot_position": InputValidator("robot position", 7 if self.pose_command else n),
        }
        self._configure_validators(v)
        local = HARDWARE_INPUTS if self.hardware else ()
        if self.hardware and self.pose_command:
            local = (*local, "robot_position")  # the command is anchored at the robot's measured pose
        self.supervisor = SafetySupervisor(local, REMOTE_INPUTS, cfg.safety, remote_label="master data")
        self._state_out = self.supervisor.update(time.monotonic(), cfg.safety)
        self._out_of_order = 0

        zero = np.zeros(n)
        self._zero = zero
        self._x_cmd = zero.copy()
        self._v_cmd = zero.copy()
        self._f_h_cmd = zero.copy()  # the master's F_h(t - T_f), four-channel force feedforward (C3)
        self._e_m = zero.copy()
        self._e_seq = SeqWindow(self.rate_hz)
        self._robot_v = zero.copy()
        self._robot_f = zero.copy()
        self._x_hw = zero.copy()  # hardware: x_s, measured (robot position) or integrated from the robot twist
        self._robot_p: np.ndarray = np.zeros(7 if self.pose_command else n)  # newest robot position sample
        self._robot_p_used: np.ndarray | None = self._robot_p
        self._p_offset: np.ndarray | None = None  # robot position - x_s, fixed at the first sample
        self._anchor = np.zeros(3)                # the robot's first position x y z (pose command)
        self._quat0 = (0.0, 0.0, 0.0, 1.0)       # and its first orientation
        self._x_measured_ticks = 0
        self._impedance_energy = np.zeros(2)      # sim, pose command: the simulated spring's energy in / out
        self._ticks = 0
        self._last: tuple[np.ndarray, ...] | None = None
        self._t_tick = 0.0

        self._pub_twist = self.create_publisher(Twist, TOPICS["to_master_twist"], CONTROL_PUB_QOS)
        self._pub_wrench = self.create_publisher(WrenchStamped, TOPICS["to_master_wrench"], CONTROL_PUB_QOS)
        self._pub_coupling = self.create_publisher(WrenchStamped, TOPICS["to_master_coupling"], CONTROL_PUB_QOS)
        self._pub_energy = self.create_publisher(PortEnergy, TOPICS["to_master_energy"], CONTROL_PUB_QOS)
        self._pub_state = self.create_publisher(SlaveState, TOPICS["state"], DIAGNOSTICS_QOS)
        self._send_twist, self._send_wrench, self._send_coupling, self._send_energy, self._send_state = (
            raw_publish(p) for p in (self._pub_twist, self._pub_wrench, self._pub_coupling, self._pub_energy,
                                     self._pub_state))
        self._pack_twist = TwistPacker()
        self._pack_wrench = WrenchStampedPacker(frame)
        self._pack_energy = PortEnergyPacker(frame, n)
        self._pack_state = SlaveStatePacker(frame, self.mode, n)

        # raw CDR subscriptions (msg_convert parses them). The master's F_h (/lff/slave/from_master/wrench)
        # feeds the four-channel force feedforward C3 F_h (held, no watchdog of its own: the master's twist
        # and energy streams carry its liveness)
        self._on_master_twist = sample_callback(self, "master_twist", "_v_cmd", parse_twist, stamped=False)
        self._on_master_wrench = sample_callback(self, "master_wrench", "_f_h_cmd", parse_wrench_stamped, feed=False)
        self._on_master_energy = energy_callback(self, "master_energy", self._e_seq, self._energy_plausible,
                                                 self._accept_energy, position_key="master_position")
        # the robot's driver inputs in their declared types (no header: no frame check, arrival time)
        self._on_robot_twist = sample_callback(self, "robot_twist", "_robot_v",
                                               driver_input_parser(self.types["robot_twist"]))
        self._on_robot_wrench = sample_callback(self, "robot_wrench", "_robot_f",
                                                driver_input_parser(self.types["robot_wrench"]))
        if self._has_position:
            parse = _full_pose if self.pose_command else driver_input_parser(self.types["robot_position"])
            # (watchdog only when required: the pose command; else x_s integrates V_s without new samples)
            self._on_robot_position = sample_callback(self, "robot_position", "_robot_p", parse,
                                                      feed=self.pose_command)
        self.create_subscription(Twist, TOPICS["master_twist"], self._on_master_twist, CONTROL_SUB_QOS, raw=True)
        self._master_wrench_sub = None
        self._subscribe_master_wrench(cfg.controller.c3)
        self.create_subscription(PortEnergy, TOPICS["master_energy"], self._on_master_energy, CONTROL_SUB_QOS,
                                 raw=True)
        self._pub_command = None
        if self.hardware:
            if self.pose_command:
                self._pub_command = self.create_publisher(message_class("PoseStamped"), TOPICS["robot_command_pose"],
                                                          CONTROL_PUB_QOS)
                self._pack_pose = PoseStampedEncoder(str(v["robot_base_frame_id"]))
            else:
                self._pub_command = self.create_publisher(message_class(self.types["command"]), TOPICS["robot_command"],
                                                          CONTROL_PUB_QOS)
                self._pack_command = command_encoder(self.types["command"], str(v["command_frame_id"]), n)
            self._send_command = raw_publish(self._pub_command)
            self.create_subscription(message_class(self.types["robot_twist"]), TOPICS["robot_twist"],
                                     self._on_robot_twist, CONTROL_SUB_QOS, raw=True)
            self.create_subscription(message_class(self.types["robot_wrench"]), TOPICS["robot_wrench"],
                                     self._on_robot_wrench, CONTROL_SUB_QOS, raw=True)
            if self._has_position:
                self.create_subscription(message_class(self.types["robot_position"]), TOPICS["robot_position"],
                                         self._on_robot_position, CONTROL_SUB_QOS, raw=True)
        self.estop = EstopInterface(self, self.supervisor)
        self._timer = self._steady_timer(self._tick)
        cmd_topic = TOPICS["robot_command_pose" if self.pose_command else "robot_command"]
        hw = (f"; robot {'pose' if self.pose_command else 'force'} command on {self.resolve_topic_name(cmd_topic)} "
              f"({'PoseStamped' if self.pose_command else self.types['command']}), expecting the robot wrench "
              f"({self.types['robot_wrench']}) in frame {v['robot_wrench_frame_id']!r}, twist {self.types['robot_twist']}, "
              f"position {self.types['robot_position']}") if self.hardware else (
            f"; virtual slave {cfg.plant.mass_kg:g} kg, wall {cfg.wall.stiffness_N_m:g} N/m at {cfg.wall.position_m:g} m")
        self.get_logger().info(
            f"slave ({self.mode}): {n} DoF at {self.rate_hz:g} Hz, K_p {cfg.controller.kp_N_m:g} N/m, "
            f"K_d {cfg.controller.kd_Ns_m:g} N s/m, TDPA {'on' if cfg.controller.tdpa else 'off'}{hw}"
        )

    # ------------------------------------------------------------------ parameters
    def _configure_validators(self, v: Mapping[str, Any]) -> None:
        mframe, age = str(v["safety.master_frame_id"]), float(v["safety.master_max_age_s"])
        vmax, fmax = float(v["safety.max_velocity"]), float(v["safety.max_force"])
        self._val["master_twist"].configure(limit=vmax)
        self._val["master_energy"].configure(max_age_s=age, frame_id=mframe)
        self._val["master_position"].configure(limit=float(v["safety.max_position"]))
        self._val["master_wrench"].configure(limit=fmax, max_age_s=age, frame_id=mframe)
        base, robot_age = str(v["robot_base_frame_id"]), float(v["safety.max_age_s"])
        # (frame and age act only where the declared type has a header)
        self._val["robot_twist"].configure(limit=vmax, max_age_s=robot_age, frame_id=base)
        self._val["robot_wrench"].configure(limit=fmax, max_age_s=robot_age,
                                            frame_id=str(v["robot_wrench_frame_id"]))
        self._val["robot_position"].configure(limit=float(v["safety.max_position"]), max_age_s=robot_age,
                                              frame_id=base)

    def _on_params_changed(self, old: Snapshot[SlaveConfig], new: Snapshot[SlaveConfig], changed: list[str]) -> None:
        self._configure_validators(new.values)
        self._subscribe_master_wrench(new.built.controller.c3)
        self._log_params_changed(new, changed)

    def _subscribe_master_wrench(self, c3: float) -> None:
        """Subscribe the master's F_h once the feedforward gain C3 is in use (at start-up or when set live;
        the subscription then stays): a 1 kHz subscription P-Fc does not need costs every tick of a
        composed graph. F_h starts at zero until its first sample arrives."""
        if c3 > 0.0 and self._master_wrench_sub is None:
            self._master_wrench_sub = self.create_subscription(
                WrenchStamped, TOPICS["master_wrench"], self._on_master_wrench, CONTROL_SUB_QOS, raw=True)

    # ------------------------------------------------------------------ inputs (node_support callbacks)
    def _energy_plausible(self, e_in: Any, t: float) -> float | None:
        p_max = self._params.current.built.controller.max_channel_power_W
        return None if self.controller.energy.plausible(e_in, t, p_max) else p_max

    def _accept_energy(self, e_in: Any, x: Any) -> None:
        self._e_m = np.array(e_in)
        self._x_cmd = np.array(x)

    # ------------------------------------------------------------------ tick
    def _tick(self) -> None:
        if not self.context.ok():
            return
        t_begin = self._stats.begin()
        elapsed = self._stats.elapsed  # periods since the last tick (> 1 after skipped timer periods)
        dt = self.dt if elapsed == 1 else self.dt * elapsed
        cfg = self._params.current.built
        now = time.monotonic()
        out = self.supervisor.update(now, cfg.safety)
        if out.transition is not None:
            self._log_transition(out.transition)
        self._state_out = out

        self.controller.receive_master_energy(cfg.controller, self._e_m, now)
        x_cmd = self._x_cmd                   # held when the master is silent
        # -> 0 when the master is silent: the slave holds x_cmd (a fade of 1 is skipped: x * 1.0 is x)
        v_cmd = self._v_cmd * out.slave_fade if out.slave_fade != 1.0 else self._v_cmd
        f_h_cmd = self._f_h_cmd * out.slave_fade if out.slave_fade != 1.0 else self._f_h_cmd
        if self.hardware:
            robot_ok = not self.supervisor.watchdog("robot_twist").expired(now, cfg.safety.input_timeout_s)
            v_s = self._robot_v if robot_ok else self._zero
            p = self._robot_p
            if p is not self._robot_p_used:  # a new measured position: x_s is it (offset at the first)
                self._robot_p_used = p
                n = self.n_dof
                if self._p_offset is None:
                    self._p_offset = p[:n] - (self._x_hw + v_s * dt)
                    if self.pose_command:
                        self._anchor = p[:3].copy()
                        self._quat0 = tuple(float(q) for q in p[3:7])
                self._x_hw = p[:n] - self._p_offset
                self._x_measured_ticks += 1
            elif not self.pose_command:
                # between position samples (or without any): integrate V_s. The pose command holds the last
                # measured position instead: its reference is anchored at what the robot reported, so a
                # silent driver leaves it at the robot's last measured pose once faded (zero spring force)
                self._x_hw = self._x_hw + v_s * dt
            x_s, f_e = self._x_hw, self._robot_f
        else:
            # copies: the plant's arrays are updated in place by plant.step below, and these are kept in _last
            x_s, v_s = self.plant.x.copy(), self.plant.v.copy()
            f_e = wall_force(cfg.wall, x_s, v_s)
        ss = self.controller.step(cfg.controller, x_cmd=x_cmd, v_cmd=v_cmd, x_s=x_s, v_s=v_s, dt=dt, fade=out.fade,
                                  f_h_cmd=f_h_cmd)
        f_c = ss.f_c
        if not all(map(math.isfinite, f_c.tolist())):
            f_c = self._zero
            self.estop.trigger("non-finite coupling force")
        self._ticks += 1
        try:
            self._publish(x_cmd, x_s, v_s, f_e, f_c, ss)
        except RCLError:
            if self.context.ok():
                raise
            return
        if self._trace is not None:
            self._trace.record(self._t_tick, x_cmd[0], v_cmd[0], x_s[0], v_s[0], f_e[0], f_c[0], ss.w_s[0],
                               float(ss.limited[0]), out.fade)
        self._last = (x_cmd, x_s, v_s, f_e, f_c)
        if not self.hardware and self.pose_command:  # the simulated robot's impedance controller tracks x_ref
            for _ in range(elapsed):
                self.plant.step_impedance(cfg.plant, cfg.wall, ss.x_ref, cfg.controller.kp_N_m,
                                          cfg.plant.impedance_damping_Ns_m, self.dt, self._impedance_energy)
        elif not self.hardware:
            self.plant.step(cfg.plant, f_c, f_e, self.dt)
            for _ in range(elapsed - 1):  # the periods the timer skipped: the plant runs in real time
                self.plant.step(cfg.plant, f_c, wall_force(cfg.wall, self.plant.x, self.plant.v), self.dt)
        self._stats.end(t_begin)

    def _publish(self, x_cmd: np.ndarray, x_s: np.ndarray, v_s: np.ndarray, f_e: np.ndarray, f_c: np.ndarray,
                 ss: Any) -> None:
        ns = self._now_ns()
        self._t_tick = ns * 1e-9
        sec, nsec = divmod(ns, 1_000_000_000)
        if self._pub_command is not None:
            if not self.pose_command:
                self._send_command(self._pack_command.pack(sec, nsec, f_c))
            elif self._p_offset is not None:  # (no pose before the robot's first pose anchors it)
                # the robot's first pose, moved by x_ref on the n_dof axes (a non-finite x_ref: hold x_s)
                x_ref = ss.x_ref if math.isfinite(float(ss.x_ref.sum())) else x_s
                target = self._anchor.copy()
                target[: self.n_dof] = x_ref + self._p_offset
                self._send_command(self._pack_pose.pack(sec, nsec, target, self._quat0))
        self._send_twist(self._pack_twist.pack(v_s))
        wrench = self._pack_wrench
        self._send_wrench(wrench.pack(sec, nsec, f_e))
        self._send_coupling(wrench.pack(sec, nsec, f_c))
        energy = self.controller.energy
        self._send_energy(self._pack_energy.pack(sec, nsec, self._ticks, energy.e_in, energy.e_out, x_s))
        # SlaveState: every field, in the message's order (msg_convert.SLAVE_STATE_ARRAYS for the arrays)
        self._send_state(self._pack_state.pack(
            sec, nsec, self._ticks, (x_cmd, ss.x_ref, x_s, v_s, f_c, f_e, ss.w_s), ss.limited))

    # ------------------------------------------------------------------ public API
    @property
    def state(self) -> str:
        return self._state_out.state

    @property
    def params(self) -> SlaveConfig:
        return self._params.current.built

    def stats(self) -> dict[str, Any]:
        out = self._state_out
        d = self._stats.as_dict()
        d.update(
            mode=self.mode,
            **self._rejection_stats(),
            out_of_order=self._out_of_order,
            state=out.state,
            fault_reason=out.reason,
            fade=out.fade,
            link_fade=out.slave_fade,
            transitions=self.supervisor.transitions,
            param_rejections=self._params.rejections,
            command=("pose" if self.pose_command else "force"),
            driver_types=dict(self.types) if self.hardware else {},
            x_measured_ticks=self._x_measured_ticks,
        )
        if self._last is not None:
            x_cmd, x_s, v_s, f_e, f_c = self._last
            d.update(x_cmd=float(x_cmd[0]), x_s=float(x_s[0]), f_e=float(f_e[0]), f_c=float(f_c[0]))
        return d


def _full_pose(data: bytes, n: int) -> tuple[float, str, tuple[float, ...]]:
    """A robot PoseStamped for the pose command: (stamp, frame, x y z and the quaternion x y z w); XCDR1
    only (another encapsulation is rejected as malformed)."""
    return decode_pose_stamped_full(data)


def main(args: list[str] | None = None) -> None:
    """``lff-slave [--ros-args ...]``"""
    run_node(SlaveNode, args)


if __name__ == "__main__":
    main()
