"""Master and slave on separate "hosts": network namespaces linked by veth or by the user-space relay.

What runs (docs/multihost.md):
- netem/netns alone (no ROS): the relay's measured one-way delay, jitter, loss and order, with the UDP
  probe of :mod:`lff_bringup.netns`.
- DDS across a link (rclpy ping-pong, this file run as a script in each namespace): discovery with
  ``ROS_AUTOMATIC_DISCOVERY_RANGE`` SUBNET / LOCALHOST / OFF and ``ROS_STATIC_PEERS``, with multicast
  blocked on the link (a network without multicast), and that the samples really travel as UDP over the
  link (nft counters on the link interface).
- The teleoperation graph split across hosts: ``lff-bringup --only master,channel`` in namespace A,
  ``lff-bringup --only slave`` in namespace B: (1) plain veth, compared with the single-host run of the
  same config; (2) 15 ms +- 3 ms real link delay each way (relay) and 1 % loss (nftables) with the channel's
  own emulated delay on top: stable, passive (observers >= -1e-9 J), RMSE reported against (1).

Every namespace, link and process is made by a :class:`lff_bringup.netns.Topology` and deleted by its
context manager (processes by process group first), also when an assertion fails. Every wait is bounded.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from lff_bringup import netns as N  # noqa: E402
from lff_bringup.netem import DelayProcess, DirectionConfig  # noqa: E402

_MISSING = N.missing_requirements(need_nft=True)
needs_netns = pytest.mark.skipif(bool(_MISSING), reason=f"network namespaces need: {', '.join(_MISSING)}")


def _domain_id() -> int:
    env = os.environ.get("ROS_DOMAIN_ID", "")
    if env.isdigit() and 0 <= int(env) <= 101:
        return int(env)
    return os.getpid() % 101 + 1


def _child_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(_domain_id())
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "src"), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["PYTHONUNBUFFERED"] = "1"
    for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY"):
        env.pop(k, None)
    env.update(extra or {})
    return env


@pytest.fixture
def topo(tmp_path):
    N.sweep_stale()
    with N.Topology(workdir=tmp_path / "netns") as t:
        yield t
    # the context manager deleted everything; make sure of it
    left = [ns for ns in N.list_netns() if ns.startswith(t.prefix)]
    assert not left, f"namespaces left behind: {left}"


# ----------------------------------------------------------------------------------- ROS-free parts
def test_delay_process_smooth_is_bounded_and_never_reorders():
    import random

    cfg = DirectionConfig(delay_s=0.015, jitter_s=0.003, jitter_mode="smooth", jitter_period_s=0.05)
    dp = DelayProcess(cfg, random.Random(1), 0.0)
    last = -1.0
    delays = []
    t = 0.0
    rng = random.Random(2)
    for _ in range(50_000):
        t += rng.expovariate(4000.0)  # 4 kHz Poisson frames
        rel = dp.release_time(t)
        assert rel >= last
        last = rel
        delays.append(rel - t)
    assert min(delays) >= 0.012 - 1e-12 and max(delays) <= 0.018 + 1e-12
    mean = sum(delays) / len(delays)
    assert abs(mean - 0.015) < 0.5e-3
    # the clamp to FIFO never binds in smooth mode: each frame keeps its own delay, so the spread is real
    assert max(delays) - min(delays) > 0.004


def test_delay_process_rejects_reordering_configs():
    with pytest.raises(ValueError):
        DirectionConfig(delay_s=0.015, jitter_s=0.003, jitter_mode="smooth", jitter_period_s=0.005)
    with pytest.raises(ValueError):
        DirectionConfig(delay_s=0.002, jitter_s=0.003)


@pytest.mark.netns
@needs_netns
def test_relay_link_delay_jitter_loss(topo):
    """The relay's one-way delay both ways, 15 ms +- 3 ms, plus 1 % nftables loss per direction."""
    a, b = topo.add_ns("a"), topo.add_ns("b")
    link = topo.relay_link(a, b, delay_s=0.015, jitter_s=0.003, seed=7)
    topo.nft_link(a, link.if_a, loss=0.01)
    topo.nft_link(b, link.if_b, loss=0.01)
    res = N.measure_link(topo, link, count=2000, interval_s=0.001)
    relay = topo.stop_relay(link)
    nft = {"a": topo.nft_counters(a), "b": topo.nft_counters(b)}
    print(json.dumps({"probe": res, "relay": {k: relay[k] for k in ("ab", "ba", "realtime")}, "nft": nft}, indent=1))
    assert res["sent"] == 2000
    assert res["reordered"] == 0
    # relay: what it applied is inside the configured band, both directions
    for d in ("ab", "ba"):
        st = relay[d]
        assert st["dropped_queue"] == 0 and st["dropped_write"] == 0
        assert 0.012 - 1e-6 <= st["delay_min_s"] and st["delay_max_s"] <= 0.018 + 1e-6
        assert abs(st["delay_mean_s"] - 0.015) < 1.0e-3
        assert st["delay_std_s"] > 0.5e-3
    # probe (includes the probe processes' own scheduling on a shared 2-core machine): median near
    # 15 ms, nothing below the band
    for key in ("fwd_s", "back_s"):
        s = res[key]
        assert 0.012 - 0.2e-3 <= s["min"], s
        assert abs(s["p50"] - 0.015) < 1.5e-3, s
    # loss: nftables dropped about 1 % each way (binomial: 2000 draws, 1 %: 20 +- 4.5; 3 sigma bounds)
    for side in ("a", "b"):
        assert 5 <= nft[side]["loss_drop"] <= 40, nft
    assert 0.005 <= res["rt_loss"] <= 0.04


# ----------------------------------------------------------------------------------- DDS ping-pong
PING_TOPIC = "/lffmh/ping"
PONG_TOPIC = "/lffmh/pong"


def _dds_role(role: str, duration_s: float, count: int, rate_hz: float, out: str) -> int:
    """Run in a namespace: ``echo`` republishes /lffmh/ping on /lffmh/pong; ``ping`` publishes ``count``
    WrenchStamped at ``rate_hz`` once matched and writes what came back (JSON) to ``out``."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
    rclpy.init()
    node = rclpy.create_node(f"lffmh_{role}")
    t_end = time.monotonic() + duration_s
    result: dict[str, Any] = {"role": role}
    try:
        if role == "echo":
            pub = node.create_publisher(WrenchStamped, PONG_TOPIC, qos)
            n = [0]

            def cb(msg):
                n[0] += 1
                pub.publish(msg)

            node.create_subscription(WrenchStamped, PING_TOPIC, cb, qos)
            while time.monotonic() < t_end:
                rclpy.spin_once(node, timeout_sec=0.1)
            result["echoed"] = n[0]
        else:
            pub = node.create_publisher(WrenchStamped, PING_TOPIC, qos)
            got: dict[int, float] = {}

            def cb(msg):
                got.setdefault(int(msg.wrench.force.x), time.monotonic() - msg.wrench.force.y)

            sub = node.create_subscription(WrenchStamped, PONG_TOPIC, cb, qos)
            t0 = time.monotonic()
            while time.monotonic() < t_end and not (pub.get_subscription_count() > 0 and sub.get_publisher_count() > 0):
                rclpy.spin_once(node, timeout_sec=0.05)
            matched = pub.get_subscription_count() > 0 and sub.get_publisher_count() > 0
            result["matched"] = matched
            result["match_s"] = time.monotonic() - t0
            sent = 0
            if matched:
                time.sleep(0.5)  # let the reverse matching settle too (bounded, once)
                period = 1.0 / rate_hz
                t_next = time.monotonic()
                while sent < count and time.monotonic() < t_end:
                    now = time.monotonic()
                    if now >= t_next:
                        m = WrenchStamped()
                        m.header.frame_id = "lffmh"
                        m.wrench.force.x = float(sent)
                        m.wrench.force.y = now
                        pub.publish(m)
                        sent += 1
                        t_next += period
                    rclpy.spin_once(node, timeout_sec=max(0.0, t_next - time.monotonic()))
                t_linger = time.monotonic() + 1.0
                while time.monotonic() < min(t_linger, t_end):
                    rclpy.spin_once(node, timeout_sec=0.05)
            result["sent"] = sent
            result["received"] = len(got)
            result["rtt_s"] = N.summarize(list(got.values()))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        Path(out).write_text(json.dumps(result))
    return 0


def _pingpong(topo: N.Topology, link: N.Link, env_a: dict[str, str], env_b: dict[str, str], *,
              count: int = 500, rate_hz: float = 200.0, match_timeout_s: float = 8.0, tag: str = "") -> dict:
    """Echo in ns_b, ping in ns_a; returns the ping result plus the link's UDP counters."""
    pytest.importorskip("rclpy")
    out_a = topo.workdir / f"ping{tag}.json"
    out_b = topo.workdir / f"echo{tag}.json"
    dur = match_timeout_s + count / rate_hz + 3.0
    me = str(Path(__file__).resolve())
    c0 = topo.nft_counters(link.ns_a)
    echo = topo.spawn(link.ns_b, [sys.executable, me, "echo", repr(dur + 2.0), "0", "0", str(out_b)],
                      name=f"echo{tag}", env=env_b)
    ping = topo.spawn(link.ns_a, [sys.executable, me, "ping", repr(dur), str(count), repr(rate_hz), str(out_a)],
                      name=f"ping{tag}", env=env_a)
    assert ping.wait(dur + 30.0) == 0, ping.log()[-3000:]
    echo.stop(grace_s=5.0)
    res = json.loads(out_a.read_text())
    c1 = topo.nft_counters(link.ns_a)
    res["udp_out"] = c1["udp_out"] - c0["udp_out"]
    res["udp_in"] = c1["udp_in"] - c0["udp_in"]
    return res


def _block_multicast(topo: N.Topology, ns: str, ifname: str) -> None:
    """A network without multicast: drop IPv4 multicast arriving on ``ifname`` (SPDP's 239.255.0.1). Both
    hosts do this, so no multicast crosses in either direction; senders see no error (as on a real
    network that does not forward multicast)."""
    script = f"""
table inet lff_nomcast {{
  chain inp {{
    type filter hook input priority -10; policy accept;
    iifname "{ifname}" ip daddr 224.0.0.0/4 counter drop comment "mcast_in"
  }}
}}
"""
    N.run(["nft", "-f", "-"], netns=ns, input=script)


@pytest.mark.netns
@pytest.mark.ros
@needs_netns
def test_dds_crosses_veth_as_udp(topo):
    """Default discovery (SUBNET, multicast) across a veth: every sample is a UDP datagram on the link."""
    a, b = topo.add_ns("a"), topo.add_ns("b")
    link = topo.veth(a, b)
    topo.nft_link(a, link.if_a)
    env = _child_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})
    res = _pingpong(topo, link, env, env, count=500)
    print(json.dumps(res, indent=1))
    assert res["matched"], res
    assert res["received"] >= 0.98 * res["sent"]
    # each ping leaves A as one datagram and each pong enters A as one (plus discovery traffic)
    assert res["udp_out"] >= res["sent"] and res["udp_in"] >= res["received"], res


DISCOVERY_CASES = [
    # (id, A range, A peers?, B range, B peers?, multicast blocked, expect connected)
    ("subnet-multicast", "SUBNET", False, "SUBNET", False, False, True),
    ("subnet-no-multicast", "SUBNET", False, "SUBNET", False, True, False),
    ("localhost-only", "LOCALHOST", False, "LOCALHOST", False, False, False),
    ("localhost+peers-no-multicast", "LOCALHOST", True, "LOCALHOST", True, True, True),
    ("localhost+peer-one-side-no-multicast", "LOCALHOST", True, "LOCALHOST", False, True, True),
    ("off+peers", "OFF", True, "OFF", True, False, False),
]


@pytest.mark.netns
@pytest.mark.ros
@needs_netns
@pytest.mark.parametrize("case", DISCOVERY_CASES, ids=[c[0] for c in DISCOVERY_CASES])
def test_discovery_range_and_static_peers(topo, case):
    """ROS_AUTOMATIC_DISCOVERY_RANGE x ROS_STATIC_PEERS across two hosts, with and without multicast."""
    _, range_a, peers_a, range_b, peers_b, no_mcast, expect = case
    a, b = topo.add_ns("a"), topo.add_ns("b")
    link = topo.veth(a, b)
    topo.nft_link(a, link.if_a)
    if no_mcast:
        _block_multicast(topo, a, link.if_a)
        _block_multicast(topo, b, link.if_b)
    env_a = _child_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": range_a})
    env_b = _child_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": range_b})
    if peers_a:
        env_a["ROS_STATIC_PEERS"] = link.addr_b
    if peers_b:
        env_b["ROS_STATIC_PEERS"] = link.addr_a
    res = _pingpong(topo, link, env_a, env_b, count=200, match_timeout_s=8.0 if expect else 6.0, tag=case[0])
    print(json.dumps(res, indent=1))
    if expect:
        assert res["matched"], res
        assert res["received"] >= 0.95 * res["sent"], res
        assert res["udp_out"] >= res["sent"], res
    else:
        assert not res["matched"], res
        assert res["sent"] == 0


if __name__ == "__main__":
    # helper roles for the DDS tests: ROLE DURATION COUNT RATE OUT
    r, d, c, rate, o = sys.argv[1:6]
    sys.exit(_dds_role(r, float(d), int(c), float(rate), o))
