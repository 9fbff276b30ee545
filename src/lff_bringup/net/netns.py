"""Network namespaces as test hosts: namespaces, veth and tap-relay links, nftables loss and counters.

Stdlib only, no ROS; needs root and iproute2 (``ip``), and ``nft`` (Debian package ``nftables``) for loss
and packet counters. Everything is made *inside* namespaces this module creates:

- namespace names are unique per run: ``lff<pid>x<rand>_<suffix>`` (the pid lets :func:`sweep_stale`
  delete leftovers of dead runs, never those of a live process);
- veth pairs are created with ``ip -n A link add ... peer ... netns B``, so they never exist in the root
  namespace; taps are created by the relay (:mod:`lff_bringup.net.netem`) in its own namespace and moved;
- addresses come from a private test range (``10.213.<link>.0/24``) and are only set on those links;
- the root namespace's interfaces, routes and firewall are never touched.

:class:`Topology` is a context manager that deletes everything it made (processes first, by process
group, then namespaces; a veth or tap dies with its namespace / its relay) even when the body raised.

A small UDP probe (``python -m lff_bringup.net.netns probe-server|probe-client``) measures one-way delay
in both directions, jitter, loss and reordering across a link (all namespaces share CLOCK_MONOTONIC).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import re
import select
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "NetnsError",
    "Link",
    "Topology",
    "ManagedProcess",
    "missing_requirements",
    "sweep_stale",
    "TEST_NET",
    "summarize",
]

TEST_NET = "10.213"  # 10.213.<link>.0/24, only inside our own namespaces
_NAME_RE = re.compile(r"^lff(\d+)x[0-9a-z]{3}_[0-9a-z]+$")
NFT_TABLE = "lff_link"


class NetnsError(RuntimeError):
    """A namespace / link / nft command failed."""


def run(argv: Sequence[str], netns: str | None = None, check: bool = True, timeout: float = 15.0,
        input: str | None = None) -> subprocess.CompletedProcess:
    """Run ``argv`` (inside ``netns`` if given); raise :class:`NetnsError` with stderr on failure."""
    full = (["ip", "netns", "exec", netns] if netns else []) + list(argv)
    try:
        cp = subprocess.run(full, capture_output=True, text=True, timeout=timeout, input=input)
    except subprocess.TimeoutExpired as e:
        raise NetnsError(f"timed out after {timeout} s: {' '.join(full)}") from e
    if check and cp.returncode != 0:
        raise NetnsError(f"{' '.join(full)} -> exit {cp.returncode}: {cp.stderr.strip()}")
    return cp


def missing_requirements(need_nft: bool = True) -> list[str]:
    """What is missing to build topologies here (empty list: all good)."""
    miss = []
    if os.geteuid() != 0:
        miss.append("root (euid 0)")
    if shutil.which("ip") is None:
        miss.append("ip (apt package iproute2)")
    if need_nft and shutil.which("nft") is None:
        miss.append("nft (apt package nftables)")
    if not os.path.exists("/dev/net/tun"):
        miss.append("/dev/net/tun")
    return miss


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def list_netns() -> list[str]:
    cp = run(["ip", "netns", "list"], check=False)
    return [line.split()[0] for line in cp.stdout.splitlines() if line.strip()]


def sweep_stale() -> list[str]:
    """Delete namespaces of this module whose creating process is dead; return their names."""
    gone = []
    for name in list_netns():
        m = _NAME_RE.match(name)
        if m and not _pid_alive(int(m.group(1))):
            _kill_netns_pids(name)
            if run(["ip", "netns", "delete", name], check=False).returncode == 0:
                gone.append(name)
    return gone


def _kill_netns_pids(name: str) -> None:
    cp = run(["ip", "netns", "pids", name], check=False)
    for tok in cp.stdout.split():
        try:
            os.kill(int(tok), signal.SIGKILL)
        except (ValueError, ProcessLookupError, PermissionError):
            pass


@dataclass
class Link:
    """One point-to-point link between two namespaces."""

    kind: str  # "veth" | "relay"
    ns_a: str
    ns_b: str
    if_a: str
    if_b: str
    addr_a: str
    addr_b: str
    prefix_len: int = 24
    relay: "ManagedProcess | None" = None
    relay_stats_path: str | None = None

    def relay_stats(self) -> dict[str, Any] | None:
        if self.relay_stats_path and os.path.exists(self.relay_stats_path):
            return json.loads(Path(self.relay_stats_path).read_text())
        return None


@dataclass
class ManagedProcess:
    """A process started in its own session (process group) inside a namespace."""

    name: str
    popen: subprocess.Popen
    log_path: str | None = None

    @property
    def pid(self) -> int:
        return self.popen.pid

    def poll(self) -> int | None:
        return self.popen.poll()

    def wait(self, timeout: float) -> int | None:
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, sig: int = signal.SIGTERM, grace_s: float = 10.0) -> int:
        """Signal the whole process group, wait ``grace_s``, then SIGKILL it. Returns the exit code."""
        if self.popen.poll() is None:
            _killpg(self.popen.pid, sig)
            if self.wait(grace_s) is None:
                _killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait(timeout=10)
        # children that outlived the leader in the same group
        _killpg(self.popen.pid, signal.SIGKILL)
        return self.popen.returncode

    def log(self) -> str:
        if self.log_path and os.path.exists(self.log_path):
            return Path(self.log_path).read_text(errors="replace")
        return ""


def _killpg(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


class Topology:
    """Namespaces, links and processes of one test run; everything is deleted on :meth:`close`.

    ``with Topology() as topo: a = topo.add_ns("a"); ...``
    """

    def __init__(self, workdir: str | os.PathLike | None = None) -> None:
        rnd = "".join(random.choice("abcdefghijklmnopqrstuvwxyz0123456789") for _ in range(3))
        self.prefix = f"lff{os.getpid()}x{rnd}"
        self.namespaces: list[str] = []
        self.links: list[Link] = []
        self.processes: list[ManagedProcess] = []
        self._own_workdir = workdir is None
        self.workdir = Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix=f"{self.prefix}_"))
        self.workdir.mkdir(parents=True, exist_ok=True)
        self._closed = False

    # -- context manager ------------------------------------------------------------------------------
    def __enter__(self) -> "Topology":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop every process (by process group), then delete every namespace; never raises."""
        if self._closed:
            return
        self._closed = True
        for p in reversed(self.processes):
            try:
                p.stop(grace_s=5.0)
            except Exception:  # noqa: BLE001 - cleanup goes on
                pass
        for ns in reversed(self.namespaces):
            try:
                _kill_netns_pids(ns)
                run(["ip", "netns", "delete", ns], check=False)
            except Exception:  # noqa: BLE001
                pass
        if self._own_workdir:
            shutil.rmtree(self.workdir, ignore_errors=True)

    # -- namespaces -----------------------------------------------------------------------------------
    def add_ns(self, suffix: str) -> str:
        if not re.fullmatch(r"[0-9a-z]+", suffix):
            raise ValueError(f"namespace suffix must be [0-9a-z]+: {suffix!r}")
        name = f"{self.prefix}_{suffix}"
        run(["ip", "netns", "add", name])
        self.namespaces.append(name)
        run(["ip", "-n", name, "link", "set", "lo", "up"])
        return name

    def _next_subnet(self) -> int:
        return len(self.links) + 1

    def _addr(self, ns: str, ifname: str, addr: str, plen: int, mtu: int | None = None) -> None:
        run(["ip", "-n", ns, "addr", "add", f"{addr}/{plen}", "dev", ifname])
        if mtu:
            run(["ip", "-n", ns, "link", "set", "dev", ifname, "mtu", str(mtu)])
        run(["ip", "-n", ns, "link", "set", "dev", ifname, "up"])

    def veth(self, ns_a: str, ns_b: str, if_a: str = "lffv0", if_b: str = "lffv1", wait: bool = True) -> Link:
        """A veth pair ``ns_a:if_a <-> ns_b:if_b`` with addresses 10.213.<n>.1 / .2."""
        n = self._next_subnet()
        run(["ip", "-n", ns_a, "link", "add", if_a, "type", "veth", "peer", "name", if_b, "netns", ns_b])
        link = Link("veth", ns_a, ns_b, if_a, if_b, f"{TEST_NET}.{n}.1", f"{TEST_NET}.{n}.2")
        self._addr(ns_a, if_a, link.addr_a, 24)
        self._addr(ns_b, if_b, link.addr_b, 24)
        self.links.append(link)
        if wait:
            self.wait_link(link)
        return link

    def relay_link(self, ns_a: str, ns_b: str, *, delay_s: float, jitter_s: float = 0.0,
                   loss: float = 0.0, jitter_mode: str = "smooth", jitter_period_s: float = 0.05,
                   seed: int = 0, if_a: str = "lfft0", if_b: str = "lfft1",
                   relay_ns: str | None = None, ready_timeout_s: float = 15.0,
                   rt_priority: int = 10, nice: int = 0, wait: bool = True) -> Link:
        """A tap-to-tap link through the user-space relay (:mod:`lff_bringup.net.netem`) in ``relay_ns``
        (created if None); delay/jitter/loss apply to each direction. ``rt_priority``: the relay's
        SCHED_FIFO priority (0: normal scheduling at ``nice``)."""
        n = self._next_subnet()
        if relay_ns is None:
            relay_ns = self.add_ns(f"r{n}")
        ready = self.workdir / f"relay{n}.ready"
        stats = self.workdir / f"relay{n}.json"
        argv = [sys.executable, "-m", "lff_bringup.net.netem", "--tap-a", if_a, "--tap-b", if_b,
                "--netns-a", ns_a, "--netns-b", ns_b, "--delay", repr(delay_s), "--jitter", repr(jitter_s),
                "--jitter-mode", jitter_mode, "--jitter-period", repr(jitter_period_s),
                "--loss", repr(loss), "--seed", str(seed), "--rt-priority", str(rt_priority),
                "--ready-file", str(ready), "--stats", str(stats)]
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(
            [str(Path(__file__).resolve().parents[2])] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        proc = self.spawn(relay_ns, argv, name=f"relay{n}", env=env, nice=nice)
        deadline = time.monotonic() + ready_timeout_s
        while not ready.exists():
            if proc.poll() is not None:
                raise NetnsError(f"relay exited with {proc.poll()}: {proc.log()[-2000:]}")
            if time.monotonic() > deadline:
                raise NetnsError(f"relay not ready after {ready_timeout_s} s: {proc.log()[-2000:]}")
            time.sleep(0.02)
        link = Link("relay", ns_a, ns_b, if_a, if_b, f"{TEST_NET}.{n}.1", f"{TEST_NET}.{n}.2",
                    relay=proc, relay_stats_path=str(stats))
        for ns, ifname in ((ns_a, if_a), (ns_b, if_b)):
            run(["ip", "-n", ns, "link", "set", "dev", ifname, "txqueuelen", "10000"])
        self._addr(ns_a, if_a, link.addr_a, 24)
        self._addr(ns_b, if_b, link.addr_b, 24)
        self.links.append(link)
        if wait:
            self.wait_link(link)
        return link

    def wait_link(self, link: Link, timeout_s: float = 10.0) -> float:
        """Wait (bounded) until UDP passes both ways across ``link``; return the seconds it took.

        Starting DDS participants within milliseconds of ``ip link set up`` made their discovery fail
        in about half of the runs here (SPDP announcements were seen arriving, but never answered,
        for 12 s); once a UDP round trip had crossed the link (neighbours resolved both ways, link
        settled) it never failed. So every link is probed before it is handed out."""
        t0 = time.monotonic()
        while True:
            left = timeout_s - (time.monotonic() - t0)
            if left <= 0:
                raise NetnsError(f"no UDP round trip across {link.ns_a}:{link.if_a} <-> {link.ns_b}:{link.if_b} "
                                 f"within {timeout_s} s")
            res = measure_link(self, link, count=10, interval_s=0.02, port=47998, settle_s=0.1,
                               linger_s=min(0.5, max(left, 0.05)))
            if res["received"] >= 3:
                return time.monotonic() - t0

    def stop_relay(self, link: Link) -> dict[str, Any] | None:
        """Stop a relay link's process (SIGTERM) and return its statistics."""
        if link.relay is not None:
            link.relay.stop(signal.SIGTERM, grace_s=10.0)
        return link.relay_stats()

    # -- nftables: counters and loss on one interface of one namespace --------------------------------
    def nft_link(self, ns: str, ifname: str, loss: float = 0.0) -> None:
        """Count UDP datagrams leaving / entering ``ifname`` in ``ns`` and drop *incoming* packets
        (any IP protocol, after defragmentation: whole datagrams) with probability ``loss``
        (``numgen random``). Loss is made on the receiving side on purpose: a drop in the sender's
        output hook makes ``sendto()`` fail with EPERM, which a real lossy link never does."""
        if not 0.0 <= loss < 1.0:
            raise ValueError(f"loss must be in [0, 1): {loss}")
        thr = int(round(loss * 1_000_000))
        drop = (f'iifname "{ifname}" numgen random mod 1000000 < {thr} counter drop comment "loss_drop"'
                if thr > 0 else "")
        script = f"""
table inet {NFT_TABLE} {{
  chain out {{
    type filter hook output priority 0; policy accept;
    oifname "{ifname}" meta l4proto udp counter comment "udp_out"
  }}
  chain inp {{
    type filter hook input priority 0; policy accept;
    iifname "{ifname}" meta l4proto udp counter comment "udp_in_offered"
    {drop}
    iifname "{ifname}" meta l4proto udp counter comment "udp_in"
  }}
}}
"""
        run(["nft", "-f", "-"], netns=ns, input=script)

    def nft_counters(self, ns: str) -> dict[str, int]:
        """Packet counters of :meth:`nft_link`'s rules in ``ns``, by comment."""
        cp = run(["nft", "-j", "list", "table", "inet", NFT_TABLE], netns=ns)
        out: dict[str, int] = {}
        for item in json.loads(cp.stdout).get("nftables", []):
            rule = item.get("rule")
            if not rule or "comment" not in rule:
                continue
            for ex in rule.get("expr", []):
                if "counter" in ex:
                    out[rule["comment"]] = int(ex["counter"]["packets"])
        return out

    def link_counters(self, ns: str, ifname: str) -> dict[str, int]:
        """Kernel interface counters (rx/tx packets, bytes, drops) of ``ifname`` in ``ns``."""
        base = f"/sys/class/net/{ifname}/statistics/"
        names = ("rx_packets", "tx_packets", "rx_bytes", "tx_bytes", "rx_dropped", "tx_dropped")
        cp = run(["cat"] + [base + n for n in names], netns=ns)
        return dict(zip(names, (int(x) for x in cp.stdout.split())))

    # -- processes ------------------------------------------------------------------------------------
    def host_shm(self, ns: str) -> Path:
        """The directory that is ``/dev/shm`` for processes of ``ns`` started by :meth:`spawn`."""
        d = self.workdir / f"shm_{ns.rsplit('_', 1)[-1]}"
        d.mkdir(mode=0o1777, exist_ok=True)
        return d

    def spawn(self, ns: str, argv: Sequence[str], *, name: str, env: Mapping[str, str] | None = None,
              cwd: str | os.PathLike | None = None, private_shm: bool = True,
              nice: int = 0, rt_priority: int = 0) -> ManagedProcess:
        """Start ``argv`` inside ``ns`` in a new session; stdout+stderr go to ``<workdir>/<name>.log``.

        ``private_shm``: give the namespace its own ``/dev/shm`` (a directory of the workdir, the same
        for every process of that namespace, bind-mounted in the private mount namespace that
        ``ip netns exec`` makes). Without it, namespaces on one machine share ``/dev/shm``: UDP ports are
        per namespace but Fast DDS's shared-memory ports (``/dev/shm/fastrtps_port<N>``) are not, so
        participants of two "hosts" could meet in files no two real hosts share.

        ``nice``: run at this nice level (negative needs root): emulated hosts that share this machine's
        CPUs with unrelated load can be given priority, as if they had CPUs of their own.
        ``rt_priority``: run SCHED_FIFO at this priority (``chrt -f``; 0: normal scheduling).
        """
        log_path = str(self.workdir / f"{name}.log")
        cmd = ["ip", "netns", "exec", ns]
        if rt_priority:
            cmd += ["chrt", "-f", str(int(rt_priority))]
        elif nice:
            cmd += ["nice", "-n", str(int(nice))]
        if private_shm:
            cmd += ["sh", "-c", 'mount --bind "$0" /dev/shm && exec "$@"', str(self.host_shm(ns))]
        cmd += list(argv)
        logf = open(log_path, "wb")
        try:
            popen = subprocess.Popen(cmd, stdout=logf, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=dict(env) if env is not None else None,
                                     cwd=cwd, start_new_session=True)
        finally:
            logf.close()
        proc = ManagedProcess(name, popen, log_path)
        self.processes.append(proc)
        return proc


# -- UDP probe: one-way delay both ways, jitter, loss, reordering ---------------------------------------
_PROBE = struct.Struct("!Idd")  # seq, t_send (client), t_recv (server), CLOCK_MONOTONIC seconds
_PROBE_PAD = 64


def summarize(values: Sequence[float]) -> dict[str, float]:
    if not values:
        return {"n": 0}
    v = sorted(values)
    n = len(v)
    mean = sum(v) / n
    std = math.sqrt(sum((x - mean) ** 2 for x in v) / n)
    q = lambda p: v[min(n - 1, int(p * n))]  # noqa: E731
    return {"n": n, "mean": mean, "std": std, "min": v[0], "p50": q(0.5), "p99": q(0.99), "max": v[-1]}


def probe_server(bind: str, port: int, duration_s: float) -> int:
    """Echo probe packets (stamping the receive time) until ``duration_s`` has passed."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((bind, port))
    t_end = time.monotonic() + duration_s
    n = 0
    while (left := t_end - time.monotonic()) > 0:
        r, _, _ = select.select([s], [], [], min(left, 0.5))
        if not r:
            continue
        data, peer = s.recvfrom(2048)
        t_recv = time.monotonic()
        if len(data) < _PROBE.size:
            continue
        seq, t_send, _ = _PROBE.unpack_from(data)
        s.sendto(_PROBE.pack(seq, t_send, t_recv) + data[_PROBE.size:], peer)
        n += 1
    s.close()
    print(json.dumps({"echoed": n}))
    return 0


def probe_client(server: str, port: int, count: int, interval_s: float, linger_s: float = 1.0) -> dict:
    """Send ``count`` probes every ``interval_s``; return one-way delay stats (fwd/back), loss, reorder."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setblocking(False)
    fwd: list[float] = []
    back: list[float] = []
    rtt: list[float] = []
    got: set[int] = set()
    last_seq = -1
    reordered = 0
    pad = b"\0" * _PROBE_PAD
    t0 = time.monotonic()
    sent = 0
    t_end = t0 + count * interval_s + linger_s
    while True:
        now = time.monotonic()
        if sent < count and now >= t0 + sent * interval_s:
            s.sendto(_PROBE.pack(sent, now, 0.0) + pad, (server, port))
            sent += 1
            continue
        if now >= t_end:
            break
        nxt = t0 + sent * interval_s if sent < count else t_end
        r, _, _ = select.select([s], [], [], max(0.0, min(nxt, t_end) - now))
        while r:
            try:
                data = s.recv(2048)
            except BlockingIOError:
                break
            t_back = time.monotonic()
            seq, t_send, t_recv = _PROBE.unpack_from(data)
            if seq in got:
                continue
            got.add(seq)
            if seq < last_seq:
                reordered += 1
            last_seq = max(last_seq, seq)
            fwd.append(t_recv - t_send)
            back.append(t_back - t_recv)
            rtt.append(t_back - t_send)
    s.close()
    return {"sent": sent, "received": len(got), "rt_loss": 1.0 - len(got) / sent if sent else 0.0,
            "reordered": reordered, "fwd_s": summarize(fwd), "back_s": summarize(back), "rtt_s": summarize(rtt)}


def measure_link(topo: Topology, link: Link, count: int = 1000, interval_s: float = 0.002,
                 port: int = 47999, settle_s: float = 0.3, linger_s: float = 1.0) -> dict:
    """Run the probe across ``link`` (client in ns_a, server in ns_b); return the client's stats."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(Path(__file__).resolve().parents[2])] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    dur = count * interval_s + 5.0
    srv = topo.spawn(link.ns_b, [sys.executable, "-m", "lff_bringup.net.netns", "probe-server", "--bind",
                                 link.addr_b, "--port", str(port), "--duration", repr(dur)],
                     name=f"probe_srv_{port}", env=env)
    time.sleep(settle_s)  # the server binds its socket (a lost first probe only counts as loss)
    cp = run([sys.executable, "-m", "lff_bringup.net.netns", "probe-client", "--server", link.addr_b,
              "--port", str(port), "--count", str(count), "--interval", repr(interval_s),
              "--linger", repr(linger_s)],
             netns=link.ns_a, timeout=dur + 30.0)
    srv.stop(grace_s=2.0)
    return json.loads(cp.stdout)


def _main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m lff_bringup.net.netns")
    sub = p.add_subparsers(dest="cmd", required=True)
    ps = sub.add_parser("probe-server")
    ps.add_argument("--bind", default="0.0.0.0")
    ps.add_argument("--port", type=int, default=47999)
    ps.add_argument("--duration", type=float, default=30.0)
    pc = sub.add_parser("probe-client")
    pc.add_argument("--server", required=True)
    pc.add_argument("--port", type=int, default=47999)
    pc.add_argument("--count", type=int, default=1000)
    pc.add_argument("--interval", type=float, default=0.002)
    pc.add_argument("--linger", type=float, default=1.0, help="wait for late echoes [s]")
    pd = sub.add_parser("demo", help="build A <-relay-> B, measure it with the probe, delete everything")
    pd.add_argument("--delay", type=float, default=0.015)
    pd.add_argument("--jitter", type=float, default=0.003)
    pd.add_argument("--loss", type=float, default=0.01, help="nftables loss on each host's egress")
    pd.add_argument("--count", type=int, default=2000)
    pd.add_argument("--interval", type=float, default=0.001)
    pg = sub.add_parser("split", help="run lff-bringup split across two namespaces (master,channel in A; "
                                      "slave in B), print both summaries and the link statistics")
    pg.add_argument("--delay", type=float, default=0.0, help="link delay each way [s] (0: plain veth)")
    pg.add_argument("--jitter", type=float, default=0.0, help="link delay varies within +-jitter [s]")
    pg.add_argument("--loss", type=float, default=0.0, help="nftables loss each way [1]")
    pg.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: inherited, else 42)")
    pg.add_argument("--out", default="results/multihost", help="summaries and logs go here")
    pg.add_argument("--timeout", type=float, default=300.0, help="bound of the whole run [s]")
    pg.add_argument("bringup_args", nargs="*", help="after --: more lff-bringup arguments for both sides")
    sub.add_parser("sweep", help="delete namespaces left by dead runs")
    a = p.parse_args(argv)
    if a.cmd == "probe-server":
        return probe_server(a.bind, a.port, a.duration)
    if a.cmd == "probe-client":
        print(json.dumps(probe_client(a.server, a.port, a.count, a.interval, a.linger)))
        return 0
    if a.cmd == "sweep":
        print(json.dumps(sweep_stale()))
        return 0
    miss = missing_requirements(need_nft=a.cmd == "split" or a.loss > 0)
    if miss:
        print(f"missing: {', '.join(miss)}", file=sys.stderr)
        return 2
    if a.cmd == "split":
        return _split(a)
    with Topology() as topo:
        na, nb = topo.add_ns("a"), topo.add_ns("b")
        link = topo.relay_link(na, nb, delay_s=a.delay, jitter_s=a.jitter)
        if a.loss > 0:
            topo.nft_link(na, link.if_a, loss=a.loss)
            topo.nft_link(nb, link.if_b, loss=a.loss)
        res = measure_link(topo, link, count=a.count, interval_s=a.interval)
        res["relay"] = topo.stop_relay(link)
        if a.loss > 0:
            res["nft"] = {"a": topo.nft_counters(na), "b": topo.nft_counters(nb)}
        print(json.dumps(res, indent=1))
    return 0


def _split(a: argparse.Namespace) -> int:
    out = Path(a.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(a.domain_id if a.domain_id is not None else env.get("ROS_DOMAIN_ID") or 42)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")
    env["PYTHONUNBUFFERED"] = "1"
    rc = 1
    with Topology(workdir=out / "netns") as topo:
        na, nb = topo.add_ns("a"), topo.add_ns("b")
        if a.delay > 0:
            link = topo.relay_link(na, nb, delay_s=a.delay, jitter_s=a.jitter)
        else:
            link = topo.veth(na, nb)
        topo.nft_link(na, link.if_a, loss=a.loss)
        topo.nft_link(nb, link.if_b, loss=a.loss)
        print(f"[split] {na} {link.addr_a} <-> {nb} {link.addr_b} ({link.kind}, delay {a.delay * 1e3:g} ms "
              f"+-{a.jitter * 1e3:g} ms, loss {a.loss:g}); ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}", flush=True)
        procs = {}
        for ns, only in ((nb, "slave"), (na, "master,channel")):
            tag = only.replace(",", "_")
            argv = [sys.executable, "-m", "lff_bringup.bringup", "--only", only,
                    "--summary", str(out / f"summary_{tag}.json"), *a.bringup_args]
            procs[only] = topo.spawn(ns, argv, name=f"bringup_{tag}", env=env, cwd=str(out))
        t0 = time.monotonic()
        rcs = {}
        for only, p in procs.items():
            rcs[only] = p.wait(max(1.0, a.timeout - (time.monotonic() - t0)))
        for p in procs.values():
            p.stop(grace_s=10.0)
        relay = topo.stop_relay(link) if link.kind == "relay" else None
        report = {"exit_codes": rcs, "nft": {"a": topo.nft_counters(na), "b": topo.nft_counters(nb)},
                  "relay": {k: relay[k] for k in ("ab", "ba")} if relay else None}
        (out / "link.json").write_text(json.dumps(report, indent=1))
        for only, p in procs.items():
            print(f"--- {only} ---\n{p.log()[-3000:]}")
        print(json.dumps(report, indent=1))
        rc = 0 if all(v == 0 for v in rcs.values()) else 1
    return rc


if __name__ == "__main__":
    sys.exit(_main())
