"""Parameters of the ``slave`` node: ROS-free specs and builders for the core dataclasses."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from lff_common.driver_msgs import COMMAND_TYPES, NO_POSITION, POSITION_TYPES, TWIST_TYPES, WRENCH_TYPES, DriverTypeError, check_position_dof
from lff_common.paramspec import ParamSpec
from lff_common.safety import MAX_FADE_TIME_S, SafetyParams

from .core import SlaveControllerParams, VirtualSlaveParams, VirtualWallParams

__all__ = ["SLAVE_PARAMS", "SLAVE_SAFETY_PARAMS", "SLAVE_DRIVER_PARAMS", "COMMANDS", "slave_models_from_values",
           "slave_safety_from_values", "check_slave_drivers"]

COMMANDS = ("force", "pose")

SLAVE_PARAMS: list[ParamSpec] = [
    ParamSpec("n_dof", 1, "Degrees of freedom handled", "", 1, 6, read_only=True),
    ParamSpec("rate_hz", 1000.0, "Control tick rate", "Hz", 100.0, 5000.0, read_only=True),
    ParamSpec("mode", "sim", "sim: integrate the virtual slave and wall; hardware: command a robot driver", choices=("sim", "hardware"), read_only=True),
    ParamSpec("command", "force", "force: command the coupling force F_c (/lff/slave/command_wrench); pose: command the position reference x_ref = x_s + F_c / K_p as PoseStamped in robot_base_frame_id (/lff/slave/command_pose) for a robot behind its own impedance controller of stiffness controller.kp (controller.kd unused, c3 must be 0; docs/hardware.md)", choices=COMMANDS, read_only=True),
    ParamSpec("controller.kp", 2500.0, "Slave position gain K_p", "N/m", 0.0, 1e5),
    ParamSpec("controller.kd", 40.0, "Slave velocity gain K_d", "N s/m", 0.0, 1e4),
    ParamSpec("controller.tdpa", True, "Slave-side channel TDPA passivity controller on"),
    ParamSpec("controller.e0", 0.05, "Initial energy budget of the slave-side PC", "J", 0.0, 10.0),
    ParamSpec("controller.force_limit", 200.0, "Bound of the slave coupling force", "N", 1e-3, 1e4),
    ParamSpec("controller.c3", 0.0, "Force feedforward gain C3 of the delayed operator force F_h(t - T_f) added to F_c (four-channel architecture, paper Fig. 2; 0 = P-Fc)", "1", 0.0, 10.0),
    ParamSpec("controller.catchup_velocity", 0.05, "The applied position reference follows x_cmd at most this much faster than |v_cmd| (a burst or a jump of x_cmd becomes a ramp; drift left by the PC is paid off at this rate)", "m/s", 1e-3, 100.0),
    ParamSpec("plant.mass", 2.0, "Virtual slave mass (sim mode)", "kg", 1e-3, 1000.0),
    ParamSpec("plant.damping", 0.0, "Virtual slave viscous damping (sim mode)", "N s/m", 0.0, 1000.0),
    ParamSpec("plant.impedance_damping", 40.0, "Damping D_r of the simulated robot's impedance controller (sim mode, command pose; its stiffness is controller.kp)", "N s/m", 0.0, 1e4),
    ParamSpec("wall.enabled", True, "Virtual wall present (sim mode)"),
    ParamSpec("wall.position", 0.2, "Virtual wall position along +x (sim mode)", "m", -10.0, 10.0),
    ParamSpec("wall.stiffness", 1200.0, "Virtual wall stiffness (sim mode)", "N/m", 0.0, 1e6),
    ParamSpec("wall.damping", 0.0, "Virtual wall damping (sim mode)", "N s/m", 0.0, 1e4),
]

# Frames, input validation, watchdogs, fades and e-stop of the slave (issue 6, lff_common.safety).
SLAVE_SAFETY_PARAMS: list[ParamSpec] = [
    ParamSpec("frame_id", "lff_slave", "header.frame_id of the data sent to the master and of SlaveState", read_only=True),
    ParamSpec("safety.master_frame_id", "lff_master", "Expected header.frame_id of the data received from the master (empty: any)", read_only=True),
    ParamSpec("command_frame_id", "lff_slave_tool", "Hardware mode: header.frame_id of the coupling force command to the robot driver", read_only=True),
    ParamSpec("robot_wrench_frame_id", "lff_slave_ft", "Hardware mode: expected header.frame_id of the robot's measured wrench F_e (empty: any)", read_only=True),
    ParamSpec("safety.master_timeout_s", 0.1, "Master data silent beyond this: v_cmd fades to 0, x_cmd is held", "s", 1e-3, 10.0),
    ParamSpec("safety.master_max_age_s", 1.0, "Master samples stamped older (or newer) than this are rejected (0 = off)", "s", 0.0, 10.0),
    ParamSpec("safety.input_timeout_s", 0.02, "Hardware mode: robot twist or wrench silent beyond this: the command fades out", "s", 1e-3, 1.0),
    ParamSpec("safety.max_age_s", 0.05, "Hardware mode: robot wrench samples stamped older (or newer) than this are rejected (0 = off)", "s", 0.0, 10.0),
    ParamSpec("safety.fade_time_s", 0.05, "Duration of a watchdog fade-out (1 -> 0)", "s", 1e-3, MAX_FADE_TIME_S),
    ParamSpec("safety.estop_fade_time_s", 0.01, "Duration of the e-stop fade-out (<= safety.fade_time_s)", "s", 1e-3, MAX_FADE_TIME_S),
    ParamSpec("safety.reengage_time_s", 0.5, "Duration of the ramp back (0 -> 1) when data is back or after a reset", "s", 0.0, 10.0),
    ParamSpec("safety.max_velocity", 5.0, "Twist samples (master or robot) beyond this magnitude are rejected", "m/s", 1e-3, 100.0),
    ParamSpec("safety.max_force", 1000.0, "Wrench samples (master F_h, robot F_e) beyond this magnitude are rejected", "N", 1e-3, 1e5),
    ParamSpec("safety.max_position", 10.0, "Master position samples x_cmd (and robot position samples, hardware mode) beyond this magnitude are rejected", "m", 1e-3, 1e3),
]
SLAVE_PARAMS += SLAVE_SAFETY_PARAMS

# The message types the robot's drivers speak (issue 14, lff_common.driver_msgs; docs/hardware.md).
SLAVE_DRIVER_PARAMS: list[ParamSpec] = [
    ParamSpec("robot_base_frame_id", "lff_slave_base", "Hardware mode: header.frame_id of the pose command, and the expected frame of the robot's PoseStamped position and TwistStamped twist (empty: any)", read_only=True),
    ParamSpec("types.command", "WrenchStamped", "Hardware mode, command force: message type of /lff/slave/command_wrench: WrenchStamped (frame command_frame_id), Wrench, or Float64MultiArray (n_dof values, force x y z, torque x y z)", choices=COMMAND_TYPES, read_only=True),
    ParamSpec("types.robot_twist", "Twist", "Hardware mode: message type of /lff/slave/robot_twist: Twist (no header: arrival time) or TwistStamped (frame robot_base_frame_id and stamp checked)", choices=TWIST_TYPES, read_only=True),
    ParamSpec("types.robot_wrench", "WrenchStamped", "Hardware mode: message type of /lff/slave/robot_wrench: WrenchStamped (frame robot_wrench_frame_id and stamp checked) or Wrench (no header: arrival time)", choices=WRENCH_TYPES, read_only=True),
    ParamSpec("types.robot_position", NO_POSITION, "Hardware mode: message type of /lff/slave/robot_position, the measured x_s (instead of integrating V_s): none, PoseStamped (frame robot_base_frame_id and stamp checked; needed by command pose) or Point; n_dof <= 3", choices=POSITION_TYPES, read_only=True),
]
SLAVE_PARAMS += SLAVE_DRIVER_PARAMS


def check_slave_drivers(v: Mapping[str, Any]) -> None:
    """The command option and the driver types fit together and n_dof (raises DriverTypeError)."""
    n = int(v["n_dof"])
    check_position_dof(str(v["types.robot_position"]), n)
    if v["command"] == "pose":
        if n > 3:
            raise DriverTypeError(f"command pose commands a position (x y z): n_dof {n} > 3")
        if float(v["controller.kp"]) <= 0.0:
            raise DriverTypeError("command pose needs controller.kp > 0 (set it to the robot's impedance stiffness)")
        if float(v["controller.c3"]) != 0.0:
            raise DriverTypeError("command pose renders no force feedforward: controller.c3 must be 0")
        if v["mode"] == "hardware" and v["types.robot_position"] != "PoseStamped":
            raise DriverTypeError("command pose needs the robot's pose (its start pose anchors the command): "
                                  "types.robot_position PoseStamped")


def slave_models_from_values(v: Mapping[str, Any]) -> tuple[SlaveControllerParams, VirtualSlaveParams, VirtualWallParams]:
    return (
        SlaveControllerParams(
            kp_N_m=float(v["controller.kp"]),
            kd_Ns_m=float(v["controller.kd"]),
            tdpa=bool(v["controller.tdpa"]),
            e0_J=float(v["controller.e0"]),
            force_limit_N=float(v["controller.force_limit"]),
            catchup_velocity_m_s=float(v["controller.catchup_velocity"]),
            c3=float(v["controller.c3"]),
            pose_command=v["command"] == "pose",
        ),
        VirtualSlaveParams(mass_kg=float(v["plant.mass"]), damping_Ns_m=float(v["plant.damping"]),
                           impedance_damping_Ns_m=float(v["plant.impedance_damping"])),
        VirtualWallParams(
            enabled=bool(v["wall.enabled"]),
            position_m=float(v["wall.position"]),
            stiffness_N_m=float(v["wall.stiffness"]),
            damping_Ns_m=float(v["wall.damping"]),
        ),
    )


def slave_safety_from_values(v: Mapping[str, Any]) -> SafetyParams:
    """Watchdog/fade snapshot of the slave (raises SafetyConfigError when inconsistent)."""
    return SafetyParams(
        input_timeout_s=float(v["safety.input_timeout_s"]),
        remote_timeout_s=float(v["safety.master_timeout_s"]),
        fade_time_s=float(v["safety.fade_time_s"]),
        estop_fade_time_s=float(v["safety.estop_fade_time_s"]),
        reengage_time_s=float(v["safety.reengage_time_s"]),
        fallback_damping_Ns_m=0.0,
    )
