"""Parameters of the master-side nodes (``master_controller``, ``master_device_sim``): ROS-free specs
and the builders that turn a flat ``{ros_name: value}`` dict into the core's parameter dataclasses."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from lff_common.driver_msgs import COMMAND_TYPES, NO_POSITION, POSITION_TYPES, TWIST_TYPES, WRENCH_TYPES
from lff_common.paramspec import ParamSpec

from .core.controller import ARCHITECTURES, MasterParams
from .core.device_sim import FTSensorParams, HapticDeviceParams, OperatorParams, Trajectory, paper_trajectory
from .core.ft_conditioning import FTConditioningParams
from .core.gain_schedule import SCHEDULES, GainScheduleParams
from .core.passivity import PASSIVITY_METHODS, PassivityParams
from lff_common.safety import MAX_FADE_TIME_S, SafetyParams

__all__ = [
    "MASTER_CONTROLLER_PARAMS",
    "MASTER_DEVICE_SIM_PARAMS",
    "SAFETY_PARAMS",
    "DEVICE_SIM_IO_PARAMS",
    "DRIVER_TYPE_PARAMS",
    "safety_params_from_values",
    "master_params_from_values",
    "device_models_from_values",
    "trajectory_from_values",
]

COMMON = [
    ParamSpec("n_dof", 1, "Degrees of freedom handled (1: the paper's x axis; 6: force and torque)", "", 1, 6, read_only=True),
    ParamSpec("rate_hz", 1000.0, "Control tick rate", "Hz", 100.0, 5000.0, read_only=True),
]

MASTER_CONTROLLER_PARAMS: list[ParamSpec] = COMMON + [
    ParamSpec("gain.schedule", "logistic", "Local force feedback gain schedule alpha(F_e) (Fig. 8, eq. 3)", choices=SCHEDULES),
    ParamSpec("gain.alpha_max", 1.4, "Maximum local force feedback gain alpha_max (constant schedule: alpha)", "1", 0.0, 10.0),
    ParamSpec("gain.k", 1.0, "Logistic steepness k (eq. 3)", "1/N", 1e-3, 100.0),
    ParamSpec("gain.f_e0", 10.0, "Logistic midpoint F_e0 (eq. 3)", "N", 0.0, 500.0),
    ParamSpec("gain.f_e_max", 30.0, "Linear schedule: |F_e| at which alpha reaches 0 (Fig. 8 left)", "N", 1e-3, 1000.0),
    ParamSpec("gain.on_norm", False, "Schedule all axes on the norm of the translational force instead of per axis"),
    ParamSpec("gain.alpha_rate_max", 500.0, "Bound of |d alpha/dt|: parameter steps become ramps the PC sees", "1/s", 1e-3, 1e6),
    ParamSpec("passivity.method", "tdpa", "Gain-port passivity controller (none, full eq. 5, model_based eq. 9, tdpa eq. 10-11)", choices=PASSIVITY_METHODS),
    ParamSpec("passivity.model_mass", 4.0, "Device inertia M assumed by the model-based PC (eq. 9)", "kg", 1e-3, 1000.0),
    ParamSpec("passivity.model_damping", 2.0, "Device viscous damping B assumed by the model-based PC (eq. 9)", "N s/m", 0.0, 1000.0),
    ParamSpec("passivity.v_floor", 1e-4, "Velocity floor guarding 1/V^2", "m/s", 1e-6, 1.0),
    ParamSpec("passivity.gamma_max", 1e5, "Cap of the injected damping gamma (the PC force gamma V stays bounded by |F_h - F~_m| plus the open debt, and by limits.force)", "N s/m", 0.0, 1e6),
    ParamSpec("passivity.gamma_release", 0.0, "Passive force filter: release time constant of gamma (0 = off)", "s", 0.0, 1.0),
    ParamSpec("bilateral.c2", 1.0, "Environmental force feedback gain C2 (eq. 2)", "1", 0.0, 10.0),
    ParamSpec("bilateral.architecture", "p_fc", "Bilateral controller: p_fc (F~_m = C2 F_c, position-computed force) or four_channel (paper Fig. 2: F~_m = C2 F_e + K_m (x_m - x_s) + B_m (V_m - V_s), delayed slave data; the slave adds C3 F_h); structural, set at start-up", choices=ARCHITECTURES, read_only=True),
    ParamSpec("bilateral.k_m", 300.0, "Four-channel master position coupling K_m to the delayed slave position", "N/m", 0.0, 1e5),
    ParamSpec("bilateral.b_m", 40.0, "Four-channel master velocity coupling B_m to the delayed slave velocity", "N s/m", 0.0, 1e4),
    ParamSpec("bilateral.channel_tdpa", True, "Master-side channel TDPA passivity controller on"),
    ParamSpec("bilateral.beta_max", 1e8, "Cap of the channel PC damping beta (a numeric guard: its force beta V never exceeds |F~_m|, so beta grows as 1/|V| near reversals)", "N s/m", 0.0, 1e12),
    ParamSpec("ft.lowpass_hz", 0.0, "F/T first-order low-pass cutoff (0 = off)", "Hz", 0.0, 500.0),
    ParamSpec("ft.deadband", 0.0, "F/T soft deadband", "N", 0.0, 20.0),
    ParamSpec("ft.saturation", 100.0, "F/T saturation per axis", "N", 1e-3, 1000.0),
    ParamSpec("ft.max_abs", 1000.0, "F/T samples beyond this magnitude are rejected as absurd", "N", 1e-3, 1e5),
    ParamSpec("limits.force", 60.0, "Bound of the device force command per axis", "N", 1e-3, 1000.0),
    ParamSpec("limits.force_rate", 20000.0, "Bound of the force command rate", "N/s", 1e-3, 1e7),
]

# Frames, input validation, watchdogs, fades and e-stop of the master controller (issue 6,
# lff_common.safety). Frame ids are read-only: they are what the graph was wired for.
SAFETY_PARAMS: list[ParamSpec] = [
    ParamSpec("ft_frame_id", "lff_handle_ft", "Expected header.frame_id of the handle F/T wrench (empty: any)", read_only=True),
    ParamSpec("command_frame_id", "lff_handle", "header.frame_id of the force command; the device twist is expressed in it too", read_only=True),
    ParamSpec("frame_id", "lff_master", "header.frame_id of the data sent to the slave and of MasterState", read_only=True),
    ParamSpec("safety.slave_frame_id", "lff_slave", "Expected header.frame_id of the data received from the slave (empty: any)", read_only=True),
    ParamSpec("safety.input_timeout_s", 0.02, "F/T or device twist silent beyond this: the force command fades out", "s", 1e-3, 1.0),
    ParamSpec("safety.slave_timeout_s", 0.1, "Slave data silent beyond this: F_e/F_c fade out, fallback (no LFF, extra damping)", "s", 1e-3, 10.0),
    ParamSpec("safety.fade_time_s", 0.05, "Duration of a watchdog fade-out of the command (1 -> 0)", "s", 1e-3, MAX_FADE_TIME_S),
    ParamSpec("safety.estop_fade_time_s", 0.01, "Duration of the e-stop fade-out (<= safety.fade_time_s)", "s", 1e-3, MAX_FADE_TIME_S),
    ParamSpec("safety.reengage_time_s", 0.5, "Duration of the ramp back (0 -> 1) when data is back or after a reset", "s", 0.0, 10.0),
    ParamSpec("safety.fallback_damping", 20.0, "Damping added while the slave link is down (safe fallback)", "N s/m", 0.0, 1000.0),
    ParamSpec("safety.max_age_s", 0.05, "F/T samples stamped older (or newer) than this are rejected (0 = off)", "s", 0.0, 10.0),
    ParamSpec("safety.slave_max_age_s", 1.0, "Slave samples stamped older (or newer) than this are rejected (0 = off)", "s", 0.0, 10.0),
    ParamSpec("safety.max_velocity", 5.0, "Device twist samples beyond this magnitude are rejected", "m/s", 1e-3, 100.0),
    ParamSpec("safety.max_slave_force", 1000.0, "Slave F_e / F_c samples beyond this magnitude are rejected", "N", 1e-3, 1e5),
]
MASTER_CONTROLLER_PARAMS += SAFETY_PARAMS

# The message types the device's drivers speak (issue 14, lff_common.driver_msgs; docs/hardware.md).
# Read-only: a topic's type is fixed when the node subscribes.
DRIVER_TYPE_PARAMS: list[ParamSpec] = [
    ParamSpec("types.ft_wrench", "WrenchStamped", "Message type of /lff/master/ft_wrench: WrenchStamped (frame ft_frame_id and stamp checked) or Wrench (no header: no frame check, arrival time)", choices=WRENCH_TYPES, read_only=True),
    ParamSpec("types.device_twist", "Twist", "Message type of /lff/master/device_twist: Twist (no header: arrival time) or TwistStamped (frame command_frame_id and stamp checked)", choices=TWIST_TYPES, read_only=True),
    ParamSpec("types.force_command", "WrenchStamped", "Message type of /lff/master/force_command: WrenchStamped (frame command_frame_id), Wrench, or Float64MultiArray (n_dof values in the order force x y z, torque x y z)", choices=COMMAND_TYPES, read_only=True),
    ParamSpec("types.device_position", NO_POSITION, "Message type of /lff/master/device_position, the measured device position used for x_m (x_cmd) instead of integrating V_m: none (integrate), PoseStamped (frame command_frame_id and stamp checked) or Point; n_dof <= 3", choices=POSITION_TYPES, read_only=True),
    ParamSpec("safety.max_position", 10.0, "Device position samples beyond this magnitude are rejected", "m", 1e-3, 1e3),
]
MASTER_CONTROLLER_PARAMS += DRIVER_TYPE_PARAMS

MASTER_DEVICE_SIM_PARAMS: list[ParamSpec] = COMMON + [
    ParamSpec("device.mass", 4.0, "Simulated device inertia M (eq. 6)", "kg", 1e-3, 1000.0),
    ParamSpec("device.damping", 2.0, "Simulated device viscous damping B (eq. 6)", "N s/m", 0.0, 1000.0),
    ParamSpec("device.coulomb", 2.0, "Simulated device Coulomb friction mu |F_N| (eq. 6)", "N", 0.0, 100.0),
    ParamSpec("device.coulomb_v_smooth", 0.005, "tanh smoothing velocity of the Coulomb friction", "m/s", 1e-6, 1.0),
    ParamSpec("operator.hand_mass", 0.5, "Operator hand mass on the handle", "kg", 0.0, 10.0),
    ParamSpec("operator.kp", 300.0, "Operator stiffness toward the desired trajectory", "N/m", 0.0, 1e4),
    ParamSpec("operator.kd", 3.0, "Operator damping toward the desired trajectory", "N s/m", 0.0, 1e3),
    ParamSpec("sensor.noise_std", 0.0, "Handle F/T sensor white noise standard deviation", "N", 0.0, 10.0),
    ParamSpec("sensor.bias", 0.0, "Handle F/T sensor bias on x", "N", -50.0, 50.0),
    ParamSpec("sensor.seed", 1, "Sensor noise seed", "", 0, 2**31 - 1, read_only=True),
    ParamSpec("trajectory.free_amplitude", 0.12, "Stroke of the free-motion cycles", "m", 0.0, 1.0, read_only=True),
    ParamSpec("trajectory.push_amplitude", 0.3, "Peak of the slow pushes (past the wall)", "m", 0.0, 1.0, read_only=True),
    ParamSpec("trajectory.push_frequency", 0.2, "Frequency of the slow pushes", "Hz", 0.01, 5.0, read_only=True),
    ParamSpec("trajectory.pushes", 2, "Number of slow pushes", "", 0, 20, read_only=True),
]

# Topics' frames and the start of the scripted trajectory of the ``master_device_sim`` node.
DEVICE_SIM_IO_PARAMS: list[ParamSpec] = [
    ParamSpec("ft_frame_id", "lff_handle_ft", "header.frame_id of the published handle F/T wrench", read_only=True),
    ParamSpec("command_frame_id", "lff_handle", "Expected header.frame_id of the force command (empty: any)", read_only=True),
    ParamSpec("trajectory.autostart", True, "Start the trajectory by itself once force commands arrive (else: ~/start)", read_only=True),
    ParamSpec("trajectory.start_delay", 1.0, "Rest between the first force command (or ~/start) and the trajectory start", "s", 0.0, 60.0, read_only=True),
    ParamSpec("command_timeout_s", 0.05, "Force command silent beyond this: the simulated amplifier applies zero", "s", 1e-3, 10.0),
    ParamSpec("command_max_abs", 1e4, "Force commands beyond this magnitude (or non-finite) are rejected", "N", 1e-3, 1e6),
]
MASTER_DEVICE_SIM_PARAMS += DEVICE_SIM_IO_PARAMS


def master_params_from_values(v: Mapping[str, Any]) -> MasterParams:
    """Build the controller's snapshot from resolved ``master_controller`` parameter values."""
    return MasterParams(
        schedule=GainScheduleParams(
            kind=v["gain.schedule"],
            alpha_max=float(v["gain.alpha_max"]),
            k_per_N=float(v["gain.k"]),
            f_e0_N=float(v["gain.f_e0"]),
            f_e_max_N=float(v["gain.f_e_max"]),
            on_norm=bool(v["gain.on_norm"]),
        ),
        passivity=PassivityParams(
            method=v["passivity.method"],
            model_mass_kg=float(v["passivity.model_mass"]),
            model_damping_Ns_m=float(v["passivity.model_damping"]),
            v_floor_m_s=float(v["passivity.v_floor"]),
            gamma_max_Ns_m=float(v["passivity.gamma_max"]),
            gamma_release_s=float(v["passivity.gamma_release"]),
        ),
        ft=FTConditioningParams(
            lowpass_hz=float(v["ft.lowpass_hz"]),
            deadband_N=float(v["ft.deadband"]),
            saturation_N=float(v["ft.saturation"]),
            max_abs_N=float(v["ft.max_abs"]),
        ),
        c2=float(v["bilateral.c2"]),
        channel_tdpa=bool(v["bilateral.channel_tdpa"]),
        architecture=str(v["bilateral.architecture"]),
        k_m_N_m=float(v["bilateral.k_m"]),
        b_m_Ns_m=float(v["bilateral.b_m"]),
        beta_max_Ns_m=float(v["bilateral.beta_max"]),
        alpha_rate_max_per_s=float(v["gain.alpha_rate_max"]),
        force_limit_N=float(v["limits.force"]),
        force_rate_limit_N_s=float(v["limits.force_rate"]),
    )


def safety_params_from_values(v: Mapping[str, Any]) -> SafetyParams:
    """Watchdog/fade snapshot of the master controller (raises SafetyConfigError when inconsistent)."""
    return SafetyParams(
        input_timeout_s=float(v["safety.input_timeout_s"]),
        remote_timeout_s=float(v["safety.slave_timeout_s"]),
        fade_time_s=float(v["safety.fade_time_s"]),
        estop_fade_time_s=float(v["safety.estop_fade_time_s"]),
        reengage_time_s=float(v["safety.reengage_time_s"]),
        fallback_damping_Ns_m=float(v["safety.fallback_damping"]),
    )


def device_models_from_values(v: Mapping[str, Any]) -> tuple[HapticDeviceParams, OperatorParams, FTSensorParams]:
    return (
        HapticDeviceParams(
            mass_kg=float(v["device.mass"]),
            damping_Ns_m=float(v["device.damping"]),
            coulomb_N=float(v["device.coulomb"]),
            coulomb_v_smooth_m_s=float(v["device.coulomb_v_smooth"]),
        ),
        OperatorParams(
            hand_mass_kg=float(v["operator.hand_mass"]), kp_N_m=float(v["operator.kp"]), kd_Ns_m=float(v["operator.kd"])
        ),
        FTSensorParams(noise_std_N=float(v["sensor.noise_std"]), bias_N=float(v["sensor.bias"]), seed=int(v["sensor.seed"])),
    )


def trajectory_from_values(v: Mapping[str, Any]) -> Trajectory:
    return paper_trajectory(
        free_amplitude_m=float(v["trajectory.free_amplitude"]),
        push_amplitude_m=float(v["trajectory.push_amplitude"]),
        push_frequency_hz=float(v["trajectory.push_frequency"]),
        pushes=int(v["trajectory.pushes"]),
    )
