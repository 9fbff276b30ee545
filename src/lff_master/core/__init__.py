"""ROS-free control core of the master side (pure numpy; importable without rclpy)."""

from .bilateral import master_channel_step
from .controller import MasterController, MasterInputs, MasterParamError, MasterParams, MasterStep
from .device_sim import (
    DeviceModelError,
    DeviceSim,
    FTSensorParams,
    HapticDeviceParams,
    OperatorParams,
    Trajectory,
    TrajectorySegment,
    paper_trajectory,
)
from .ft_conditioning import FTConditioner, FTConditioningError, FTConditioningParams
from .gain_schedule import SCHEDULES, GainScheduleParams, ScheduleError, evaluate_alpha
from .passivity import (
    PASSIVITY_METHODS,
    GainPortResult,
    GainPortState,
    PassivityError,
    PassivityParams,
    full_dissipation_gamma,
    gain_port_step,
    model_based_gamma,
)

__all__ = [
    "master_channel_step",
    "MasterController",
    "MasterInputs",
    "MasterParamError",
    "MasterParams",
    "MasterStep",
    "DeviceModelError",
    "DeviceSim",
    "FTSensorParams",
    "HapticDeviceParams",
    "OperatorParams",
    "Trajectory",
    "TrajectorySegment",
    "paper_trajectory",
    "FTConditioner",
    "FTConditioningError",
    "FTConditioningParams",
    "SCHEDULES",
    "GainScheduleParams",
    "ScheduleError",
    "evaluate_alpha",
    "PASSIVITY_METHODS",
    "GainPortResult",
    "GainPortState",
    "PassivityError",
    "PassivityParams",
    "full_dissipation_gamma",
    "gain_port_step",
    "model_based_gamma",
]
