"""Stand-in hardware drivers for the live tests (a test fixture, not part of lff): small rclpy processes
that publish and subscribe exactly the message types real drivers use, at a driver's rate, with ordinary
rclpy message objects (as a driver written against rclpy does), on lff's default driver topics.

``--role device``: a haptic device with its handle F/T sensor and an operator (lff_master.core.device_sim's
model of eq. 6): publishes the handle wrench (``--ft-type`` WrenchStamped | Wrench), the twist
(``--twist-type`` Twist | TwistStamped) and optionally the position (``--position-type`` PoseStamped | Point,
at ``--base`` + x), applies the newest force command (``--command-type`` WrenchStamped | Wrench |
Float64MultiArray; silent > 50 ms: zero, like an amplifier's watchdog). The operator plays the paper's
trajectory (``--operator trajectory``, started ``--start-delay`` after the first command), keeps their hands
off (``idle``), or pushes the handle along +x from ``--push-at`` (``push``).

``--role robot``: a slave robot (lff_slave.core's virtual mass against the 1200 N/m wall at 0.2 m): publishes
its twist, its wrench F_e (``--wrench-type``) and optionally its position (at ``--base`` + x, with a fixed
orientation), applies the newest force command, or with ``--command-type PoseStamped`` tracks the newest
pose reference (minus ``--base``) through a simulated Cartesian impedance controller (``--stiffness``,
``--damping``; a silent reference is held, as such controllers do).

Times of the faults and of the push count from the first command received (the loop closed), with
``--times-from motion`` from the first nonzero one, with ``--times-from start`` from the stand-in's start
(the bring-up check runs before any command).
Faults for the tests: ``--silent-after S`` stops publishing (still listening), ``--malformed-at S`` sends
``--malformed-count`` bad samples per input topic (undecodable bytes, NaN values and, for types with a
header, a wrong frame; one at most every 5 ms among the good ones), ``--ft-sign -1`` wires the F/T sensor's x
inverted, ``--ft-frame`` / ``--wrench-frame`` / ``--frame`` set the frames.

At exit (``--run-s`` elapsed, SIGINT or SIGTERM) it writes ``--trace`` (npz): per tick the wall time ``t``,
``x``, ``v``, ``f`` (the true handle force, or F_e), ``x_d`` (device) and every command received
(``cmd_t`` arrival time, ``cmd`` its x value: force, or the pose reference minus ``--base``), and counters.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import Point, PoseStamped, Twist, TwistStamped, Wrench, WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

from lff_common.tick_clock import TickClock
from lff_master.core.device_sim import DeviceSim, FTSensorParams, HapticDeviceParams, OperatorParams, paper_trajectory
from lff_slave.core import VirtualSlave, VirtualSlaveParams, VirtualWallParams, wall_force

TYPES = {"WrenchStamped": WrenchStamped, "Wrench": Wrench, "TwistStamped": TwistStamped, "Twist": Twist,
         "PoseStamped": PoseStamped, "Point": Point, "Float64MultiArray": Float64MultiArray}
TOPICS = {
    "device": {"ft": "/lff/master/ft_wrench", "twist": "/lff/master/device_twist",
               "position": "/lff/master/device_position", "command": "/lff/master/force_command"},
    "robot": {"ft": "/lff/slave/robot_wrench", "twist": "/lff/slave/robot_twist",
              "position": "/lff/slave/robot_position", "command": "/lff/slave/command_wrench",
              "pose_command": "/lff/slave/command_pose"},
}
COMMAND_SILENT_S = 0.05
QUAT = (0.0, 0.0, 0.38268343236508984, 0.9238795325112867)  # the robot's fixed orientation (45 deg about z)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--role", choices=("device", "robot"), required=True)
    p.add_argument("--ft-type", "--wrench-type", dest="ft_type", default="WrenchStamped", choices=("WrenchStamped", "Wrench"))
    p.add_argument("--twist-type", default="Twist", choices=("Twist", "TwistStamped"))
    p.add_argument("--position-type", default="none", choices=("none", "PoseStamped", "Point"))
    p.add_argument("--command-type", default="WrenchStamped",
                   choices=("WrenchStamped", "Wrench", "Float64MultiArray", "PoseStamped"))
    p.add_argument("--rate", type=float, default=1000.0, help="publishing rate [Hz]")
    p.add_argument("--run-s", type=float, default=30.0, help="exit after this long [s]")
    p.add_argument("--operator", choices=("trajectory", "idle", "push"), default="trajectory")
    p.add_argument("--pushes", type=int, default=1, help="trajectory: slow pushes past the wall")
    p.add_argument("--start-delay", type=float, default=1.0)
    p.add_argument("--push-at", type=float, default=1.0, help="push: start of the push [s]")
    p.add_argument("--ft-sign", type=float, default=1.0, choices=(1.0, -1.0))
    p.add_argument("--ft-frame", "--wrench-frame", dest="ft_frame", default=None)
    p.add_argument("--frame", default=None, help="frame of the twist/position (stamped types)")
    p.add_argument("--base", type=float, nargs=3, default=(0.0, 0.0, 0.0), help="position of x = 0 [m]")
    p.add_argument("--stiffness", type=float, default=2500.0, help="robot: impedance stiffness [N/m]")
    p.add_argument("--damping", type=float, default=40.0, help="robot: impedance damping [N s/m]")
    p.add_argument("--stamp-offset", type=float, default=0.0,
                   help="stamps this many seconds ahead of the clock (negative: behind, as an unsynchronised clock)")
    p.add_argument("--silent-after", type=float, default=math.inf)
    p.add_argument("--malformed-at", type=float, default=math.inf)
    p.add_argument("--malformed-count", type=int, default=20)
    p.add_argument("--times-from", choices=("command", "motion", "start"), default="command")
    p.add_argument("--trace", type=Path, default=None)
    p.add_argument("--ready-file", type=Path, default=None, help="touched once the publishers exist")
    p.add_argument("--rt-priority", type=int, default=0,
                   help="SCHED_FIFO priority of the timer thread (as real drivers run; 0: normal, or not permitted)")
    return p.parse_args(argv)


STAMP_OFFSET_NS = 0  # --stamp-offset


def _stamp(node, msg) -> None:
    t = node.get_clock().now().nanoseconds + STAMP_OFFSET_NS
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 1_000_000_000)


def _vector_msg(type_name: str, x: float, frame: str, node):
    """A wrench/twist message of ``type_name`` with x on the first axis."""
    cls = TYPES[type_name]
    m = cls()
    inner = m.wrench if type_name == "WrenchStamped" else m.twist if type_name == "TwistStamped" else m
    if hasattr(inner, "force"):
        inner.force.x = float(x)
    else:
        inner.linear.x = float(x)
    if hasattr(m, "header"):
        _stamp(node, m)
        m.header.frame_id = frame
    return m


def _position_msg(type_name: str, p: tuple[float, float, float], frame: str, node):
    if type_name == "Point":
        return Point(x=p[0], y=p[1], z=p[2])
    m = PoseStamped()
    _stamp(node, m)
    m.header.frame_id = frame
    m.pose.position.x, m.pose.position.y, m.pose.position.z = p
    m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = QUAT
    return m


def _command_x(type_name: str, msg, base: float) -> float:
    if type_name == "WrenchStamped":
        return msg.wrench.force.x
    if type_name == "Wrench":
        return msg.force.x
    if type_name == "Float64MultiArray":
        return msg.data[0] if len(msg.data) else math.nan
    return msg.pose.position.x - base


class StandIn:
    def __init__(self, a: argparse.Namespace) -> None:
        self.a = a
        self.node = rclpy.create_node(f"standin_{a.role}")
        self.dt = 1.0 / a.rate
        self.clock = TickClock(self.dt)
        topics = TOPICS[a.role]
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.ft_frame = a.ft_frame or ("lff_handle_ft" if a.role == "device" else "lff_slave_ft")
        self.frame = a.frame or ("lff_handle" if a.role == "device" else "lff_slave_base")
        self.pub_ft = self.node.create_publisher(TYPES[a.ft_type], topics["ft"], qos)
        self.pub_twist = self.node.create_publisher(TYPES[a.twist_type], topics["twist"], qos)
        self.pub_pos = (self.node.create_publisher(TYPES[a.position_type], topics["position"], qos)
                        if a.position_type != "none" else None)
        cmd_topic = topics["pose_command"] if a.command_type == "PoseStamped" else topics["command"]
        self.node.create_subscription(TYPES[a.command_type], cmd_topic, self._on_command, qos)
        self.u = 0.0
        self.u_s: float | None = None
        self.cmd_t: list[float] = []
        self.cmd: list[float] = []
        self.rows: list[tuple[float, ...]] = []
        self.published = 0
        self.malformed_sent = {"ft": {}, "twist": {}, "position": {}}
        self.t_loop: float | None = None  # monotonic time of the first command (the loop closed)
        self.loop_tick: int | None = None
        if a.times_from == "start":
            self.t_loop, self.loop_tick = time.monotonic(), 0
        self.t_start_traj: float | None = None
        self.ticks = 0
        self.last_publish_s = math.nan
        if a.role == "device":
            op = OperatorParams() if a.operator != "idle" else OperatorParams(hand_mass_kg=0.0, kp_N_m=0.0, kd_Ns_m=0.0)
            self.sim = DeviceSim(1, HapticDeviceParams(), op, FTSensorParams())
            self.traj = paper_trajectory(pushes=a.pushes)
            self.x_d, self.dx_d = 0.0, 0.0
        else:
            self.plant = VirtualSlave(1)
            self.plant_p, self.wall = VirtualSlaveParams(), VirtualWallParams()
        self.node.create_timer(self.dt, self._tick)

    # ------------------------------------------------------------------ command
    def _on_command(self, msg) -> None:
        x = _command_x(self.a.command_type, msg, self.a.base[0])
        now = time.time()
        self.cmd_t.append(now)
        self.cmd.append(x)
        if math.isfinite(x):
            self.u, self.u_s = x, time.monotonic()
            if self.t_loop is None and (self.a.times_from == "command" or (
                    self.a.times_from == "motion" and abs(x) > 1e-6)):
                self.t_loop, self.loop_tick = self.u_s, self.ticks
            if self.a.role == "device" and self.t_start_traj is None and self.a.operator == "trajectory":
                self.t_start_traj = self.ticks * self.dt + self.a.start_delay

    # ------------------------------------------------------------------ tick
    def _tick(self) -> None:
        now = time.monotonic()
        elapsed = self.clock.elapsed(time.perf_counter())
        fresh = self.u_s is not None and now - self.u_s <= COMMAND_SILENT_S
        for _ in range(elapsed):
            self.ticks += 1
            t_sim = self.ticks * self.dt
            if self.a.role == "device":
                self._device_desired(t_sim)
                self.sim.step(self.x_d, self.dx_d, np.array([self.u if fresh else 0.0]), self.dt)
            elif self.a.command_type == "PoseStamped":
                if self.u_s is not None:  # the impedance controller tracks the newest reference (held)
                    self.plant.step_impedance(self.plant_p, self.wall, np.array([self.u]), self.a.stiffness,
                                              self.a.damping, self.dt)
            else:
                f_e = wall_force(self.wall, self.plant.x, self.plant.v)
                self.plant.step(self.plant_p, np.array([self.u if fresh else 0.0]), f_e, self.dt)
        if self.a.role == "device":
            f_meas, v = self.sim.sense()
            x, f_true = float(self.sim.x[0]), float(self.sim.f_h_true[0])
            f_pub = self.a.ft_sign * float(f_meas[0])
        else:
            x, v0 = float(self.plant.x[0]), float(self.plant.v[0])
            v = np.array([v0])
            f_true = f_pub = float(wall_force(self.wall, self.plant.x, self.plant.v)[0])
        self.rows.append((time.time(), x, float(v[0]), f_true, self.x_d if self.a.role == "device" else 0.0))
        t_run = now - self.t_loop if self.t_loop is not None else -math.inf
        if t_run >= self.a.silent_after:
            return
        bad = self._malformed_due(t_run)
        self._publish(f_pub, float(v[0]), x, bad)
        self.published += 1
        self.last_publish_s = time.time()

    def _device_desired(self, t_sim: float) -> None:
        a = self.a
        if a.operator == "trajectory":
            if self.t_start_traj is not None and t_sim >= self.t_start_traj:
                self.x_d, self.dx_d = self.traj.desired(t_sim - self.t_start_traj)
        elif a.operator == "push":
            tp = (self.ticks - self.loop_tick) * self.dt - a.push_at if self.loop_tick is not None else -1.0
            # a 10 cm push along +x over 1 s (a smooth ramp), then held
            if tp <= 0.0:
                self.x_d, self.dx_d = 0.0, 0.0
            elif tp < 1.0:
                self.x_d = 0.1 * (tp - math.sin(2 * math.pi * tp) / (2 * math.pi))
                self.dx_d = 0.1 * (1.0 - math.cos(2 * math.pi * tp))
            else:
                self.x_d, self.dx_d = 0.1, 0.0

    def _malformed_due(self, t_run: float) -> str | None:
        """Every 5 ms from --malformed-at: the kind of bad sample to send now (round robin), None after."""
        a = self.a
        if t_run < a.malformed_at:
            return None
        kinds = ["bytes", "nan", "frame"]
        k = getattr(self, "_bad_sent", 0)  # (counted, not slotted by time: a stalled tick skips none)
        if k >= a.malformed_count * len(kinds) or t_run - getattr(self, "_bad_t", -math.inf) < 0.005:
            return None
        self._bad_sent, self._bad_t = k + 1, t_run
        return kinds[k % len(kinds)]

    def _publish(self, f: float, v: float, x: float, bad: str | None) -> None:
        a, node = self.a, self.node
        base = a.base
        pos = (base[0] + x, base[1], base[2])
        if bad is None:
            self.pub_ft.publish(_vector_msg(a.ft_type, f, self.ft_frame, node))
            self.pub_twist.publish(_vector_msg(a.twist_type, v, self.frame, node))
            if self.pub_pos is not None:
                self.pub_pos.publish(_position_msg(a.position_type, pos, self.frame, node))
            return
        streams = [("ft", self.pub_ft, a.ft_type), ("twist", self.pub_twist, a.twist_type)]
        if self.pub_pos is not None:
            streams.append(("position", self.pub_pos, a.position_type))
        for key, pub, type_name in streams:
            kind = bad if bad != "frame" or type_name.endswith("Stamped") else "nan"
            if bad == "frame" and not type_name.endswith("Stamped"):
                # a type without a header has no frame to get wrong: a good sample instead
                msg = (_vector_msg(type_name, f if key == "ft" else v, self.frame, node) if key != "position"
                       else _position_msg(type_name, pos, self.frame, node))
                pub.publish(msg)
                continue
            if kind == "bytes":
                pub.publish(b"\x00\x01\x00\x00\x07")  # serialised bytes that hold no such message
            elif key == "position":
                msg = _position_msg(type_name, (math.nan, base[1], base[2]) if kind == "nan" else pos, self.frame, node)
                if kind == "frame":
                    msg.header.frame_id = "wrong_frame"
                pub.publish(msg)
            else:
                msg = _vector_msg(type_name, math.nan if kind == "nan" else (f if key == "ft" else v),
                                  self.ft_frame if key == "ft" else self.frame, node)
                if kind == "frame":
                    msg.header.frame_id = "wrong_frame"
                pub.publish(msg)
            self.malformed_sent[key][kind] = self.malformed_sent[key].get(kind, 0) + 1

    def save(self) -> None:
        if self.a.trace is None:
            return
        rows = np.array(self.rows) if self.rows else np.zeros((0, 5))
        np.savez(self.a.trace, t=rows[:, 0], x=rows[:, 1], v=rows[:, 2], f=rows[:, 3], x_d=rows[:, 4],
                 cmd_t=np.array(self.cmd_t), cmd=np.array(self.cmd), last_publish_s=self.last_publish_s,
                 published=self.published, malformed_sent=json.dumps(self.malformed_sent),
                 missed_ticks=self.clock.missed)


def main(argv: list[str] | None = None) -> int:
    global STAMP_OFFSET_NS
    a = parse_args(argv)
    STAMP_OFFSET_NS = int(round(a.stamp_offset * 1e9))
    rclpy.init()
    stop = {"flag": False}
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.__setitem__("flag", True))
    standin = StandIn(a)
    from rclpy.experimental import EventsExecutor

    ex = EventsExecutor()
    ex.add_node(standin.node)
    if a.rt_priority:
        try:  # the calling (executor) thread only: the DDS threads rclpy already started keep SCHED_OTHER
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(a.rt_priority))
        except (PermissionError, OSError) as exc:
            print(f"standin: SCHED_FIFO {a.rt_priority} not permitted ({exc}); normal scheduling", file=sys.stderr)
    if a.ready_file is not None:
        a.ready_file.touch()
    deadline = time.monotonic() + a.run_s
    try:
        while not stop["flag"] and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
    finally:
        standin.save()
        ex.shutdown()
        standin.node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
