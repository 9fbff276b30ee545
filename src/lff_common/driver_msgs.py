"""ROS-free CDR codecs of the message types real drivers speak (issue 14), for the nodes' raw-bytes path.

A hardware topic of ``master_controller`` or ``slave`` declares its message type (read-only parameters
``types.*``); the node subscribes with ``raw=True`` and decodes the serialised bytes here, or encodes its
command here and publishes the bytes: no per-sample Python message object at 1 kHz.

Types and what the n-DoF vector is (the first ``n`` entries; unused ones written as 0):

=================== ========================================== ======== ===============================
type                vector                                     header   validated as
=================== ========================================== ======== ===============================
WrenchStamped       force x y z, torque x y z                  yes      frame_id, stamp (age, order)
Wrench              force x y z, torque x y z                  no       arrival time (watchdog)
TwistStamped        linear x y z, angular x y z                yes      frame_id, stamp (age, order)
Twist               linear x y z, angular x y z                no       arrival time (watchdog)
Float64MultiArray   ``data`` = the n values in the wrench      no       (a command: encoded only here)
                    order above, ``layout.dim`` one entry
                    labelled ``lff_dof`` (size n, stride n)
PoseStamped         position x y z (n <= 3)                    yes      frame_id, stamp (age, order)
Point               x y z (n <= 3)                             no       arrival time (watchdog)
=================== ========================================== ======== ===============================

Types without a header carry no frame and no stamp: their frame cannot be checked, and their time is
the arrival time at the node (which feeds the watchdog); the value checks (size, finite, magnitude)
apply to every type.

Encodings: XCDR1 little endian (what rmw_fastrtps writes, ``00 01 00 00``) and big endian
(``00 00 00 00``). Anything else raises :class:`UnsupportedEncoding`, which ``lff_common.msg_convert``
catches to fall back to rclpy's own deserialisation. Bad bytes raise :class:`MalformedMessage`, and
nothing else. test/test_msg_convert.py holds every encoder to rclpy's ``serialize_message`` byte for byte
and every decoder to ``deserialize_message``.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Callable, Sequence
from typing import Any

__all__ = [
    "MalformedMessage", "UnsupportedEncoding", "DriverTypeError",
    "WRENCH_TYPES", "TWIST_TYPES", "COMMAND_TYPES", "POSITION_TYPES", "NO_POSITION", "FULL_NAMES", "HAS_HEADER",
    "FLOAT64_ARRAY_LABEL", "full_name", "check_position_dof",
    "decode_vector6_stamped", "decode_vector6", "decode_pose_stamped", "decode_pose_stamped_full", "decode_point",
    "decode_float64_array", "input_decoder",
    "Vector6StampedEncoder", "Vector6Encoder", "Float64ArrayEncoder", "PoseStampedEncoder", "PointEncoder",
    "command_encoder",
]

WRENCH_TYPES: tuple[str, ...] = ("WrenchStamped", "Wrench")
TWIST_TYPES: tuple[str, ...] = ("Twist", "TwistStamped")
COMMAND_TYPES: tuple[str, ...] = ("WrenchStamped", "Wrench", "Float64MultiArray")
NO_POSITION = "none"
POSITION_TYPES: tuple[str, ...] = (NO_POSITION, "PoseStamped", "Point")
FULL_NAMES: dict[str, str] = {
    "WrenchStamped": "geometry_msgs/msg/WrenchStamped",
    "Wrench": "geometry_msgs/msg/Wrench",
    "TwistStamped": "geometry_msgs/msg/TwistStamped",
    "Twist": "geometry_msgs/msg/Twist",
    "PoseStamped": "geometry_msgs/msg/PoseStamped",
    "Point": "geometry_msgs/msg/Point",
    "Float64MultiArray": "std_msgs/msg/Float64MultiArray",
}
HAS_HEADER: dict[str, bool] = {k: k.endswith("Stamped") for k in FULL_NAMES}
FLOAT64_ARRAY_LABEL = "lff_dof"
MAX_POSITION_DOF = 3


class MalformedMessage(ValueError):
    """Serialised bytes that do not hold the expected message (truncated, bad string, wrong layout)."""


class UnsupportedEncoding(MalformedMessage):
    """Bytes in an encapsulation these codecs do not read (XCDR2, ...): the caller may deserialise them
    with rclpy instead."""


class DriverTypeError(ValueError):
    """A declared driver message type that is not one of the choices, or that does not fit n_dof."""


def full_name(type_name: str) -> str:
    """``pkg/msg/Name`` of a declared type (``Twist`` -> ``geometry_msgs/msg/Twist``)."""
    try:
        return FULL_NAMES[type_name]
    except KeyError:
        raise DriverTypeError(f"unknown driver message type {type_name!r}; one of {sorted(FULL_NAMES)}") from None


def check_position_dof(type_name: str, n: int) -> None:
    """Positions are translational: a position input needs n_dof <= 3 (raises :class:`DriverTypeError`)."""
    if type_name != NO_POSITION and n > MAX_POSITION_DOF:
        raise DriverTypeError(f"a {type_name} position gives x y z only: n_dof {n} needs {NO_POSITION!r} "
                              f"(x_m integrated from the twist)")


def _guard(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Every decoder raises :class:`MalformedMessage` (a ValueError) and nothing else on bad bytes."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except MalformedMessage:
            raise
        except Exception as exc:  # struct.error, UnicodeDecodeError, IndexError
            raise MalformedMessage(f"{fn.__name__}: {type(exc).__name__}: {exc}") from None

    return wrapper


_LE = {"u32": struct.Struct("<I"), "stamp": struct.Struct("<iI"), "d3": struct.Struct("<3d"),
       "d6": struct.Struct("<6d"), "d7": struct.Struct("<7d")}
_BE = {"u32": struct.Struct(">I"), "stamp": struct.Struct(">iI"), "d3": struct.Struct(">3d"),
       "d6": struct.Struct(">6d"), "d7": struct.Struct(">7d")}


def _layouts(data: bytes) -> dict[str, struct.Struct]:
    """The struct layouts of the message's encapsulation (XCDR1 LE or BE)."""
    if len(data) < 4:
        raise MalformedMessage(f"{len(data)} bytes: no encapsulation header")
    if data[0] != 0 or data[2:4] != b"\x00\x00":  # (options in use: let rclpy read it)
        raise UnsupportedEncoding(f"encapsulation {data[:4].hex()} is not plain XCDR1")
    if data[1] == 1:
        return _LE
    if data[1] == 0:
        return _BE
    raise UnsupportedEncoding(f"encapsulation {data[:4].hex()} is not XCDR1")


def _header(data: bytes, s: dict[str, struct.Struct]) -> tuple[float, str, int]:
    """(stamp [s], frame_id, payload offset after the header) of a message starting with a Header."""
    sec, nsec = s["stamp"].unpack_from(data, 4)
    if nsec >= 1_000_000_000:
        raise MalformedMessage(f"stamp nanosec {nsec} >= 1e9")
    (length,) = s["u32"].unpack_from(data, 12)
    if length < 1 or length > len(data) - 16:
        raise MalformedMessage(f"frame_id length {length} outside the message ({len(data)} bytes)")
    if data[16 + length - 1] != 0:
        raise MalformedMessage("frame_id not NUL-terminated")
    frame = data[16 : 16 + length - 1].decode()
    off = 12 + length  # payload offset (after the 4 encapsulation bytes)
    return sec + nsec * 1e-9, frame, off


def _check_size(data: bytes, end: int) -> None:
    if len(data) < 4 + end:
        raise MalformedMessage(f"message of {len(data)} bytes, expected at least {4 + end}")


@_guard
def decode_vector6_stamped(data: bytes, n: int) -> tuple[float, str, tuple[float, ...]]:
    """``WrenchStamped`` / ``TwistStamped`` bytes -> (stamp [s], frame_id, first n of the 6 values)."""
    s = _layouts(data)
    stamp, frame, off = _header(data, s)
    off += -off % 8
    _check_size(data, off + 48)
    return stamp, frame, s["d6"].unpack_from(data, 4 + off)[:n]


@_guard
def decode_vector6(data: bytes, n: int) -> tuple[None, None, tuple[float, ...]]:
    """``Wrench`` / ``Twist`` bytes -> (None, None, first n of the 6 values)."""
    s = _layouts(data)
    _check_size(data, 48)
    return None, None, s["d6"].unpack_from(data, 4)[:n]


@_guard
def decode_pose_stamped_full(data: bytes) -> tuple[float, str, tuple[float, ...]]:
    """``PoseStamped`` bytes -> (stamp [s], frame_id, (x, y, z, qx, qy, qz, qw))."""
    s = _layouts(data)
    stamp, frame, off = _header(data, s)
    off += -off % 8
    _check_size(data, off + 56)
    return stamp, frame, s["d7"].unpack_from(data, 4 + off)


def decode_pose_stamped(data: bytes, n: int) -> tuple[float, str, tuple[float, ...]]:
    """``PoseStamped`` bytes -> (stamp [s], frame_id, first n of position x y z)."""
    stamp, frame, pose = decode_pose_stamped_full(data)
    return stamp, frame, pose[:n]


@_guard
def decode_point(data: bytes, n: int) -> tuple[None, None, tuple[float, ...]]:
    """``Point`` bytes -> (None, None, first n of x y z)."""
    s = _layouts(data)
    _check_size(data, 24)
    return None, None, s["d3"].unpack_from(data, 4)[:n]


@_guard
def decode_float64_array(data: bytes, n: int) -> tuple[None, None, tuple[float, ...]]:
    """``Float64MultiArray`` bytes -> (None, None, data); the layout's dimensions are skipped, ``data``
    must hold exactly ``n`` values."""
    s = _layouts(data)
    u32 = s["u32"]
    (dims,) = u32.unpack_from(data, 4)
    off = 4
    if dims > len(data):
        raise MalformedMessage(f"{dims} layout dimensions in a message of {len(data)} bytes")
    for _ in range(dims):
        off += -off % 4
        (length,) = u32.unpack_from(data, 4 + off)
        if length > len(data):
            raise MalformedMessage(f"dimension label length {length} beyond the message")
        off += 4 + length
        off += -off % 4
        off += 8  # size, stride
    off += -off % 4
    off += 4  # data_offset
    (count,) = u32.unpack_from(data, 4 + off)
    off += 4
    if count != n:
        raise MalformedMessage(f"Float64MultiArray with {count} values, expected {n}")
    if count:
        off += -off % 8
    _check_size(data, off + 8 * count)
    fmt = ("<" if s is _LE else ">") + f"{count}d"
    return None, None, struct.unpack_from(fmt, data, 4 + off)


_INPUT_DECODERS: dict[str, Callable[[bytes, int], tuple[Any, Any, tuple[float, ...]]]] = {
    "WrenchStamped": decode_vector6_stamped,
    "TwistStamped": decode_vector6_stamped,
    "Wrench": decode_vector6,
    "Twist": decode_vector6,
    "PoseStamped": decode_pose_stamped,
    "Point": decode_point,
    "Float64MultiArray": decode_float64_array,
}


def input_decoder(type_name: str) -> Callable[[bytes, int], tuple[Any, Any, tuple[float, ...]]]:
    """The decoder of a declared input type: ``decode(data, n) -> (stamp or None, frame or None, values)``."""
    full_name(type_name)
    return _INPUT_DECODERS[type_name]


# ------------------------------------------------------------------------------------------ encoders
_ENCAPS = b"\x00\x01\x00\x00"  # XCDR1 little endian, what the encoders write


def _six(values: Sequence[float]) -> list[float]:
    vals = values.tolist() if hasattr(values, "tolist") else [float(x) for x in values]
    if len(vals) > 6:
        raise ValueError(f"at most 6 values, got {len(vals)}")
    return vals + [0.0] * (6 - len(vals))


def _header_struct(frame: bytes, tail: str) -> struct.Struct:
    """Encapsulation, Header (stamp, frame_id), padding to 8, then ``tail``."""
    flen = len(frame) + 1
    pad = -(12 + flen) % 8
    return struct.Struct(f"<4siII{flen}s{pad}x{tail}")


class Vector6StampedEncoder:
    """``WrenchStamped`` / ``TwistStamped`` with a fixed frame_id, from a stamp and up to 6 values."""

    def __init__(self, frame_id: str) -> None:
        self._frame = frame_id.encode()
        self._flen = len(self._frame) + 1
        self._s = _header_struct(self._frame, "6d")

    def pack(self, sec: int, nanosec: int, values: Sequence[float]) -> bytes:
        return self._s.pack(_ENCAPS, sec, nanosec, self._flen, self._frame, *_six(values))


class Vector6Encoder:
    """``Wrench`` / ``Twist`` from up to 6 values (``pack`` takes and ignores a stamp, like the others)."""

    _s = struct.Struct("<4s6d")

    def pack(self, sec: int, nanosec: int, values: Sequence[float]) -> bytes:
        return self._s.pack(_ENCAPS, *_six(values))


class Float64ArrayEncoder:
    """``Float64MultiArray`` of exactly ``n`` values, ``layout.dim`` = one dimension labelled
    :data:`FLOAT64_ARRAY_LABEL` (size n, stride n), ``data_offset`` 0: what a ros2_control
    forward command controller with ``n`` joints (or a Cartesian one with n axes) takes."""

    def __init__(self, n: int) -> None:
        if not 1 <= n <= 6:
            raise ValueError(f"n must be 1..6, got {n}")
        label = FLOAT64_ARRAY_LABEL.encode()
        llen = len(label) + 1
        # dims count, label (u32 length + bytes), pad to 4, size, stride, data_offset, data count, pad to 8, data
        off = 4 + 4 + llen
        pad4 = -off % 4
        off += pad4 + 4 + 4 + 4 + 4
        pad8 = -off % 8
        self._s = struct.Struct(f"<4sII{llen}s{pad4}xIIII{pad8}x{n}d")
        self._head = (1, llen, label, n, n, 0, n)
        self._n = n

    def pack(self, sec: int, nanosec: int, values: Sequence[float]) -> bytes:
        vals = values.tolist() if hasattr(values, "tolist") else [float(x) for x in values]
        if len(vals) != self._n:
            raise ValueError(f"expected {self._n} values, got {len(vals)}")
        return self._s.pack(_ENCAPS, *self._head, *vals)


class PoseStampedEncoder:
    """``PoseStamped`` with a fixed frame_id from a stamp, a position (up to 3 values, the rest 0) and an
    orientation quaternion (x, y, z, w)."""

    def __init__(self, frame_id: str) -> None:
        self._frame = frame_id.encode()
        self._flen = len(self._frame) + 1
        self._s = _header_struct(self._frame, "7d")

    def pack(self, sec: int, nanosec: int, position: Sequence[float], quaternion: Sequence[float]) -> bytes:
        p = position.tolist() if hasattr(position, "tolist") else [float(x) for x in position]
        if len(p) > 3 or len(quaternion) != 4:
            raise ValueError(f"position of at most 3 and a quaternion of 4 values, got {len(p)} and {len(quaternion)}")
        return self._s.pack(_ENCAPS, sec, nanosec, self._flen, self._frame, *(p + [0.0] * (3 - len(p))),
                            *(float(q) for q in quaternion))


class PointEncoder:
    """``Point`` from up to 3 values (``pack`` takes and ignores a stamp)."""

    _s = struct.Struct("<4s3d")

    def pack(self, sec: int, nanosec: int, values: Sequence[float]) -> bytes:
        p = values.tolist() if hasattr(values, "tolist") else [float(x) for x in values]
        if len(p) > 3:
            raise ValueError(f"at most 3 values, got {len(p)}")
        return self._s.pack(_ENCAPS, *(p + [0.0] * (3 - len(p))))


def command_encoder(type_name: str, frame_id: str, n: int) -> Any:
    """The encoder of a declared force-command type: ``.pack(sec, nanosec, values) -> bytes``."""
    if type_name not in COMMAND_TYPES:
        raise DriverTypeError(f"command type {type_name!r}: one of {COMMAND_TYPES}")
    if type_name == "WrenchStamped":
        return Vector6StampedEncoder(frame_id)
    if type_name == "Wrench":
        return Vector6Encoder()
    return Float64ArrayEncoder(n)
