#!/usr/bin/env python3
"""Cost per sample of the driver types on the nodes' raw path (issue 14): ``lff_common.driver_msgs``'
decoders and encoders against rclpy's ``deserialize_message`` / building a message and
``serialize_message`` for the same type, and the node's whole input callback (parse, validate, store)
per type.

Run: ``.venv/bin/python benchmarks/bench_driver_msgs.py [--n 20000]``. Prints us per sample and the ratio
rclpy / lff per type. Exit status 1 if a decoder is not at least 2x cheaper than rclpy's deserialisation
(the reason the raw path exists: PLATFORM.md)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))


def _best(fn, n: int, repeat: int = 5) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t) / n)
    return best * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=20000, help="calls per timing (best of 5)")
    a = ap.parse_args(argv)
    import numpy as np
    from geometry_msgs.msg import Point, PoseStamped, Twist, TwistStamped, Wrench, WrenchStamped
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float64MultiArray

    from lff_common.driver_msgs import command_encoder
    from lff_common.msg_convert import driver_input_parser
    from lff_common.safety import InputValidator

    msgs = {"WrenchStamped": WrenchStamped(), "Wrench": Wrench(), "TwistStamped": TwistStamped(), "Twist": Twist(),
            "PoseStamped": PoseStamped(), "Point": Point(), "Float64MultiArray": Float64MultiArray(data=[1.0])}
    for m in msgs.values():
        if hasattr(m, "header"):
            m.header.frame_id = "lff_handle_ft"
    worst = float("inf")
    print(f"{'type':18s} {'lff decode us':>14s} {'rclpy deser us':>15s} {'ratio':>6s} {'callback us':>12s}")
    for name, m in msgs.items():
        data = serialize_message(m)
        parse = driver_input_parser(name)
        val = InputValidator(name, 1)
        lff = _best(lambda: parse(data, 1), a.n)
        ros = _best(lambda: deserialize_message(data, type(m)), a.n)

        def callback() -> None:  # what node_support.sample_callback does per sample
            stamp, frame, v = parse(data, 1)
            if val.check(v, stamp_s=None if stamp is None else 0.0, frame_id=frame, now_s=0.0):
                np.array(v)

        cb = _best(callback, a.n)
        worst = min(worst, ros / lff)
        print(f"{name:18s} {lff:14.2f} {ros:15.2f} {ros / lff:6.1f} {cb:12.2f}")
    print(f"\n{'command type':18s} {'lff encode us':>14s} {'rclpy build+ser us':>19s} {'ratio':>6s}")
    vals = np.array([1.5])
    for name in ("WrenchStamped", "Wrench", "Float64MultiArray"):
        enc = command_encoder(name, "lff_handle", 1)
        lff = _best(lambda: enc.pack(1, 2, vals), a.n)

        def ros_build(name=name) -> bytes:
            if name == "WrenchStamped":
                w = WrenchStamped()
                w.header.frame_id = "lff_handle"
                w.header.stamp.sec, w.header.stamp.nanosec = 1, 2
                w.wrench.force.x = 1.5
            elif name == "Wrench":
                w = Wrench()
                w.force.x = 1.5
            else:
                w = Float64MultiArray(data=[1.5])
            return serialize_message(w)

        ros = _best(ros_build, a.n)
        print(f"{name:18s} {lff:14.2f} {ros:19.2f} {ros / lff:6.1f}")
    print(f"\nworst decode ratio rclpy / lff: {worst:.1f} (target >= 2)")
    return 0 if worst >= 2.0 else 1


if __name__ == "__main__":
    sys.exit(main())
