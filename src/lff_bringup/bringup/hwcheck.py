"""Hardware mode's start-up check: every driver input of a started side present, of the right type and
in the expected frame, before the loop closes."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from . import graph as G
from .monitor import Monitor
from .plan import StartupError, log
from .runs import RunState

__all__ = ["HardwareInput", "hardware_inputs", "hardware_outputs", "hardware_check"]


# ------------------------------------------------------------------------------------------- hardware check
@dataclass(frozen=True)
class HardwareInput:
    side: str
    topic: str
    type_name: str                   # pkg/msg/Name
    frame_param: tuple[str, str] | None  # (node, parameter) holding the expected frame id (types with a header)
    what: str
    key: str = ""                    # the declared type's short name (WrenchStamped, Twist, ...)
    rate_node: str = ""              # the node whose rate_hz the input is expected at


# (side, default topic, node, types parameter, frame parameter of the stamped type, what)
_INPUTS = (
    ("master", G.T_FT, "master_controller", "types.ft_wrench", "ft_frame_id", "handle F/T sensor wrench"),
    ("master", G.T_TWIST, "master_controller", "types.device_twist", "command_frame_id", "haptic device twist"),
    ("master", G.T_POSITION, "master_controller", "types.device_position", "command_frame_id", "haptic device position"),
    ("slave", G.T_SLAVE_TWIST, "slave", "types.robot_twist", "robot_base_frame_id", "slave robot twist"),
    ("slave", G.T_SLAVE_WRENCH, "slave", "types.robot_wrench", "robot_wrench_frame_id", "slave F/T sensor wrench"),
    ("slave", G.T_SLAVE_POSITION, "slave", "types.robot_position", "robot_base_frame_id", "slave robot position"),
)


def hardware_inputs(values: dict[str, dict[str, Any]]) -> list[HardwareInput]:
    """The driver inputs of a hardware run in their declared types (a position only where declared)."""
    from lff_common.driver_msgs import HAS_HEADER, NO_POSITION, full_name

    out = []
    for side, topic, node, type_param, frame_param, what in _INPUTS:
        nv = values.get(node, {})
        declared = str(nv.get(type_param, NO_POSITION))
        if declared == NO_POSITION:
            continue
        out.append(HardwareInput(side, topic, full_name(declared), (node, frame_param) if HAS_HEADER[declared] else None,
                                 what, declared, node))
    return out


def hardware_outputs(values: dict[str, dict[str, Any]]) -> list[HardwareInput]:
    """The commands a hardware run publishes to the drivers, in their declared types."""
    from lff_common.driver_msgs import full_name

    mv, sv = values.get("master_controller", {}), values.get("slave", {})
    out = [HardwareInput("master", G.T_CMD, full_name(str(mv.get("types.force_command", "WrenchStamped"))),
                         ("master_controller", "command_frame_id"), "haptic device force command",
                         str(mv.get("types.force_command", "WrenchStamped")), "master_controller")]
    if sv.get("command") == "pose":
        out.append(HardwareInput("slave", G.T_SLAVE_POSE_CMD, full_name("PoseStamped"), ("slave", "robot_base_frame_id"),
                                 "slave robot pose command", "PoseStamped", "slave"))
    else:
        t = str(sv.get("types.command", "WrenchStamped"))
        out.append(HardwareInput("slave", G.T_SLAVE_CMD, full_name(t), ("slave", "command_frame_id"),
                                 "slave robot force command", t, "slave"))
    return out


def hardware_check(state: RunState, mon: Monitor, spin: Any) -> None:
    """Refuse to run (StartupError) when a driver input of a started side has no publisher within
    ``--input-timeout``, has another type, or its first message carries an unexpected ``frame_id``."""
    from lff_channel.channel_node import import_message_type

    plan = state.plan
    sides = {n.side for n in plan.nodes}
    problems: list[str] = []
    checked: list[str] = []
    for hw in hardware_inputs(plan.values):
        if hw.side not in sides:
            continue
        topic = mon.resolve(hw.topic)
        deadline = time.monotonic() + plan.args.input_timeout
        while time.monotonic() < deadline and not state.stop.is_set():
            if mon.node.count_publishers(topic) > 0:
                break
            spin(0.05)
        if mon.node.count_publishers(topic) == 0:
            problems.append(f"{hw.what}: no publisher on {topic} within {plan.args.input_timeout:g} s"
                            + (f" (remapped from {hw.topic})" if topic != hw.topic else ""))
            continue
        types = {t for name, ts in mon.node.get_topic_names_and_types() if name == topic for t in ts}
        if types and hw.type_name not in types:
            problems.append(f"{hw.what}: {topic} has type {', '.join(sorted(types))}, expected {hw.type_name}")
            continue
        expected = None
        if hw.frame_param is not None:
            expected = plan.values.get(hw.frame_param[0], {}).get(hw.frame_param[1])
        got: list[Any] = []
        from rclpy.qos import qos_profile_sensor_data

        sub = mon.node.create_subscription(import_message_type(hw.type_name), topic, got.append, qos_profile_sensor_data)
        deadline = time.monotonic() + plan.args.input_timeout
        while not got and time.monotonic() < deadline and not state.stop.is_set():
            spin(0.05)
        mon.node.destroy_subscription(sub)
        if not got:
            problems.append(f"{hw.what}: {topic} has a publisher but no message arrived within {plan.args.input_timeout:g} s")
            continue
        if expected and hasattr(got[0], "header") and got[0].header.frame_id != expected:
            problems.append(f"{hw.what}: {topic} is stamped in frame {got[0].header.frame_id!r}, expected {expected!r} "
                            f"({hw.frame_param[0]}.{hw.frame_param[1]})")
            continue
        checked.append(topic)
    if problems:
        raise StartupError("hardware inputs: " + "; ".join(problems))
    log(f"hardware inputs ok: {', '.join(checked)}")
