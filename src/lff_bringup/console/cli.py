"""``lff-console [--port 8080] [--host 127.0.0.1] [--token T] [--bag BAG] [--foxglove PORT] [--ros-args ...]``:
the live console in the browser, and for Foxglove users the same over the Foxglove WebSocket protocol
(docs/console.md)."""

from __future__ import annotations

import argparse
import asyncio
import os
import secrets
import signal
import sys
from collections.abc import Sequence

__all__ = ["build_parser", "main"]

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lff-console",
        description="Live console in the browser: plots of every sample of the running teleoperation, the "
                    "nodes' parameters, e-stop / reset / start (a software stop, not a safety-rated one). "
                    "With --bag, a recorded bag replayed into the same panels.",
        epilog="ROS arguments go after --ros-args (remappings of the topics it reads, e.g. -r /lff/master/state:=...). "
               "docs/console.md")
    p.add_argument("--port", type=int, default=8080, help="TCP port (default 8080; 0 = any free port)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1, this machine only; 0.0.0.0 lets anyone on the "
                        "network stop and retune the robot)")
    p.add_argument("--token", default=None,
                   help="require ?token=T in the URL (page and WebSocket); 'auto' makes a random one")
    p.add_argument("--bag", default=None, help="replay this bag (directory or .mcap) instead of the live graph")
    p.add_argument("--batch-hz", type=float, default=30.0, help="batches per second sent to the browser (default 30)")
    p.add_argument("--queue", type=int, default=60,
                   help="batches queued per browser before the oldest is dropped (default 60: 2 s at 30 Hz)")
    p.add_argument("--timeout", type=float, default=3.0, help="bound of each parameter / service call [s]")
    p.add_argument("--foxglove", type=int, default=None, metavar="PORT",
                   help="also serve the live data, parameters and services over the Foxglove WebSocket protocol "
                        "on PORT (ws://HOST:PORT, 0 = any free port; live mode only: Foxglove opens a bag's "
                        ".mcap itself)")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: the environment's)")
    p.add_argument("--tap", default=None, metavar="PATH",
                   help="read the state topics from this bag tap (shared memory) instead of DDS: what "
                        "'lff-bringup --console' passes, so the console puts no DDS reader on the 1 kHz topics")
    return p


def main(args: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if args is None else args)
    ros_args: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i + 1:]
        if "--" in ros_args:  # `--ros-args ... --` ends the ROS arguments
            j = ros_args.index("--")
            argv += ros_args[j + 1:]
            ros_args = ros_args[:j]
    parser = build_parser()
    a = parser.parse_args(argv)
    if not 0 <= a.port <= 65535:
        parser.error(f"--port {a.port}: must be 0 .. 65535")
    if not 1.0 <= a.batch_hz <= 200.0:
        parser.error("--batch-hz must be within 1 .. 200")
    if a.queue < 1:
        parser.error("--queue must be >= 1")
    if a.foxglove is not None and not 0 <= a.foxglove <= 65535:
        parser.error(f"--foxglove {a.foxglove}: must be 0 .. 65535")
    if a.foxglove is not None and a.bag:
        parser.error("--foxglove serves the live graph only; open the bag's .mcap file in Foxglove itself")
    token = secrets.token_urlsafe(12) if a.token == "auto" else a.token
    if a.host not in LOCAL_HOSTS:
        print(f"lff-console: WARNING: listening on {a.host}: anyone who can reach this address can stop and "
              f"retune the robot{'' if token else ' (no --token set)'}", file=sys.stderr, flush=True)

    from .server import ConsoleServer, ConsoleSetupError

    if a.bag:
        from .replay import ReplayError, ReplaySource

        try:
            source = ReplaySource(a.bag)
        except ReplayError as exc:
            print(f"lff-console: {exc}", file=sys.stderr)
            return 2
    else:
        from .server import LiveSource

        if a.tap is not None and not os.path.exists(a.tap):
            print(f"lff-console: --tap {a.tap}: no such file", file=sys.stderr)
            return 2
        source = LiveSource(ros_args, domain_id=a.domain_id, timeout=a.timeout, tap=a.tap)
    try:
        server = ConsoleServer(source, host=a.host, port=a.port, token=token, batch_hz=a.batch_hz, queue_len=a.queue)
    except ConsoleSetupError as exc:
        print(f"lff-console: {exc}", file=sys.stderr)
        return 2
    bridge = None
    if a.foxglove is not None:
        from .foxglove_bridge import FoxgloveBridge, FoxgloveBridgeError, lff_schemas
        from .ros_io import TOPIC_TYPES

        try:
            bridge = FoxgloveBridge(source, lff_schemas(TOPIC_TYPES), host=a.host, port=a.foxglove, timeout=a.timeout + 2.0)
            bridge.start()
        except FoxgloveBridgeError as exc:
            print(f"lff-console: {exc}", file=sys.stderr)
            return 2
        if token:
            print("lff-console: WARNING: --token does not guard the Foxglove port (the protocol has no token)",
                  file=sys.stderr, flush=True)
        print(f"lff-console: Foxglove WebSocket on {bridge.url}", flush=True)

    async def serve() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for signum in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(signum, stop.set)

        def ready(url: str) -> None:
            what = f"bag {a.bag}" if a.bag else f"ROS_DOMAIN_ID {a.domain_id if a.domain_id is not None else os.environ.get('ROS_DOMAIN_ID', '0')}"
            if a.tap:
                what += f", state topics from the tap {a.tap}"
            print(f"lff-console: {url}  ({what}; Ctrl-C stops)", flush=True)

        await server.run(ready, stop)

    try:
        asyncio.run(serve())
    except OSError as exc:
        print(f"lff-console: cannot listen on {a.host}:{a.port}: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # the ROS side could not start (no rclpy, no lff_interfaces, bad --ros-args)
        print(f"lff-console: {exc}", file=sys.stderr)
        return 1
    finally:
        if bridge is not None:
            bridge.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
