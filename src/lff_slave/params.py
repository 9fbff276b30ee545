"""Parameters of the ``slave`` node: ROS-free specs and builders for the core dataclasses."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from lff_channel.paramspec import ParamSpec

from .core import SlaveControllerParams, VirtualSlaveParams, VirtualWallParams

__all__ = ["SLAVE_PARAMS", "slave_models_from_values"]

SLAVE_PARAMS: list[ParamSpec] = [
    ParamSpec("n_dof", 1, "Degrees of freedom handled", "", 1, 6, read_only=True),
    ParamSpec("rate_hz", 1000.0, "Control tick rate", "Hz", 100.0, 5000.0, read_only=True),
    ParamSpec("mode", "sim", "sim: integrate the virtual slave and wall; hardware: command a robot driver", choices=("sim", "hardware"), read_only=True),
    ParamSpec("controller.kp", 2500.0, "Slave position gain K_p", "N/m", 0.0, 1e5),
    ParamSpec("controller.kd", 40.0, "Slave velocity gain K_d", "N s/m", 0.0, 1e4),
    ParamSpec("controller.tdpa", True, "Slave-side channel TDPA passivity controller on"),
    ParamSpec("controller.e0", 0.05, "Initial energy budget of the slave-side PC", "J", 0.0, 10.0),
    ParamSpec("controller.force_limit", 200.0, "Bound of the slave coupling force", "N", 1e-3, 1e4),
    ParamSpec("plant.mass", 2.0, "Virtual slave mass (sim mode)", "kg", 1e-3, 1000.0),
    ParamSpec("plant.damping", 0.0, "Virtual slave viscous damping (sim mode)", "N s/m", 0.0, 1000.0),
    ParamSpec("wall.enabled", True, "Virtual wall present (sim mode)"),
    ParamSpec("wall.position", 0.2, "Virtual wall position along +x (sim mode)", "m", -10.0, 10.0),
    ParamSpec("wall.stiffness", 1200.0, "Virtual wall stiffness (sim mode)", "N/m", 0.0, 1e6),
    ParamSpec("wall.damping", 0.0, "Virtual wall damping (sim mode)", "N s/m", 0.0, 1e4),
]


def slave_models_from_values(v: Mapping[str, Any]) -> tuple[SlaveControllerParams, VirtualSlaveParams, VirtualWallParams]:
    return (
        SlaveControllerParams(
            kp_N_m=float(v["controller.kp"]),
            kd_Ns_m=float(v["controller.kd"]),
            tdpa=bool(v["controller.tdpa"]),
            e0_J=float(v["controller.e0"]),
            force_limit_N=float(v["controller.force_limit"]),
        ),
        VirtualSlaveParams(mass_kg=float(v["plant.mass"]), damping_Ns_m=float(v["plant.damping"])),
        VirtualWallParams(
            enabled=bool(v["wall.enabled"]),
            position_m=float(v["wall.position"]),
            stiffness_N_m=float(v["wall.stiffness"]),
            damping_Ns_m=float(v["wall.damping"]),
        ),
    )
