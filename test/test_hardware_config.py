"""Hardware mode's configuration (issue 14), before any node exists: the declared driver types, the
pose-command slave's requirements and the bring-up check's options are validated by ``prepare`` (exit 2),
and the hardware inputs/outputs follow the declared types."""

from __future__ import annotations

from pathlib import Path

import pytest

from lff_bringup.bringup.hwcheck import hardware_inputs, hardware_outputs
from lff_bringup.bringup.plan import prepare
from lff_bringup.config import ConfigError
from lff_common.driver_msgs import DriverTypeError


@pytest.mark.parametrize(
    "args, message",
    [
        (["--mode", "sim", "--set", "master_controller.types.ft_wrench=Wrench"], "the device sim speaks the default types"),
        (["--mode", "sim", "--set", "master_controller.types.device_position=Point"], "types.device_position=Point"),
        (["--mode", "hardware", "--set", "master_controller.types.force_command=Twist"], "types.force_command"),
        (["--mode", "hardware", "--set", "master_controller.n_dof=6", "--set", "slave.n_dof=6",
          "--set", "master_controller.types.device_position=PoseStamped"], "n_dof 6"),
        (["--mode", "hardware", "--set", "slave.command=pose"], "types.robot_position PoseStamped"),
        (["--mode", "hardware", "--set", "slave.command=pose", "--set", "slave.types.robot_position=PoseStamped",
          "--set", "slave.controller.c3=1.0"], "controller.c3 must be 0"),
        (["--mode", "hardware", "--set", "slave.command=pose", "--set", "slave.types.robot_position=PoseStamped",
          "--set", "slave.controller.kp=0.0"], "controller.kp > 0"),
        (["--mode", "sim", "--check"], "--check checks the live drivers"),
        (["--mode", "hardware", "--check", "--isolate"], "--compose"),
        (["--mode", "hardware", "--check", "--test-force", "8"], "--test-force"),
        (["--mode", "hardware", "--check", "--push-timeout", "0"], "--push-timeout"),
    ],
)
def test_hardware_config_refused_before_start(args: list[str], message: str) -> None:
    with pytest.raises(ConfigError) as exc:
        prepare(args)
    assert message in str(exc.value)


def test_hardware_inputs_and_outputs_follow_the_declared_types() -> None:
    plan = prepare(["--mode", "hardware", "--set", "master_controller.types.device_twist=TwistStamped",
                    "--set", "master_controller.types.device_position=Point",
                    "--set", "master_controller.types.force_command=Float64MultiArray",
                    "--set", "slave.command=pose", "--set", "slave.types.robot_position=PoseStamped",
                    "--set", "slave.types.robot_wrench=Wrench"])
    got = {hw.topic: (hw.type_name, hw.frame_param) for hw in hardware_inputs(plan.values)}
    assert got == {
        "/lff/master/ft_wrench": ("geometry_msgs/msg/WrenchStamped", ("master_controller", "ft_frame_id")),
        "/lff/master/device_twist": ("geometry_msgs/msg/TwistStamped", ("master_controller", "command_frame_id")),
        "/lff/master/device_position": ("geometry_msgs/msg/Point", None),  # no header: no frame to check
        "/lff/slave/robot_twist": ("geometry_msgs/msg/Twist", None),
        "/lff/slave/robot_wrench": ("geometry_msgs/msg/Wrench", None),
        "/lff/slave/robot_position": ("geometry_msgs/msg/PoseStamped", ("slave", "robot_base_frame_id")),
    }
    outs = {o.topic: o.type_name for o in hardware_outputs(plan.values)}
    assert outs == {"/lff/master/force_command": "std_msgs/msg/Float64MultiArray",
                    "/lff/slave/command_pose": "geometry_msgs/msg/PoseStamped"}
    default = prepare(["--mode", "hardware"])
    assert {hw.topic for hw in hardware_inputs(default.values)} == {
        "/lff/master/ft_wrench", "/lff/master/device_twist", "/lff/slave/robot_twist", "/lff/slave/robot_wrench"}


def test_nodes_refuse_a_position_input_beyond_three_dof() -> None:
    from lff_bringup.config import resolve_graph
    from lff_slave.params import check_slave_drivers

    v = resolve_graph({"slave": {"n_dof": 4, "types.robot_position": "Point"}})["slave"]
    with pytest.raises(DriverTypeError, match="n_dof 4"):
        check_slave_drivers(v)
    v = resolve_graph({"slave": {"n_dof": 3, "types.robot_position": "Point"}})["slave"]
    check_slave_drivers(v)  # fine


REPO = Path(__file__).resolve().parents[1]


def test_the_worked_examples_configs_are_the_docs_and_resolve_to_the_declared_types() -> None:
    """docs/hardware.md's two worked examples name config files: they exist, hold exactly the YAML the
    page shows (comments above it aside), and the page's commands resolve to the driver types it lists."""
    import re

    import yaml

    page = (REPO / "docs" / "hardware.md").read_text()
    blocks = re.findall(r"```yaml\n(.*?)```", page, re.S)
    files = ["hw_ros2_control_device.yaml", "hw_cartesian_arm.yaml"]
    assert len(blocks) == len(files)
    for name, block in zip(files, blocks, strict=True):
        assert f"config/{name}" in page
        text = (REPO / "config" / name).read_text()
        assert yaml.safe_load(text) == yaml.safe_load(block), name
    dev = prepare(["--mode", "hardware", "--config", str(REPO / "config" / files[0]), "--only", "master,channel",
                   "--check", "--consent-test-force"])
    assert [n.name for n in dev.nodes] == ["master_controller", "channel"]
    ins = {hw.topic: hw.type_name for hw in hardware_inputs(dev.values)}
    assert ins["/lff/master/ft_wrench"] == "geometry_msgs/msg/WrenchStamped"
    assert ins["/lff/master/device_twist"] == "geometry_msgs/msg/TwistStamped"
    assert ins["/lff/master/device_position"] == "geometry_msgs/msg/PoseStamped"
    assert {o.topic: o.type_name for o in hardware_outputs(dev.values)}["/lff/master/force_command"] == \
        "std_msgs/msg/Float64MultiArray"
    arm = prepare(["--mode", "hardware", "--config", str(REPO / "config" / files[1]), "--only", "slave", "--check-only"])
    assert [n.name for n in arm.nodes] == ["slave"]
    assert {hw.topic: hw.type_name for hw in hardware_inputs(arm.values)}["/lff/slave/robot_position"] == \
        "geometry_msgs/msg/PoseStamped"
    assert {o.topic: o.type_name for o in hardware_outputs(arm.values)} == {
        "/lff/master/force_command": "geometry_msgs/msg/WrenchStamped",
        "/lff/slave/command_pose": "geometry_msgs/msg/PoseStamped"}
    assert arm.values["slave"]["controller.kp"] == 1000.0 and arm.values["slave"]["controller.c3"] == 0.0
