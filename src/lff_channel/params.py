"""Parameters of the ``channel`` node (ROS-free specs) and the builder of the per-direction DelayModel."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .delay_line import MAX_DELAY_S, DelayModel
from lff_common.paramspec import ParamSpec

__all__ = ["CHANNEL_PARAMS", "DIRECTIONS", "delay_model_from_values", "direction_specs"]

DIRECTIONS = ("forward", "backward")

DEFAULT_TOPICS = {
    "forward": (
        ["/lff/master/to_slave/twist", "/lff/master/to_slave/wrench", "/lff/master/to_slave/energy"],
        ["/lff/slave/from_master/twist", "/lff/slave/from_master/wrench", "/lff/slave/from_master/energy"],
    ),
    "backward": (
        [
            "/lff/slave/to_master/twist",
            "/lff/slave/to_master/wrench",
            "/lff/slave/to_master/coupling_wrench",
            "/lff/slave/to_master/energy",
        ],
        [
            "/lff/master/from_slave/twist",
            "/lff/master/from_slave/wrench",
            "/lff/master/from_slave/coupling_wrench",
            "/lff/master/from_slave/energy",
        ],
    ),
}


def direction_specs(direction: str) -> list[ParamSpec]:
    inputs, outputs = DEFAULT_TOPICS[direction]
    label = "master to slave (T_f)" if direction == "forward" else "slave to master (T_b)"
    p = direction
    return [
        ParamSpec(f"{p}.topics", list(inputs), f"Input topics relayed {label}", read_only=True),
        ParamSpec(f"{p}.output_topics", list(outputs), f"Output topics, one per input topic, {label}", read_only=True),
        ParamSpec(f"{p}.types", [], "Optional message types (pkg/msg/Name) per input topic; unset or an empty entry: discover from the graph", read_only=True, type_hint="string_array"),
        ParamSpec(f"{p}.delay_s", 0.015, f"Constant one-way delay {label}", "s", 0.0, MAX_DELAY_S),
        ParamSpec(f"{p}.jitter_s", 0.0, f"Gaussian delay jitter (std) {label}", "s", 0.0, 0.5),
        ParamSpec(f"{p}.reorder", False, f"Let jittered packets overtake each other {label}"),
        ParamSpec(f"{p}.loss", 0.0, f"Packet loss probability {label}", "1", 0.0, 1.0),
        ParamSpec(f"{p}.spike_period_s", 0.0, f"Period of delay spikes (0 = none) {label}", "s", 0.0, 3600.0),
        ParamSpec(f"{p}.spike_duration_s", 0.0, f"Duration of each delay spike, <= spike_period_s {label}", "s", 0.0, 3600.0),
        ParamSpec(f"{p}.spike_delay_s", 0.0, f"Extra delay during a spike {label}", "s", 0.0, MAX_DELAY_S),
    ]


CHANNEL_PARAMS: list[ParamSpec] = (
    direction_specs("forward")
    + direction_specs("backward")
    + [
        ParamSpec("tick_rate_hz", 1000, "Delivery timer rate (delivery error +-0.5/tick_rate_hz)", "Hz", 100, 5000, read_only=True),
        ParamSpec("stats_period_s", 1.0, "Period of the ChannelStats report on /lff/channel/stats", "s", 0.05, 3600.0),
        ParamSpec("seed", 0, "Seed of the jitter and loss random numbers (backward uses seed + 1)", "", 0, 2**31 - 1, read_only=True),
    ]
)


def delay_model_from_values(v: Mapping[str, Any], direction: str) -> DelayModel:
    """DelayModel of one direction; raises ChannelConfigError when inconsistent."""
    p = direction
    return DelayModel(
        delay_s=float(v[f"{p}.delay_s"]),
        jitter_s=float(v[f"{p}.jitter_s"]),
        reorder=bool(v[f"{p}.reorder"]),
        loss=float(v[f"{p}.loss"]),
        spike_period_s=float(v[f"{p}.spike_period_s"]),
        spike_duration_s=float(v[f"{p}.spike_duration_s"]),
        spike_delay_s=float(v[f"{p}.spike_delay_s"]),
    )
