"""Target node for the lff-param tests: typed parameters with ranges and a consistency check.

Usage: python test/param_target_node.py NODE_NAME [NAMESPACE]
Prints ``READY <full name>`` once its parameter services exist; stops on SIGTERM/SIGINT.
"""

from __future__ import annotations

import signal
import sys
from typing import Any, List

import rclpy
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

__all__ = ["ParamTarget", "main"]

MODES = ("impedance", "admittance")


class ParamTarget(Node):
    """Declares the test parameters; rejects ``limits.f_min >= limits.f_max`` and unknown modes."""

    def __init__(self, name: str, namespace: str, context: Context) -> None:
        super().__init__(name, namespace=namespace, context=context)
        fp = FloatingPointRange
        self.declare_parameter(
            "gain.k_p",
            1.4,
            ParameterDescriptor(
                description="proportional gain [N/m]",
                floating_point_range=[fp(from_value=0.0, to_value=10.0, step=0.0)],
            ),
        )
        self.declare_parameter(
            "gain.k_d",
            0.2,
            ParameterDescriptor(
                description="damping [N s/m]",
                floating_point_range=[fp(from_value=0.0, to_value=5.0, step=0.0)],
            ),
        )
        self.declare_parameter(
            "limits.f_min",
            -5.0,
            ParameterDescriptor(
                description="lower force limit [N]",
                additional_constraints="must be < limits.f_max",
            ),
        )
        self.declare_parameter(
            "limits.f_max",
            5.0,
            ParameterDescriptor(
                description="upper force limit [N]",
                additional_constraints="must be > limits.f_min",
            ),
        )
        self.declare_parameter(
            "rate_hz",
            1000,
            ParameterDescriptor(
                description="control rate", integer_range=[IntegerRange(from_value=1, to_value=2000, step=1)]
            ),
        )
        self.declare_parameter(
            "mode",
            "impedance",
            ParameterDescriptor(description="control mode", additional_constraints="one of: " + ", ".join(MODES)),
        )
        self.declare_parameter("enabled", True)
        self.declare_parameter("weights", [1.0, 2.0, 3.0])
        self.declare_parameter("label", "x")
        self.declare_parameter(
            "frame_id", "base", ParameterDescriptor(description="fixed frame", read_only=True)
        )
        self.add_on_set_parameters_callback(self._check)

    def _check(self, params: List[Parameter]) -> SetParametersResult:
        new: dict[str, Any] = {p.name: p.value for p in params}
        f_min = new.get("limits.f_min", self.get_parameter("limits.f_min").value)
        f_max = new.get("limits.f_max", self.get_parameter("limits.f_max").value)
        if f_min >= f_max:
            return SetParametersResult(
                successful=False,
                reason=f"inconsistent limits: limits.f_min ({f_min}) must be < limits.f_max ({f_max})",
            )
        mode = new.get("mode")
        if mode is not None and mode not in MODES:
            return SetParametersResult(successful=False, reason=f"mode must be one of {', '.join(MODES)}")
        return SetParametersResult(successful=True)


def main(argv: List[str]) -> int:
    """Run the target until SIGTERM/SIGINT."""
    name = argv[1] if len(argv) > 1 else "param_target"
    namespace = argv[2] if len(argv) > 2 else "/"
    context = Context()
    rclpy.init(args=["param_target_node"], context=context)
    node = ParamTarget(name, namespace, context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    print(f"READY {node.get_fully_qualified_name()}", flush=True)
    try:
        while not stop and context.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        if context.ok():
            context.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
