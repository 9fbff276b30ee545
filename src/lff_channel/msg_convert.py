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


class MalformedMessage(ValueError):
    """Serialised bytes that do not hold the expected message (truncated, bad string, wrong layout)."""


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


class _HeaderLayout:
    """Encapsulation + Header with a fixed frame_id, as a struct format prefix and its payload length."""

    def __init__(self, frame_id: str) -> None:
        raw = frame_id.encode() + b"\x00"
        self.fmt = f"<4siII{len(raw)}s"
        self.args = (raw,)
        self.offset = 12 + len(raw)  # payload offset after the header

    def pad_to(self, offset: int, n: int) -> tuple[str, int]:
        aligned = _align(offset, n)
        return ("" if aligned == offset else f"{aligned - offset}x"), aligned


_ENCAPS = b"\x00\x01\x00\x00"


class WrenchStampedPacker:
    """Serialises WrenchStamped (fixed frame_id) from a stamp and an n-vector."""

    def __init__(self, frame_id: str) -> None:
        h = _HeaderLayout(frame_id)
        pad, _ = h.pad_to(h.offset, 8)
        self._s = struct.Struct(h.fmt + pad + "6d")
        self._frame = h.args[0]

    def pack(self, sec: int, nanosec: int, values: FloatArray) -> bytes:
        vals = [float(x) for x in values]
        if len(vals) < 6:
            vals += [0.0] * (6 - len(vals))
        return self._s.pack(_ENCAPS, sec, nanosec, len(self._frame), self._frame, *vals)


class TwistPacker:
    _s = struct.Struct("<4s6d")

    def pack(self, values: FloatArray) -> bytes:
        vals = [float(x) for x in values]
        if len(vals) < 6:
            vals += [0.0] * (6 - len(vals))
        return self._s.pack(_ENCAPS, *vals)


class PortEnergyPacker:
    """Serialises PortEnergy (fixed frame_id, n entries per array)."""

    def __init__(self, frame_id: str, n: int) -> None:
        h = _HeaderLayout(frame_id)
        fmt = h.fmt
        pad, off = h.pad_to(h.offset, 8)
        fmt += pad + "Q"
        off += 8
        for _ in range(3):
            pad, off = h.pad_to(off, 4)
            fmt += pad + "I"
            off += 4
            pad, off = h.pad_to(off, 8)
            fmt += pad + f"{n}d"
            off += 8 * n
        self._s = struct.Struct(fmt)
        self._frame = h.args[0]
        self._n = n

    def pack(self, sec: int, nanosec: int, seq: int, e_in: FloatArray, e_out: FloatArray, position: FloatArray) -> bytes:
        n = self._n
        return self._s.pack(
            _ENCAPS, sec, nanosec, len(self._frame), self._frame, seq,
            n, *[float(x) for x in e_in], n, *[float(x) for x in e_out], n, *[float(x) for x in position],
        )
