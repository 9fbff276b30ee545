"""Converters between geometry_msgs and the core's per-DoF numpy vectors (the only place that knows the
axis mapping).

n-DoF vectors are (force x, y, z, torque x, y, z) for a wrench and (linear x, y, z, angular x, y, z) for
a twist, truncated to the first ``n`` entries: n_dof 1 is axis x only (``Wrench.force.x``,
``Twist.linear.x``), n_dof 6 is the full wrench/twist. Unused axes are written as 0.
"""

from __future__ import annotations

import array
import struct

import numpy as np
from numpy.typing import NDArray

from .driver_msgs import MalformedMessage, UnsupportedEncoding, full_name, input_decoder

__all__ = [
    "wrench_to_array",
    "array_to_wrench",
    "twist_to_array",
    "array_to_twist",
    "stamp_to_sec",
    "to_float_seq",
    "MalformedMessage",
    "parse_wrench_stamped",
    "parse_twist",
    "parse_port_energy",
    "WrenchStampedPacker",
    "TwistPacker",
    "PortEnergyPacker",
    "MasterStatePacker",
    "SlaveStatePacker",
    "OperatorTargetPacker",
    "MASTER_STATE_ARRAYS",
    "SLAVE_STATE_ARRAYS",
    "driver_input_parser",
    "message_class",
]

FloatArray = NDArray[np.float64]


def wrench_to_array(wrench, n: int) -> FloatArray:
    """``geometry_msgs/Wrench`` -> shape (n,) array."""
    f, t = wrench.force, wrench.torque
    if n == 1:
        return np.array((f.x,))
    return np.array((f.x, f.y, f.z, t.x, t.y, t.z)[:n])


def array_to_wrench(values: FloatArray, wrench) -> None:
    """Write an (n,) vector into a ``geometry_msgs/Wrench`` in place (other axes 0)."""
    _write(values, wrench.force, wrench.torque)


def twist_to_array(twist, n: int) -> FloatArray:
    """``geometry_msgs/Twist`` -> shape (n,) array."""
    v, w = twist.linear, twist.angular
    if n == 1:
        return np.array((v.x,))
    return np.array((v.x, v.y, v.z, w.x, w.y, w.z)[:n])


def array_to_twist(values: FloatArray, twist) -> None:
    _write(values, twist.linear, twist.angular)


def _write(values: FloatArray, lin, ang) -> None:
    n = len(values)
    vals = [float(x) for x in values] + [0.0] * (6 - n)
    lin.x, lin.y, lin.z, ang.x, ang.y, ang.z = vals


def stamp_to_sec(stamp) -> float:
    """``builtin_interfaces/Time`` -> seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def to_float_seq(values: FloatArray) -> array.array:
    """An ``array('d')`` for a ``float64[]`` message field (the fast path of the generated setter)."""
    return array.array("d", np.ascontiguousarray(values, dtype=np.float64).tobytes())


# ------------------------------------------------------------------------------------------ raw CDR
# The 1 kHz nodes subscribe with ``raw=True`` and publish bytes: building and tearing down the Python
# message objects (WrenchStamped = 6 objects) costs more than the control math (PLATFORM.md: raw
# subscriptions took a 4-node emulation from 0.83 to 0.55 core). The layouts below are plain XCDR1
# little endian (encapsulation 0x0001), what rmw_fastrtps writes for these types; anything else
# (big endian, XCDR2 from another RMW) falls back to rclpy's own deserialisation.
_ENCAPS_CDR_LE = 1
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_D6 = struct.Struct("<6d")
_Q = struct.Struct("<Q")




def _guard(fn):
    """Every parser raises :class:`MalformedMessage` (a ValueError) and nothing else on bad bytes."""
    import functools

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except MalformedMessage:
            raise
        except Exception as exc:  # struct.error, UnicodeDecodeError, rclpy deserialisation errors
            raise MalformedMessage(f"{fn.__name__}: {type(exc).__name__}: {exc}") from None

    return wrapper


def _align(offset: int, n: int) -> int:
    return (offset + n - 1) & ~(n - 1)


def _is_cdr_le(data: bytes) -> bool:
    return len(data) >= 4 and data[0] == 0 and data[1] == _ENCAPS_CDR_LE


def _header(data: bytes) -> tuple[float, str, int]:
    """(stamp [s], frame_id, payload offset after the header) of a CDR message starting with a Header."""
    sec, nsec = _STAMP.unpack_from(data, 4)
    (length,) = _U32.unpack_from(data, 12)
    if length > len(data) - 16:
        raise MalformedMessage(f"frame_id length {length} beyond the message ({len(data)} bytes)")
    frame = data[16 : 16 + length - 1].decode() if length > 1 else ""
    return sec + nsec * 1e-9, frame, 12 + 4 + length - 4  # payload offset (without encapsulation)


@_guard
def parse_wrench_stamped(data: bytes, n: int) -> tuple[float, str, tuple[float, ...]]:
    """Raw ``geometry_msgs/WrenchStamped`` -> (stamp [s], frame_id, first n of force xyz torque xyz)."""
    if not _is_cdr_le(data):
        from geometry_msgs.msg import WrenchStamped
        from rclpy.serialization import deserialize_message

        m = deserialize_message(data, WrenchStamped)
        return stamp_to_sec(m.header.stamp), m.header.frame_id, tuple(wrench_to_array(m.wrench, n))
    stamp, frame, off = _header(data)
    return stamp, frame, _D6.unpack_from(data, 4 + _align(off, 8))[:n]


@_guard
def parse_twist(data: bytes, n: int) -> tuple[float, ...]:
    """Raw ``geometry_msgs/Twist`` -> first n of linear xyz angular xyz."""
    if not _is_cdr_le(data):
        from geometry_msgs.msg import Twist
        from rclpy.serialization import deserialize_message

        return tuple(twist_to_array(deserialize_message(data, Twist), n))
    return _D6.unpack_from(data, 4)[:n]


@_guard
def parse_port_energy(data: bytes) -> tuple[float, str, int, tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """Raw ``lff_interfaces/PortEnergy`` -> (stamp [s], frame_id, seq, energy_in, energy_out, position)."""
    if not _is_cdr_le(data):
        from rclpy.serialization import deserialize_message

        from lff_interfaces.msg import PortEnergy

        m = deserialize_message(data, PortEnergy)
        return (stamp_to_sec(m.header.stamp), m.header.frame_id, int(m.seq), tuple(m.energy_in),
                tuple(m.energy_out), tuple(m.position))
    stamp, frame, off = _header(data)
    off = _align(off, 8)
    (seq,) = _Q.unpack_from(data, 4 + off)
    off += 8
    seqs = []
    for _ in range(3):
        off = _align(off, 4)
        (count,) = _U32.unpack_from(data, 4 + off)
        off += 4
        if 8 * count > len(data):
            raise MalformedMessage(f"sequence length {count} beyond the message ({len(data)} bytes)")
        if count:
            off = _align(off, 8)
            seqs.append(struct.unpack_from(f"<{count}d", data, 4 + off))
            off += 8 * count
        else:
            seqs.append(())
    return stamp, frame, seq, seqs[0], seqs[1], seqs[2]


_ENCAPS = b"\x00\x01\x00\x00"
_ZEROS6 = (0.0,) * 6


def _floats(values) -> list:
    """Python floats of a short vector (``tolist`` for an ndarray: one C call instead of a loop)."""
    return values.tolist() if isinstance(values, np.ndarray) else [float(x) for x in values]


def _bools(values) -> list:
    return values.tolist() if isinstance(values, np.ndarray) else [bool(x) for x in values]


def _cdr_struct(kinds: tuple[str, ...], string_lengths: tuple[int, ...] = (), n: int = 0) -> struct.Struct:
    """``struct`` layout of a flat XCDR1 little-endian message: the encapsulation, then ``kinds`` in
    order: ``time`` (int32 sec, uint32 nanosec), ``string`` (uint32 length with the NUL, bytes, NUL;
    ``string_lengths`` gives the byte lengths without the NUL, in order), ``u32``, ``u64``, ``f64``,
    ``f64[]`` / ``bool[]`` (uint32 count, then ``n`` elements). Every field is aligned to its size
    relative to the payload start (after the encapsulation), padding bytes are zero: the bytes rmw_fastrtps
    puts on the wire for the same message (test/test_msg_convert.py checks this against rclpy)."""
    fmt = ["<4s"]
    off = 0
    lengths = iter(string_lengths)

    def put(code: str, size: int, align: int) -> None:
        nonlocal off
        pad = -off % align
        fmt.append(f"{pad}x{code}" if pad else code)
        off += pad + size

    for kind in kinds:
        if kind == "time":
            put("iI", 8, 4)
        elif kind == "string":
            length = next(lengths) + 1
            put(f"I{length}s", 4 + length, 4)
        elif kind == "u32":
            put("I", 4, 4)
        elif kind == "u64":
            put("Q", 8, 8)
        elif kind == "f64":
            put("d", 8, 8)
        elif kind == "f64[]":
            put("I", 4, 4)
            if n:
                put(f"{n}d", 8 * n, 8)
        elif kind == "bool[]":
            put("I", 4, 4)
            if n:
                put(f"{n}?", n, 1)
        else:
            raise ValueError(f"unknown CDR field kind {kind!r}")
    return struct.Struct("".join(fmt))


class _VariableStrings:
    """The layouts of one message type for each combination of its string lengths (a string's length
    moves the alignment of what follows), built once per combination."""

    _MAX_CACHED = 256

    def __init__(self, kinds: tuple[str, ...], n: int) -> None:
        self._kinds = kinds
        self._n = n
        self._structs: dict[tuple[int, ...], struct.Struct] = {}

    def get(self, lengths: tuple[int, ...]) -> struct.Struct:
        s = self._structs.get(lengths)
        if s is None:
            if len(self._structs) >= self._MAX_CACHED:  # e.g. fault texts of many lengths: never unbounded
                self._structs.clear()
            s = self._structs[lengths] = _cdr_struct(self._kinds, lengths, self._n)
        return s


class WrenchStampedPacker:
    """Serialises WrenchStamped (fixed frame_id) from a stamp and an n-vector."""

    def __init__(self, frame_id: str) -> None:
        self._frame = frame_id.encode()
        self._s = _cdr_struct(("time", "string", "f64", "f64", "f64", "f64", "f64", "f64"), (len(self._frame),))
        self._flen = len(self._frame) + 1

    def pack(self, sec: int, nanosec: int, values: FloatArray) -> bytes:
        vals = _floats(values)
        if len(vals) < 6:
            vals += _ZEROS6[len(vals):]
        return self._s.pack(_ENCAPS, sec, nanosec, self._flen, self._frame, *vals)


class TwistPacker:
    _s = struct.Struct("<4s6d")

    def pack(self, values: FloatArray) -> bytes:
        vals = _floats(values)
        if len(vals) < 6:
            vals += _ZEROS6[len(vals):]
        return self._s.pack(_ENCAPS, *vals)


class PortEnergyPacker:
    """Serialises PortEnergy (fixed frame_id, n entries per array)."""

    def __init__(self, frame_id: str, n: int) -> None:
        self._frame = frame_id.encode()
        self._flen = len(self._frame) + 1
        self._s = _cdr_struct(("time", "string", "u64", "f64[]", "f64[]", "f64[]"), (len(self._frame),), n)
        self._n = n

    def pack(self, sec: int, nanosec: int, seq: int, e_in: FloatArray, e_out: FloatArray, position: FloatArray) -> bytes:
        n = self._n
        return self._s.pack(
            _ENCAPS, sec, nanosec, self._flen, self._frame, seq,
            n, *_floats(e_in), n, *_floats(e_out), n, *_floats(position),
        )


MASTER_STATE_ARRAYS = (
    "alpha", "alpha_dot", "gamma", "p_obs", "e_obs_gain", "e_obs_channel", "beta", "f_h", "f_e", "f_m",
    "force_command", "position", "velocity",
)


class MasterStatePacker:
    """Serialises ``lff_interfaces/MasterState`` (fixed frame_id, n entries per array) straight to CDR:
    the 1 kHz diagnostics without building and serialising a message object with 14 arrays (about a
    quarter of the controller's tick). ``arrays``: the 13 float64[] fields in the order of
    :data:`MASTER_STATE_ARRAYS` (the message's order)."""

    _KINDS = ("time", "string", "u64", "string", "string", "string") + ("f64[]",) * 13 + ("bool[]", "u64", "string")

    def __init__(self, frame_id: str, n: int) -> None:
        self._frame = frame_id.encode()
        self._n = n
        self._layouts = _VariableStrings(self._KINDS, n)

    def pack(self, sec: int, nanosec: int, seq: int, state: str, gain_schedule: str, passivity_method: str,
             arrays: tuple, pc_active, rejected_samples: int, fault_reason: str) -> bytes:
        n = self._n
        st, gs, pm, fr = state.encode(), gain_schedule.encode(), passivity_method.encode(), fault_reason.encode()
        s = self._layouts.get((len(self._frame), len(st), len(gs), len(pm), len(fr)))
        args = [_ENCAPS, sec, nanosec, len(self._frame) + 1, self._frame, seq,
                len(st) + 1, st, len(gs) + 1, gs, len(pm) + 1, pm]
        for a in arrays:
            args.append(n)
            args += _floats(a)
        args.append(n)
        args += _bools(pc_active)
        args += (rejected_samples, len(fr) + 1, fr)
        return s.pack(*args)


SLAVE_STATE_ARRAYS = ("x_cmd", "x_ref", "position", "velocity", "f_c", "f_e", "e_obs_channel")


class SlaveStatePacker:
    """Serialises ``lff_interfaces/SlaveState`` (fixed frame_id and mode, n entries per array) straight to
    CDR; ``arrays``: the 7 float64[] fields in the order of :data:`SLAVE_STATE_ARRAYS`."""

    def __init__(self, frame_id: str, mode: str, n: int) -> None:
        frame, md = frame_id.encode(), mode.encode()
        kinds = ("time", "string", "u64", "string") + ("f64[]",) * 7 + ("bool[]",)
        self._s = _cdr_struct(kinds, (len(frame), len(md)), n)
        self._head = (len(frame) + 1, frame)
        self._mode = (len(md) + 1, md)
        self._n = n

    def pack(self, sec: int, nanosec: int, seq: int, arrays: tuple, pc_active) -> bytes:
        n = self._n
        args = [_ENCAPS, sec, nanosec, *self._head, seq, *self._mode]
        for a in arrays:
            args.append(n)
            args += _floats(a)
        args.append(n)
        args += _bools(pc_active)
        return self._s.pack(*args)


class OperatorTargetPacker:
    """Serialises ``lff_interfaces/OperatorTarget`` (fixed frame_id) straight to CDR."""

    _KINDS = ("time", "string", "f64", "f64", "string", "u32", "f64")

    def __init__(self, frame_id: str) -> None:
        self._frame = frame_id.encode()
        self._layouts = _VariableStrings(self._KINDS, 0)

    def pack(self, sec: int, nanosec: int, position: float, velocity: float, phase: str, segment: int,
             trajectory_time: float) -> bytes:
        ph = phase.encode()
        s = self._layouts.get((len(self._frame), len(ph)))
        return s.pack(_ENCAPS, sec, nanosec, len(self._frame) + 1, self._frame, float(position), float(velocity),
                      len(ph) + 1, ph, segment, float(trajectory_time))


def _rclpy_driver_decode(type_name: str, data: bytes, n: int) -> tuple:
    """rclpy's deserialisation of a driver input in an encapsulation :mod:`lff_common.driver_msgs` does
    not read, converted to what its decoders return."""
    from rclpy.serialization import deserialize_message

    m = deserialize_message(data, message_class(type_name))
    stamp = stamp_to_sec(m.header.stamp) if hasattr(m, "header") else None
    frame = m.header.frame_id if hasattr(m, "header") else None
    if type_name in ("WrenchStamped", "Wrench"):
        values = tuple(wrench_to_array(getattr(m, "wrench", m), 6)[:n])
    elif type_name in ("TwistStamped", "Twist"):
        values = tuple(twist_to_array(getattr(m, "twist", m), 6)[:n])
    elif type_name == "PoseStamped":
        p = m.pose.position
        values = (p.x, p.y, p.z)[:n]
    elif type_name == "Point":
        values = (m.x, m.y, m.z)[:n]
    else:  # Float64MultiArray
        values = tuple(m.data)
        if len(values) != n:
            raise MalformedMessage(f"Float64MultiArray with {len(values)} values, expected {n}")
    return stamp, frame, tuple(float(v) for v in values)


def driver_input_parser(type_name: str):
    """The raw-CDR parser of a driver input of the declared ``type_name`` (``lff_common.driver_msgs``):
    ``parse(data, n) -> (stamp [s] or None, frame_id or None, values)``, None where the type has no
    header; XCDR1 decoded without rclpy, another encapsulation deserialised by rclpy. Raises
    :class:`MalformedMessage` and nothing else on bad bytes."""
    decode = input_decoder(type_name)
    fallback = _guard(_rclpy_driver_decode)

    def parse(data: bytes, n: int) -> tuple:
        try:
            return decode(data, n)
        except UnsupportedEncoding:
            return fallback(type_name, data, n)

    parse.__name__ = f"parse_{type_name}"
    return parse


def message_class(type_name: str) -> type:
    """The rclpy message class of a declared driver type (``Twist`` -> ``geometry_msgs.msg.Twist``)."""
    import importlib

    pkg, _, name = full_name(type_name).split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)
