"""The raw CDR packers of ``lff_common.msg_convert`` write exactly what rclpy serialises for the same
message: byte-equal to ``serialize_message`` (with its padding bytes zeroed: rmw_fastrtps leaves padding
uninitialised and its buffer longer than the message) for random contents, and deserialised back to an
equal message. The padding is found by walking rclpy's own bytes with the message's field types (rosidl
introspection), not with the packers' layout code."""

from __future__ import annotations

import importlib
import struct

import numpy as np
import pytest

pytestmark = pytest.mark.ros

from lff_common.msg_convert import (  # noqa: E402
    MASTER_STATE_ARRAYS,
    SLAVE_STATE_ARRAYS,
    MasterStatePacker,
    OperatorTargetPacker,
    PortEnergyPacker,
    SlaveStatePacker,
    TwistPacker,
    WrenchStampedPacker,
)

_PRIMITIVES = {"double": 8, "float": 4, "int64": 8, "uint64": 8, "int32": 4, "uint32": 4, "int16": 2,
               "uint16": 2, "int8": 1, "uint8": 1, "octet": 1, "boolean": 1, "char": 1}


def _nested(type_name: str) -> type:
    pkg, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def _walk(cls: type, data: bytes, off: int, mask: bytearray) -> int:
    """Mark the data bytes of a message of ``cls`` starting at payload offset ``off``; returns the end."""

    def take(start: int, size: int) -> None:
        mask[4 + start : 4 + start + size] = b"\x01" * size

    for _, t in cls.get_fields_and_field_types().items():
        if t in _PRIMITIVES:
            size = _PRIMITIVES[t]
            off += -off % size
            take(off, size)
            off += size
        elif t == "string":
            off += -off % 4
            (length,) = struct.unpack_from("<I", data, 4 + off)
            take(off, 4 + length)
            off += 4 + length
        elif t.startswith("sequence<"):
            inner = t[len("sequence<"):-1]
            off += -off % 4
            (count,) = struct.unpack_from("<I", data, 4 + off)
            take(off, 4)
            off += 4
            if inner not in _PRIMITIVES:  # a sequence of messages (Float64MultiArray's layout.dim)
                for _ in range(count):
                    off = _walk(_nested(inner), data, off, mask)
                continue
            size = _PRIMITIVES[inner]
            if count:
                off += -off % size
                take(off, size * count)
                off += size * count
        else:
            off = _walk(_nested(t), data, off, mask)
    return off


def canonical(msg: object) -> bytes:
    """rclpy's serialisation of ``msg`` with its padding zeroed and its trailing slack cut."""
    from rclpy.serialization import serialize_message

    data = serialize_message(msg)
    assert data[:4] == b"\x00\x01\x00\x00"  # XCDR1 little endian, what the packers write
    mask = bytearray(len(data))
    mask[:4] = b"\x01" * 4
    end = 4 + _walk(type(msg), data, 0, mask)
    return bytes(b if m else 0 for b, m in zip(data[:end], mask[:end]))


def check(packed: bytes, msg: object) -> None:
    from rclpy.serialization import deserialize_message

    assert packed == canonical(msg)
    assert deserialize_message(packed, type(msg)) == msg


def _stamp(msg: object, rng: np.random.Generator) -> tuple[int, int]:
    sec, nsec = int(rng.integers(-2**31, 2**31)), int(rng.integers(0, 10**9))
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
    return sec, nsec


FRAMES = ["", "a", "ab", "abc", "abcd", "lff_master", "lff_slave", "lff_handle_ft", "x" * 17, "grüße"]
TEXTS = ["", "a", "active", "fault", "ft, twist silent for 52 ms (timeout 20 ms): command faded out", "µ", "logistic"]


def _values(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(0.0, 10.0, n) * 10.0 ** rng.integers(-300, 300, n)
    v[rng.random(n) < 0.1] = -0.0
    v[rng.random(n) < 0.05] = np.inf
    return v


@pytest.mark.parametrize("seed", range(12))
def test_wrench_twist_energy_packers_match_rclpy(seed: int) -> None:
    from geometry_msgs.msg import Twist, WrenchStamped

    from lff_interfaces.msg import PortEnergy

    rng = np.random.default_rng(seed)
    for n in range(1, 7):
        frame = FRAMES[int(rng.integers(len(FRAMES)))]
        v = _values(rng, n)
        w = WrenchStamped()
        w.header.frame_id = frame
        sec, nsec = _stamp(w, rng)
        full = list(v) + [0.0] * (6 - n)
        (w.wrench.force.x, w.wrench.force.y, w.wrench.force.z,
         w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z) = full
        check(WrenchStampedPacker(frame).pack(sec, nsec, v), w)
        check(WrenchStampedPacker(frame).pack(sec, nsec, list(v)), w)  # a plain sequence works too
        t = Twist()
        t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z = full
        check(TwistPacker().pack(v), t)
        e = PortEnergy()
        e.header.frame_id = frame
        sec, nsec = _stamp(e, rng)
        e.seq = int(rng.integers(0, 2**63))
        a, b, c = _values(rng, n), _values(rng, n), _values(rng, n)
        e.energy_in, e.energy_out, e.position = a.tolist(), b.tolist(), c.tolist()
        check(PortEnergyPacker(frame, n).pack(sec, nsec, e.seq, a, b, c), e)


@pytest.mark.parametrize("seed", range(12))
def test_state_packers_match_rclpy(seed: int) -> None:
    from lff_interfaces.msg import MasterState, OperatorTarget, SlaveState

    rng = np.random.default_rng(100 + seed)
    for n in range(1, 7):
        frame = FRAMES[int(rng.integers(len(FRAMES)))]
        texts = [TEXTS[int(rng.integers(len(TEXTS)))] for _ in range(4)]
        arrays = [_values(rng, n) for _ in MASTER_STATE_ARRAYS]
        pc = rng.random(n) < 0.5
        m = MasterState()
        m.header.frame_id = frame
        sec, nsec = _stamp(m, rng)
        m.seq = int(rng.integers(0, 2**64, dtype=np.uint64))
        m.state, m.gain_schedule, m.passivity_method, m.fault_reason = texts
        for name, a in zip(MASTER_STATE_ARRAYS, arrays):
            setattr(m, name, a.tolist())
        m.pc_active = pc.tolist()
        m.rejected_samples = int(rng.integers(0, 2**40))
        packer = MasterStatePacker(frame, n)
        check(packer.pack(sec, nsec, m.seq, texts[0], texts[1], texts[2], tuple(arrays), pc, m.rejected_samples,
                          texts[3]), m)
        # again with the layout cached, and with plain sequences
        check(packer.pack(sec, nsec, m.seq, texts[0], texts[1], texts[2], tuple(a.tolist() for a in arrays),
                          pc.tolist(), m.rejected_samples, texts[3]), m)

        s = SlaveState()
        s.header.frame_id = frame
        sec, nsec = _stamp(s, rng)
        s.seq = int(rng.integers(0, 2**63))
        s.mode = texts[0]
        arrays = [_values(rng, n) for _ in SLAVE_STATE_ARRAYS]
        for name, a in zip(SLAVE_STATE_ARRAYS, arrays):
            setattr(s, name, a.tolist())
        s.pc_active = pc.tolist()
        check(SlaveStatePacker(frame, texts[0], n).pack(sec, nsec, s.seq, tuple(arrays), pc), s)

        t = OperatorTarget()
        t.header.frame_id = frame
        sec, nsec = _stamp(t, rng)
        t.position, t.velocity = float(_values(rng, 1)[0]), float(_values(rng, 1)[0])
        t.phase = texts[1]
        t.segment = int(rng.integers(0, 2**32))
        t.trajectory_time = float(_values(rng, 1)[0])
        check(OperatorTargetPacker(frame).pack(sec, nsec, t.position, t.velocity, t.phase, t.segment,
                                               t.trajectory_time), t)


def test_master_state_field_order_is_the_message_order() -> None:
    from lff_interfaces.msg import MasterState, SlaveState

    fields = list(MasterState.get_fields_and_field_types())
    assert [f for f in fields if MasterState.get_fields_and_field_types()[f] == "sequence<double>"] == list(MASTER_STATE_ARRAYS)
    fields = SlaveState.get_fields_and_field_types()
    assert [f for f in fields if fields[f] == "sequence<double>"] == list(SLAVE_STATE_ARRAYS)


# ------------------------------------------------------------------------------------------ driver types
def _big_endian(msg: object) -> bytes:
    """``msg`` in XCDR1 big endian, written field by field from rclpy's own little-endian bytes (every
    primitive's bytes reversed in place: the alignment rules are the same)."""
    data = bytearray(canonical(msg))
    out = bytearray(data)
    out[1] = 0

    def flip(cls: type, off: int) -> int:
        for _, t in cls.get_fields_and_field_types().items():
            if t in _PRIMITIVES:
                size = _PRIMITIVES[t]
                off += -off % size
                out[4 + off : 4 + off + size] = data[4 + off : 4 + off + size][::-1]
                off += size
            elif t == "string":
                off += -off % 4
                (length,) = struct.unpack_from("<I", data, 4 + off)
                out[4 + off : 4 + off + 4] = data[4 + off : 4 + off + 4][::-1]
                off += 4 + length
            elif t.startswith("sequence<"):
                inner = t[len("sequence<"):-1]
                off += -off % 4
                (count,) = struct.unpack_from("<I", data, 4 + off)
                out[4 + off : 4 + off + 4] = data[4 + off : 4 + off + 4][::-1]
                off += 4
                for _ in range(count):
                    if inner in _PRIMITIVES:
                        size = _PRIMITIVES[inner]
                        off += -off % size
                        out[4 + off : 4 + off + size] = data[4 + off : 4 + off + size][::-1]
                        off += size
                    else:
                        off = flip(_nested(inner), off)
            else:
                off = flip(_nested(t), off)
        return off

    flip(type(msg), 0)
    return bytes(out)


def _vec6(rng: np.random.Generator, n: int) -> tuple[np.ndarray, list[float]]:
    v = rng.normal(0.0, 10.0, n) * 10.0 ** rng.integers(-30, 30, n)
    return v, list(v) + [0.0] * (6 - n)


@pytest.mark.parametrize("seed", range(8))
def test_driver_type_encoders_match_rclpy(seed: int) -> None:
    from geometry_msgs.msg import Point, PoseStamped, Twist, TwistStamped, WrenchStamped
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from lff_common.driver_msgs import (
        FLOAT64_ARRAY_LABEL, Float64ArrayEncoder, PointEncoder, PoseStampedEncoder, Vector6Encoder,
        Vector6StampedEncoder, command_encoder,
    )

    rng = np.random.default_rng(300 + seed)
    for n in range(1, 7):
        frame = FRAMES[int(rng.integers(len(FRAMES)))]
        v, full = _vec6(rng, n)
        w = WrenchStamped()
        w.header.frame_id = frame
        sec, nsec = _stamp(w, rng)
        (w.wrench.force.x, w.wrench.force.y, w.wrench.force.z,
         w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z) = full
        assert Vector6StampedEncoder(frame).pack(sec, nsec, v) == canonical(w)
        assert command_encoder("WrenchStamped", frame, n).pack(sec, nsec, v) == canonical(w)
        assert Vector6Encoder().pack(sec, nsec, v) == canonical(w.wrench)
        assert command_encoder("Wrench", frame, n).pack(sec, nsec, v) == canonical(w.wrench)
        ts = TwistStamped()
        ts.header.frame_id = frame
        sec, nsec = _stamp(ts, rng)
        ts.twist.linear.x, ts.twist.linear.y, ts.twist.linear.z, ts.twist.angular.x, ts.twist.angular.y, \
            ts.twist.angular.z = full
        assert Vector6StampedEncoder(frame).pack(sec, nsec, v) == canonical(ts)
        assert deserialize_message(Vector6Encoder().pack(0, 0, v), Twist) == ts.twist
        a = Float64MultiArray()
        a.layout.dim = [MultiArrayDimension(label=FLOAT64_ARRAY_LABEL, size=n, stride=n)]
        a.data = v.tolist()
        packed = Float64ArrayEncoder(n).pack(0, 0, v)
        assert packed == canonical(a)
        assert deserialize_message(packed, Float64MultiArray) == a
        assert command_encoder("Float64MultiArray", frame, n).pack(0, 0, v) == packed
        if n <= 3:
            ps = PoseStamped()
            ps.header.frame_id = frame
            sec, nsec = _stamp(ps, rng)
            q = rng.normal(size=4)
            q /= np.linalg.norm(q)
            ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = full[:3]
            ps.pose.orientation.x, ps.pose.orientation.y, ps.pose.orientation.z, ps.pose.orientation.w = q
            assert PoseStampedEncoder(frame).pack(sec, nsec, v, q) == canonical(ps)
            assert PointEncoder().pack(0, 0, v) == canonical(Point(x=full[0], y=full[1], z=full[2]))


@pytest.mark.parametrize("seed", range(8))
def test_driver_type_decoders_match_rclpy_little_and_big_endian(seed: int) -> None:
    """Decoded from rclpy's bytes (and from the same message in big endian): the values, frame and stamp
    ``deserialize_message`` gives; through msg_convert's parser too (its rclpy fallback included)."""
    from geometry_msgs.msg import Point, PoseStamped, TwistStamped, WrenchStamped
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from lff_common.driver_msgs import UnsupportedEncoding, decode_pose_stamped_full, input_decoder
    from lff_common.msg_convert import _rclpy_driver_decode, driver_input_parser

    rng = np.random.default_rng(400 + seed)
    for n in range(1, 7):
        frame = FRAMES[int(rng.integers(len(FRAMES)))]
        v, full = _vec6(rng, n)
        cases = []
        w = WrenchStamped()
        w.header.frame_id = frame
        sec, nsec = _stamp(w, rng)
        (w.wrench.force.x, w.wrench.force.y, w.wrench.force.z,
         w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z) = full
        cases.append(("WrenchStamped", w, (sec + nsec * 1e-9, frame, tuple(v))))
        cases.append(("Wrench", w.wrench, (None, None, tuple(v))))
        ts = TwistStamped()
        ts.header.frame_id = frame
        sec, nsec = _stamp(ts, rng)
        ts.twist.linear.x, ts.twist.linear.y, ts.twist.linear.z, ts.twist.angular.x, ts.twist.angular.y, \
            ts.twist.angular.z = full
        cases.append(("TwistStamped", ts, (sec + nsec * 1e-9, frame, tuple(v))))
        cases.append(("Twist", ts.twist, (None, None, tuple(v))))
        a = Float64MultiArray()
        a.layout.dim = [MultiArrayDimension(label="joints" * int(rng.integers(0, 3)), size=n, stride=n)] * int(rng.integers(0, 3))
        a.data = v.tolist()
        cases.append(("Float64MultiArray", a, (None, None, tuple(v))))
        if n <= 3:
            ps = PoseStamped()
            ps.header.frame_id = frame
            sec, nsec = _stamp(ps, rng)
            ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = full[:3]
            ps.pose.orientation.w = 1.0
            cases.append(("PoseStamped", ps, (sec + nsec * 1e-9, frame, tuple(v))))
            cases.append(("Point", Point(x=full[0], y=full[1], z=full[2]), (None, None, tuple(v))))
            assert decode_pose_stamped_full(serialize_message(ps))[2] == (*full[:3], 0.0, 0.0, 0.0, 1.0)
        for type_name, msg, expected in cases:
            for data in (serialize_message(msg), _big_endian(msg)):
                assert input_decoder(type_name)(data, n) == expected, type_name
                assert driver_input_parser(type_name)(data, n) == expected, type_name
            # another encapsulation id (XCDR2's) is not read here: the node's parser hands such bytes to
            # rclpy, whose result is converted like this (big endian, which rclpy reads too)
            other = b"\x00\x07\x00\x00" + serialize_message(msg)[4:]
            with pytest.raises(UnsupportedEncoding):
                input_decoder(type_name)(other, n)
            assert _rclpy_driver_decode(type_name, _big_endian(msg), n) == expected, type_name


@pytest.mark.parametrize("type_name", ["WrenchStamped", "Wrench", "TwistStamped", "Twist", "PoseStamped", "Point",
                                       "Float64MultiArray"])
def test_driver_type_decoders_reject_bad_bytes_with_malformed_message_only(type_name: str) -> None:
    import importlib

    from rclpy.serialization import serialize_message

    from lff_common.driver_msgs import MalformedMessage, full_name
    from lff_common.msg_convert import driver_input_parser

    pkg, _, name = full_name(type_name).split("/")
    msg = getattr(importlib.import_module(f"{pkg}.msg"), name)()
    if hasattr(msg, "header"):
        msg.header.frame_id = "lff_handle_ft"
    if type_name == "Float64MultiArray":
        msg.data = [1.0]
    good = serialize_message(msg)
    parse = driver_input_parser(type_name)
    assert parse(good, 1)[2] == ((1.0,) if type_name == "Float64MultiArray" else (0.0,))
    rng = np.random.default_rng(5)
    exact = canonical(msg)
    bad = [b"", b"\x00\x01", exact[:7], exact[: len(exact) // 2], exact[:-1] if type_name != "Float64MultiArray" else exact[:-8],
           b"\x00\x01\x00\x00" + b"\xff" * 12]
    bad += [bytes(rng.integers(0, 256, int(rng.integers(1, 80)), dtype=np.uint8)) for _ in range(200)]
    rejected = 0
    for data in bad:
        try:
            parse(data, 1)
        except MalformedMessage:
            rejected += 1
    assert rejected >= 6  # the hand-made ones at least; random bytes may happen to parse (then as values)
    for data in bad[:6]:
        with pytest.raises(MalformedMessage):
            parse(data, 1)
