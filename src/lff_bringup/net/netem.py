"""User-space link emulator: a tap-to-tap Ethernet frame relay with delay, jitter and loss.

The kernel of this project's machines has no ``netem`` qdisc, so a real network hop with delay is made in
user space: this process, started inside a relay network namespace, creates two tap interfaces with
``/dev/net/tun`` (TUNSETIFF; a tap is created in the namespace of the process that opens it), optionally
moves each tap into the namespace of one host (the file descriptors stay valid across the move) and then
copies every frame read from one tap to the other after a per-direction delay. Both hosts see an ordinary
Ethernet link (ARP, IPv4, multicast, fragments all pass); the relay never touches the root namespace.

Stdlib only, no ROS. Per direction:

- ``delay`` (s): mean one-way delay added to every frame.
- ``jitter`` (s): the delay varies within ``delay +- jitter`` *without reordering*. Two models:
  ``smooth`` (default): the delay is a random piecewise-linear process, a new target drawn uniformly
  in ``[delay - jitter, delay + jitter]`` every ``jitter_period`` seconds and linearly interpolated; its
  slope is kept below 0.5 so ``send time + delay`` is strictly increasing: frames cannot overtake one
  another and each keeps the delay drawn for it. ``iid``: an independent uniform draw per frame,
  clamped to FIFO order (a frame waits for the one before it); at high frame rates that clamp pushes
  almost every frame to the upper bound (the netem "jitter without reordering" skew), so prefer smooth.
- ``loss`` (1): optional Bernoulli drop in the relay (the tests make loss with nftables instead, in the
  host namespaces; this is the fallback where nft is not installed).
- timed release with a slack (default 0.1 ms): frames due within it leave in one wake-up, so a frame
  may leave up to 0.1 ms early; the statistics report how early and how late frames really left.
- bounded queues: at most ``max_queue`` frames / ``max_queue_bytes`` bytes in flight per direction;
  more is tail-dropped and counted (as a router does).

Timed release: one heap of ``(release_time, seq, direction, frame)`` and a ``select`` loop on the two
tap fds plus a signal wake-up pipe, with the timeout set to the next release. SIGTERM/SIGINT stop the
loop; on exit the taps are closed (a non-persistent tap disappears with its last fd, wherever it was
moved) and the statistics are written as one JSON object (``--stats FILE``, and on stdout).

CLI (run as root inside the relay namespace)::

    ip netns exec R python -m lff_bringup.net.netem --tap-a lffA0 --tap-b lffB0 \
        --netns-a A --netns-b B --delay 0.015 --jitter 0.003 --ready-file /tmp/ready --stats /tmp/st.json

The ready file (and a ``READY`` line on stdout) appears once both taps exist and were moved.
"""

from __future__ import annotations

import argparse
import errno
import fcntl
import heapq
import json
import math
import os
import random
import resource
import select
import signal
import struct
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from typing import Any

__all__ = [
    "DelayProcess",
    "DirectionConfig",
    "DirectionStats",
    "FrameRelay",
    "TUNSETIFF",
    "main",
    "open_tap",
]

TUNSETIFF = 0x400454CA
IFF_TAP = 0x0002
IFF_NO_PI = 0x1000
IFNAMSIZ = 16
MAX_FRAME = 65536
MAX_DELAY_S = 5.0
_SLOPE_MAX = 0.5


def open_tap(name: str) -> int:
    """Create (or attach to) tap interface ``name`` in the caller's namespace; return a non-blocking fd."""
    if not name or len(name.encode()) >= IFNAMSIZ:
        raise ValueError(f"interface name must have 1..{IFNAMSIZ - 1} bytes: {name!r}")
    fd = os.open("/dev/net/tun", os.O_RDWR | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        ifr = struct.pack("16sH22x", name.encode(), IFF_TAP | IFF_NO_PI)
        fcntl.ioctl(fd, TUNSETIFF, ifr)
    except BaseException:
        os.close(fd)
        raise
    return fd


@dataclass(frozen=True)
class DirectionConfig:
    """Link properties of one direction."""

    delay_s: float = 0.0
    jitter_s: float = 0.0
    jitter_mode: str = "smooth"  # "smooth" | "iid"
    jitter_period_s: float = 0.05
    loss: float = 0.0
    max_queue: int = 20000
    max_queue_bytes: int = 64 * 1024 * 1024

    def __post_init__(self) -> None:
        for name in ("delay_s", "jitter_s", "jitter_period_s"):
            v = getattr(self, name)
            if not math.isfinite(v) or v < 0.0 or v > MAX_DELAY_S:
                raise ValueError(f"{name} must be in [0, {MAX_DELAY_S}], got {v!r}")
        if self.jitter_s > self.delay_s:
            raise ValueError(f"jitter_s ({self.jitter_s}) must not exceed delay_s ({self.delay_s})")
        if self.jitter_mode not in ("smooth", "iid"):
            raise ValueError(f"jitter_mode must be 'smooth' or 'iid', got {self.jitter_mode!r}")
        if self.jitter_mode == "smooth" and self.jitter_s > 0.0:
            if self.jitter_period_s <= 0.0 or 2.0 * self.jitter_s / self.jitter_period_s > _SLOPE_MAX:
                raise ValueError(
                    f"smooth jitter needs jitter_period_s >= {2.0 * self.jitter_s / _SLOPE_MAX:.4g} s "
                    f"(slope of the delay < {_SLOPE_MAX}, so frames cannot overtake each other)")
        if not (0.0 <= self.loss <= 1.0):
            raise ValueError(f"loss must be in [0, 1], got {self.loss!r}")
        if self.max_queue < 1 or self.max_queue_bytes < MAX_FRAME:
            raise ValueError("max_queue must be >= 1 and max_queue_bytes >= 65536")


class DelayProcess:
    """The delay a frame sent at time ``t`` gets (monotonic ``t``, seconds)."""

    def __init__(self, cfg: DirectionConfig, rng: random.Random, t0: float) -> None:
        self.cfg = cfg
        self.rng = rng
        self._t_knot = t0
        self._d_knot = self._draw()
        self._d_next = self._draw()
        self._last_release = -math.inf

    def _draw(self) -> float:
        c = self.cfg
        if c.jitter_s <= 0.0:
            return c.delay_s
        return c.delay_s + self.rng.uniform(-c.jitter_s, c.jitter_s)

    def release_time(self, t: float) -> float:
        c = self.cfg
        if c.jitter_s <= 0.0:
            rel = t + c.delay_s
        elif c.jitter_mode == "iid":
            rel = t + self._draw()
        else:
            period = c.jitter_period_s
            # Advance the knots (bounded: a long idle gap restarts the process at t).
            if t - self._t_knot > 100.0 * period:
                self._t_knot, self._d_knot, self._d_next = t, self._d_next, self._draw()
            while t >= self._t_knot + period:
                self._t_knot += period
                self._d_knot, self._d_next = self._d_next, self._draw()
            u = (t - self._t_knot) / period
            rel = t + self._d_knot + u * (self._d_next - self._d_knot)
        # FIFO: never before the previous frame of this direction (only binds in iid mode).
        if rel < self._last_release:
            rel = self._last_release
        self._last_release = rel
        return rel


@dataclass
class DirectionStats:
    frames_in: int = 0
    frames_out: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    dropped_loss: int = 0
    dropped_queue: int = 0
    dropped_write: int = 0
    queued: int = 0
    queued_bytes: int = 0
    max_queued: int = 0
    # applied delay (scheduled) and release lateness (actual write - scheduled), seconds
    delay_sum: float = 0.0
    delay_sq_sum: float = 0.0
    delay_min: float = math.inf
    delay_max: float = 0.0
    late_max: float = 0.0
    late_over_1ms: int = 0
    late_samples: list[float] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        n = self.frames_out
        mean = self.delay_sum / n if n else 0.0
        var = max(self.delay_sq_sum / n - mean * mean, 0.0) if n else 0.0
        lat = sorted(self.late_samples)
        p99 = lat[min(len(lat) - 1, int(0.99 * len(lat)))] if lat else 0.0
        return {
            "frames_in": self.frames_in, "frames_out": self.frames_out,
            "bytes_in": self.bytes_in, "bytes_out": self.bytes_out,
            "dropped_loss": self.dropped_loss, "dropped_queue": self.dropped_queue,
            "dropped_write": self.dropped_write, "queued_at_exit": self.queued,
            "max_queued": self.max_queued,
            "delay_mean_s": mean, "delay_std_s": math.sqrt(var),
            "delay_min_s": self.delay_min if n else 0.0, "delay_max_s": self.delay_max,
            "late_max_s": self.late_max, "late_p99_s": p99, "late_over_1ms": self.late_over_1ms,
            "early_max_s": max(0.0, -lat[0]) if lat else 0.0,
        }


_LATE_SAMPLES_MAX = 200_000


class FrameRelay:
    """Relay frames between two fds (taps) with a per-direction :class:`DirectionConfig`.

    Direction ``"ab"`` carries frames read from ``fd_a`` to ``fd_b``, ``"ba"`` the reverse.
    """

    def __init__(self, fd_a: int, fd_b: int, ab: DirectionConfig, ba: DirectionConfig, seed: int = 0,
                 clock=time.monotonic, slack_s: float = 1e-4) -> None:
        if not 0.0 <= slack_s <= 1e-3:
            raise ValueError(f"slack_s must be in [0, 1 ms], got {slack_s!r}")
        self.slack_s = slack_s
        self.fds = {"ab": (fd_a, fd_b), "ba": (fd_b, fd_a)}
        self.cfg = {"ab": ab, "ba": ba}
        self.clock = clock
        t0 = clock()
        self.delay = {"ab": DelayProcess(ab, random.Random(seed), t0),
                      "ba": DelayProcess(ba, random.Random(seed + 1), t0)}
        self.loss_rng = {"ab": random.Random(seed + 2), "ba": random.Random(seed + 3)}
        self.stats = {"ab": DirectionStats(), "ba": DirectionStats()}
        self._heap: list[tuple[float, int, str, bytes, float]] = []
        self._seq = 0
        self._stop = False
        self.t_start = t0

    def stop(self) -> None:
        self._stop = True

    # -- one frame in ---------------------------------------------------------------------------------
    def _ingest(self, direction: str, frame: bytes, now: float) -> None:
        st, cfg = self.stats[direction], self.cfg[direction]
        st.frames_in += 1
        st.bytes_in += len(frame)
        if cfg.loss > 0.0 and self.loss_rng[direction].random() < cfg.loss:
            st.dropped_loss += 1
            return
        if st.queued >= cfg.max_queue or st.queued_bytes + len(frame) > cfg.max_queue_bytes:
            st.dropped_queue += 1
            return
        rel = self.delay[direction].release_time(now)
        self._seq += 1
        heapq.heappush(self._heap, (rel, self._seq, direction, frame, now))
        st.queued += 1
        st.queued_bytes += len(frame)
        st.max_queued = max(st.max_queued, st.queued)

    def _release_due(self, now: float) -> None:
        """Write every frame due by ``now + slack`` (one wake-up serves a burst: DDS publishes a tick's
        samples within ~0.1 ms, so their release times cluster)."""
        heap = self._heap
        limit = now + self.slack_s
        fds = self.fds
        stats = self.stats
        write = os.write
        pop = heapq.heappop
        while heap and heap[0][0] <= limit:
            rel, _, direction, frame, t_in = pop(heap)
            st = stats[direction]
            n = len(frame)
            st.queued -= 1
            st.queued_bytes -= n
            try:
                write(fds[direction][1], frame)
            except OSError as e:  # tap down / queue full: the frame is lost, as on a wire
                if e.errno not in (errno.EAGAIN, errno.EIO, errno.ENOBUFS, errno.EINVAL, errno.EBADFD):
                    raise
                st.dropped_write += 1
                continue
            st.frames_out += 1
            st.bytes_out += n
            d = rel - t_in
            st.delay_sum += d
            st.delay_sq_sum += d * d
            if d < st.delay_min:
                st.delay_min = d
            if d > st.delay_max:
                st.delay_max = d
            late = now - rel  # negative: released early, by at most slack_s
            if late > st.late_max:
                st.late_max = late
            if late > 1e-3:
                st.late_over_1ms += 1
            if len(st.late_samples) < _LATE_SAMPLES_MAX:
                st.late_samples.append(late)

    def _drain(self, fd: int, direction: str, now: float, budget: int = 256) -> None:
        for _ in range(budget):  # bounded per wake-up so the other direction is served too
            try:
                frame = os.read(fd, MAX_FRAME)
            except BlockingIOError:
                return
            except OSError as e:
                if e.errno in (errno.EAGAIN, errno.EIO, errno.EBADFD):  # EIO: tap not up yet
                    return
                raise
            if not frame:
                return
            self._ingest(direction, frame, now)

    def run(self, duration_s: float | None = None, wake_fd: int | None = None) -> None:
        """Relay until :meth:`stop`, a byte on ``wake_fd`` or ``duration_s`` seconds have passed."""
        fd_a, fd_b = self.fds["ab"]
        rfds = [fd_a, fd_b] + ([wake_fd] if wake_fd is not None else [])
        t_end = self.clock() + duration_s if duration_s else math.inf
        while not self._stop:
            now = self.clock()
            if now >= t_end:
                break
            self._release_due(now)
            timeout = 0.5
            if self._heap:
                timeout = min(timeout, max(self._heap[0][0] - self.slack_s - now, 0.0))
            timeout = min(timeout, max(t_end - now, 0.0))
            try:
                ready, _, _ = select.select(rfds, [], [], timeout)
            except InterruptedError:
                continue
            now = self.clock()
            for fd in ready:
                if fd == fd_a:
                    self._drain(fd_a, "ab", now)
                elif fd == fd_b:
                    self._drain(fd_b, "ba", now)
                else:
                    try:
                        os.read(wake_fd, 4096)
                    except BlockingIOError:
                        pass
                    self._stop = True

    def report(self) -> dict[str, Any]:
        return {
            "runtime_s": self.clock() - self.t_start,
            "config": {d: asdict(c) for d, c in self.cfg.items()},
            "ab": self.stats["ab"].as_dict(),
            "ba": self.stats["ba"].as_dict(),
        }


def _move(ifname: str, netns: str) -> None:
    subprocess.run(["ip", "link", "set", "dev", ifname, "netns", netns], check=True, timeout=10)


def _parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m lff_bringup.net.netem", description=__doc__.split("\n\n")[0])
    p.add_argument("--tap-a", required=True, help="name of the first tap (side A)")
    p.add_argument("--tap-b", required=True, help="name of the second tap (side B)")
    p.add_argument("--netns-a", help="move tap A into this namespace after creating it")
    p.add_argument("--netns-b", help="move tap B into this namespace after creating it")
    p.add_argument("--delay", type=float, default=0.0, help="one-way delay, both directions [s]")
    p.add_argument("--jitter", type=float, default=0.0, help="delay varies within +-jitter [s]")
    p.add_argument("--jitter-mode", choices=("smooth", "iid"), default="smooth")
    p.add_argument("--jitter-period", type=float, default=0.05,
                   help="smooth mode: a new delay target every ... [s]")
    p.add_argument("--loss", type=float, default=0.0, help="drop probability in the relay, both ways [1]")
    p.add_argument("--delay-ba", type=float, help="B->A delay if different [s]")
    p.add_argument("--jitter-ba", type=float, help="B->A jitter if different [s]")
    p.add_argument("--loss-ba", type=float, help="B->A loss if different [1]")
    p.add_argument("--max-queue", type=int, default=20000, help="frames in flight per direction (tail drop)")
    p.add_argument("--slack", type=float, default=1e-4,
                   help="release frames due within this many seconds in one wake-up (0..0.001; a frame may "
                        "leave up to this much early; fewer wake-ups at kHz frame rates)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=0.0, help="stop after ... s (0: until SIGTERM)")
    p.add_argument("--rt-priority", type=int, default=0,
                   help="run the relay SCHED_FIFO at this priority (1..99; 0: normal). A real link does not "
                        "slow down when the hosts' CPUs are busy; on a loaded machine this keeps the emulated "
                        "delay close to the configured one. Falls back to normal scheduling if not permitted.")
    p.add_argument("--ready-file", help="write this file once the taps exist (and were moved)")
    p.add_argument("--stats", help="write the statistics JSON here at exit")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    a = _parse(argv)
    common = dict(jitter_mode=a.jitter_mode, jitter_period_s=a.jitter_period, max_queue=a.max_queue)
    try:
        ab = DirectionConfig(delay_s=a.delay, jitter_s=a.jitter, loss=a.loss, **common)
        ba = DirectionConfig(
            delay_s=a.delay if a.delay_ba is None else a.delay_ba,
            jitter_s=a.jitter if a.jitter_ba is None else a.jitter_ba,
            loss=a.loss if a.loss_ba is None else a.loss_ba, **common)
    except ValueError as e:
        print(f"netem: {e}", file=sys.stderr)
        return 2

    rpipe, wpipe = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
    signal.set_wakeup_fd(wpipe)
    stopped = {"sig": None}

    def _on_signal(signum, _frame):
        stopped["sig"] = signum

    for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(s, _on_signal)

    rt = "off"
    if a.rt_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(a.rt_priority, 99)))
            rt = f"SCHED_FIFO {a.rt_priority}"
        except (OSError, AttributeError) as e:
            rt = f"unavailable ({e})"

    fds: list[int] = []
    try:
        fds.append(open_tap(a.tap_a))
        fds.append(open_tap(a.tap_b))
        if a.netns_a:
            _move(a.tap_a, a.netns_a)
        if a.netns_b:
            _move(a.tap_b, a.netns_b)
        relay = FrameRelay(fds[0], fds[1], ab, ba, seed=a.seed, slack_s=a.slack)
        if a.ready_file:
            tmp = a.ready_file + ".tmp"
            with open(tmp, "w") as f:
                f.write(json.dumps({"pid": os.getpid(), "tap_a": a.tap_a, "tap_b": a.tap_b}) + "\n")
            os.replace(tmp, a.ready_file)
        print("READY", flush=True)
        if stopped["sig"] is None:
            relay.run(duration_s=a.duration or None, wake_fd=rpipe)
        rep = relay.report()
        rep["signal"] = stopped["sig"]
        ru = resource.getrusage(resource.RUSAGE_SELF)
        rep["cpu_s"] = ru.ru_utime + ru.ru_stime
        rep["cpu_user_s"], rep["cpu_sys_s"] = ru.ru_utime, ru.ru_stime
        rep["cpu_fraction"] = rep["cpu_s"] / max(rep["runtime_s"], 1e-9)
        rep["realtime"] = rt
        text = json.dumps(rep, indent=1, default=str)
        if a.stats:
            tmp = a.stats + ".tmp"
            with open(tmp, "w") as f:
                f.write(text + "\n")
            os.replace(tmp, a.stats)
        print(text, flush=True)
        return 0
    except (OSError, subprocess.SubprocessError) as e:
        print(f"netem: {e}", file=sys.stderr)
        return 1
    finally:
        for fd in fds:
            os.close(fd)
        signal.set_wakeup_fd(-1)
        os.close(rpipe)
        os.close(wpipe)


if __name__ == "__main__":
    sys.exit(main())
