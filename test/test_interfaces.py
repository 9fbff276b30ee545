"""lff_interfaces: the generated messages import, have the documented fields, survive rclpy's CDR
serialization, carry RIHS01 type hashes, and travel through a real rclpy publisher/subscription."""

from __future__ import annotations

import json
import math
import os
import sys
import time
import uuid
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

MSG_DIR = Path(__file__).resolve().parents[1] / "src" / "lff_interfaces" / "msg"

D = "sequence<double>"
# The documented fields (src/lff_interfaces/msg/*.msg), in order, as rosidl reports them.
EXPECTED_FIELDS = {
    "PortEnergy": {
        "header": "std_msgs/Header",
        "seq": "uint64",
        "energy_in": D,
        "energy_out": D,
        "position": D,
    },
    "MasterState": {
        "header": "std_msgs/Header",
        "seq": "uint64",
        "state": "string",
        "gain_schedule": "string",
        "passivity_method": "string",
        "alpha": D,
        "alpha_dot": D,
        "gamma": D,
        "p_obs": D,
        "e_obs_gain": D,
        "e_obs_channel": D,
        "beta": D,
        "f_h": D,
        "f_e": D,
        "f_m": D,
        "force_command": D,
        "position": D,
        "velocity": D,
        "pc_active": "sequence<boolean>",
        "rejected_samples": "uint64",
        "fault_reason": "string",
    },
    "SlaveState": {
        "header": "std_msgs/Header",
        "seq": "uint64",
        "mode": "string",
        "x_cmd": D,
        "x_ref": D,
        "position": D,
        "velocity": D,
        "f_c": D,
        "f_e": D,
        "e_obs_channel": D,
        "pc_active": "sequence<boolean>",
    },
    "ChannelStats": {
        "header": "std_msgs/Header",
        "topics": "sequence<string>",
        "directions": "sequence<string>",
        "configured_delay": D,
        "measured_delay_mean": D,
        "measured_delay_p99": D,
        "measured_delay_last": D,
        "received": "sequence<uint64>",
        "forwarded": "sequence<uint64>",
        "dropped": "sequence<uint64>",
    },
}
NAMES = sorted(EXPECTED_FIELDS)
# Every interface in msg/ (others may add messages: they get the generic checks below).
ALL_NAMES = sorted(p.stem for p in MSG_DIR.glob("*.msg"))

_INT_BITS = {"octet": 8, "uint8": 8, "uint16": 16, "uint32": 32, "uint64": 64}
_SINT_BITS = {"int8": 8, "int16": 16, "int32": 32, "int64": 64}


def _msg_class(name: str):
    import lff_interfaces.msg

    return getattr(lff_interfaces.msg, name)


def _scalar(typ: str, i: int):
    """A non-default value of a rosidl basic type (i varies it per field)."""
    if typ in ("double", "float"):
        return 0.25 * (i + 1) if typ == "float" else math.pi * (i + 1)  # float: exact in 32 bit
    if typ in _INT_BITS:
        return 2 ** _INT_BITS[typ] - 1 - i  # the top of the range: catches a signed/unsigned mix-up
    if typ in _SINT_BITS:
        return -(2 ** (_SINT_BITS[typ] - 1)) + i
    if typ == "boolean":
        return True
    if typ in ("string", "wstring"):
        return f"v{i}-\u00e9"
    if typ == "char":
        return 65 + i
    raise AssertionError(f"no sample value for type {typ}: extend test_interfaces._scalar")


def _sample(name: str):
    """A message of type `name` with every field set to a non-default value."""
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

    msg = _msg_class(name)()
    for i, (field, typ) in enumerate(msg.get_fields_and_field_types().items()):
        if typ == "std_msgs/Header":
            value = Header(stamp=Time(sec=1_700_000_000 + i, nanosec=123_456_789), frame_id="world")
        elif typ.startswith("sequence<") and typ.endswith(">"):
            inner = typ[len("sequence<"):-1].split(",")[0]
            value = [_scalar(inner, i), _scalar(inner, i + 1), _scalar(inner, i + 2)]
            if inner in ("double", "float"):
                value.append(-1.5e-9)
        elif typ.endswith("]") and "[" in typ:  # fixed-size array T[N]
            inner, n = typ[:-1].split("[")
            value = [_scalar(inner, i + k) for k in range(int(n))]
        else:
            value = _scalar(typ, i)
        setattr(msg, field, value)
    return msg


def test_message_files_and_classes_match():
    """Every documented message has its .msg file, and every msg/*.msg has a generated class."""
    assert set(NAMES) <= set(ALL_NAMES)
    import lff_interfaces.msg

    for name in ALL_NAMES:
        assert hasattr(lff_interfaces.msg, name), f"lff_interfaces.msg.{name} was not generated"


@pytest.mark.parametrize("name", NAMES)
def test_fields_are_the_documented_ones(name):
    fields = _msg_class(name).get_fields_and_field_types()
    assert list(fields.items()) == list(EXPECTED_FIELDS[name].items())


@pytest.mark.parametrize("name", ALL_NAMES)
def test_serialization_round_trip(name):
    from rclpy.serialization import deserialize_message, serialize_message

    cls = _msg_class(name)
    msg = _sample(name)
    assert msg != cls()
    data = serialize_message(msg)
    assert isinstance(data, bytes) and len(data) > 4
    back = deserialize_message(data, cls)
    assert back == msg
    assert serialize_message(back) == data
    # The default message round-trips too.
    assert deserialize_message(serialize_message(cls()), cls) == cls()


def _installed_type_hashes(name: str) -> dict[str, str]:
    """Hashes rosidl wrote next to the installed interface: {type_name: RIHS01_...}."""
    try:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory("lff_interfaces"))
    except Exception:  # AMENT_PREFIX_PATH not set (wheels): the venv prefix is the install prefix
        share = Path(sys.prefix) / "share" / "lff_interfaces"
    desc = share / "msg" / f"{name}.json"
    if not desc.is_file():
        pytest.skip(f"no type description file {desc}")
    return {h["type_name"]: h["hash_string"] for h in json.loads(desc.read_text())["type_hashes"]}


@pytest.fixture
def ros_context():
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()


@pytest.mark.parametrize("name", ALL_NAMES)
def test_type_hash_available_and_consistent(name, ros_context):
    import rclpy

    type_name = f"lff_interfaces/msg/{name}"
    installed = _installed_type_hashes(name)[type_name]
    assert installed.startswith("RIHS01_") and len(installed) == len("RIHS01_") + 64

    node = rclpy.create_node(f"hash_probe_{uuid.uuid4().hex[:8]}", context=ros_context)
    try:
        topic = f"/lff_test/hash_{uuid.uuid4().hex[:8]}"
        node.create_publisher(_msg_class(name), topic, 1)
        infos = node.get_publishers_info_by_topic(topic)
        assert len(infos) == 1
        assert str(infos[0].topic_type_hash) == installed
    finally:
        node.destroy_node()


@pytest.mark.parametrize("name", ALL_NAMES)
def test_type_hash_matches_rosbags(name):
    """The recorder writes bags with rosbags: its RIHS01 hash from the .msg text must agree."""
    typesys = pytest.importorskip("rosbags.typesys")
    store = typesys.get_typestore(typesys.Stores.ROS2_JAZZY)
    type_name = f"lff_interfaces/msg/{name}"
    store.register(typesys.get_types_from_msg((MSG_DIR / f"{name}.msg").read_text(), type_name))
    assert store.hash_rihs01(type_name) == _installed_type_hashes(name)[type_name]


def test_publish_and_receive_master_state(ros_context):
    """A node publishes a MasterState; a subscription in the same domain receives it intact."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.serialization import serialize_message

    from lff_interfaces.msg import MasterState

    assert os.environ.get("ROS_DOMAIN_ID"), "the test runner sets a per-run ROS_DOMAIN_ID"
    node = rclpy.create_node(f"iface_probe_{uuid.uuid4().hex[:8]}", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    try:
        topic = f"/lff_test/master_state_{uuid.uuid4().hex[:8]}"
        received = []
        pub = node.create_publisher(MasterState, topic, 10)
        node.create_subscription(MasterState, topic, received.append, 10)
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert pub.get_subscription_count() > 0, "subscription did not match within 10 s"

        msg = _sample("MasterState")
        while not received and time.monotonic() < deadline:
            pub.publish(msg)
            executor.spin_once(timeout_sec=0.1)
        assert received, "no MasterState received within 10 s"
        assert received[0] == msg
        assert serialize_message(received[0]) == serialize_message(msg)
    finally:
        executor.shutdown()
        node.destroy_node()
