"""``lff-bag``: record, recover and inspect rosbag2 (Jazzy, MCAP) bags without rosbag2.

  lff-bag record -o DIR --all-lff                 every topic under /lff + /parameter_events + /rosout
  lff-bag record -o DIR /lff/master/state /x ...  these topics (types from the graph)
  lff-bag recover DIR                             after a crash / kill -9: rewrite an indexed MCAP + metadata
  lff-bag info DIR [--json] [--check]             like ``ros2 bag info``; --check lists what Jazzy would reject

``record`` runs the ``lff_recorder`` node (:mod:`lff_bringup.bag.recorder_node`) until Ctrl-C/SIGTERM, which
finalise the bag. Arguments after ``--ros-args`` go to rclpy (remaps, ``-p`` parameters, ``--enclave``).
Exit codes: 0 ok, 1 runtime failure, 2 usage / bad bag.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

from lff_bringup.bag import BagError, bag_info, check_bag, format_info, recover

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lff-bag", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    rec = sub.add_parser("record", help="record topics into a new bag (until Ctrl-C / SIGTERM)")
    rec.add_argument("topics", nargs="*", help="topics to record (types are taken from the graph)")
    rec.add_argument("-o", "--output", default="", help="bag directory to create (default lff_bag_<date-time>)")
    rec.add_argument("-a", "--all-lff", action="store_true",
                     help="record every topic under /lff plus /parameter_events and /rosout")
    rec.add_argument("-x", "--exclude", default="", help="regex of topics not to record")
    rec.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd",
                     help="MCAP chunk compression (default zstd)")
    rec.add_argument("--flush-period", type=float, default=0.5,
                     help="close a chunk and flush at least this often [s] (default 0.5; bounds what kill -9 loses)")
    rec.add_argument("--no-parameters", action="store_true",
                     help="do not record the nodes' parameters on /lff/recorder/parameters")
    rec.add_argument("--node-name", default="lff_recorder", help="recorder node name (default lff_recorder)")

    rcv = sub.add_parser("recover", help="turn what a crashed recorder left into a valid, indexed bag")
    rcv.add_argument("bag", help="bag directory")
    rcv.add_argument("--no-backup", action="store_true", help="delete the damaged file instead of keeping <file>.orig")
    rcv.add_argument("--force", action="store_true", help="rewrite even an MCAP that looks valid")

    inf = sub.add_parser("info", help="summary of a bag (counts per topic, duration)")
    inf.add_argument("bag", help="bag directory (or .mcap file)")
    inf.add_argument("--json", action="store_true", help="machine-readable output")
    inf.add_argument("--check", action="store_true",
                     help="also check metadata.yaml v9 keys, MCAP summary/indexes/statistics; exit 2 on problems")
    return parser


def _split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    argv = list(argv)
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        return argv[:i], argv[i:]
    return argv, []


def _record(ns: argparse.Namespace, ros_args: list[str]) -> int:
    if not ns.topics and not ns.all_lff:
        print("lff-bag record: give topics or --all-lff", file=sys.stderr)
        return 2
    from rclpy.parameter import Parameter

    from lff_bringup.bag.recorder_node import RecorderNode, run

    overrides = [
        Parameter("exclude", value=ns.exclude),
        Parameter("compression", value=ns.compression),
        Parameter("flush_period_s", value=float(ns.flush_period)),
        Parameter("record_parameters", value=not ns.no_parameters),
    ]

    def factory() -> RecorderNode:
        return RecorderNode(ns.node_name, bag=ns.output, topics=list(ns.topics), all_lff=bool(ns.all_lff),
                            parameter_overrides=overrides)

    return run(factory, ["lff-bag", *ros_args])


def main(argv: Sequence[str] | None = None) -> None:
    own, ros_args = _split_ros_args(sys.argv[1:] if argv is None else argv)
    ns = build_parser().parse_args(own)
    try:
        if ns.command == "record":
            raise SystemExit(_record(ns, ros_args))
        if ns.command == "recover":
            report = recover(ns.bag, backup=not ns.no_backup, force=ns.force)
            print(report.summary())
            raise SystemExit(0)
        if ns.command == "info":
            info = bag_info(ns.bag)
            problems = check_bag(ns.bag) if ns.check else []
            if ns.json:
                info["problems"] = problems
                print(json.dumps(info, indent=2, default=str))
            else:
                print(format_info(info))
                if ns.check:
                    print("Check:             " + ("ok (Jazzy v9 metadata, indexed MCAP with statistics)" if not problems
                                                  else f"{len(problems)} problem(s)"))
                    for p in problems:
                        print(f"  - {p}")
            raise SystemExit(2 if problems else 0)
    except BagError as exc:
        print(f"lff-bag {ns.command}: {exc}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
