"""Every node declares exactly the parameters of its ROS-free spec table (the README is generated from
those tables), with the spec's type, range and read-only flag."""

from __future__ import annotations

import os

import pytest

pytestmark = pytest.mark.ros

rclpy = pytest.importorskip("rclpy")

from rclpy.context import Context  # noqa: E402

from lff_bringup.config import NODE_SPECS  # noqa: E402
from lff_bringup.params.docs import README, render  # noqa: E402
from lff_common.ros_params import PARAMETER_TYPES  # noqa: E402

NODE_CLASSES = {
    "master_controller": "lff_master.master_controller_node:MasterControllerNode",
    "master_device_sim": "lff_master.master_device_sim_node:MasterDeviceSimNode",
    "slave": "lff_slave.slave_node:SlaveNode",
    "channel": "lff_channel.channel_node:ChannelNode",
}
ROS_BUILTIN = {"use_sim_time", "start_type_description_service"}


@pytest.fixture
def context():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0") or 0))
    yield ctx
    rclpy.shutdown(context=ctx)


@pytest.mark.parametrize("node_name", sorted(NODE_CLASSES))
def test_node_declares_its_spec_table(context, node_name: str) -> None:
    module, cls = NODE_CLASSES[node_name].split(":")
    node_cls = getattr(__import__(module, fromlist=[cls]), cls)
    node = node_cls(node_name=node_name, context=context)
    try:
        specs = {s.name: s for s in NODE_SPECS[node_name]}
        declared = set(node._parameters) - ROS_BUILTIN
        assert declared == set(specs), f"declared but not in spec: {declared - set(specs)}; spec only: {set(specs) - declared}"
        for name, spec in specs.items():
            d = node.describe_parameter(name)
            assert d.type == PARAMETER_TYPES[spec.kind].value, name
            assert d.read_only == spec.read_only, name
            if spec.kind == "double" and spec.min is not None:
                assert d.floating_point_range[0].from_value == pytest.approx(spec.min), name
            if spec.kind == "double" and spec.max is not None:
                assert d.floating_point_range[0].to_value == pytest.approx(spec.max), name
            if spec.kind == "int" and spec.min is not None:
                assert d.integer_range[0].from_value == spec.min, name
            assert spec.unit in d.description, name
    finally:
        node.destroy_node()


def test_readme_parameter_tables_are_generated_from_the_specs() -> None:
    text = README.read_text()
    for node in NODE_SPECS:
        assert f"<!-- params:{node} -->" in text, f"README has no parameter table for {node}"
    assert render(text) == text, "README parameter tables are stale: python -m lff_bringup.params.docs --write"
