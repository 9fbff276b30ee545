"""QoS profiles of the lff graph, chosen for a 1 kHz control loop (see README, "QoS").

- Control data (wrenches, twists, energies at 1 kHz): publishers are RELIABLE / KEEP_LAST 5000 (5 s at
  1 kHz), so a RELIABLE reader (the bag recorder) that falls behind by up to 5 s still gets every sample
  (with depth 10 a recorder process on a saturated machine lost ~10 % of a topic; with depth 1000 a DDS
  recorder process lost runs of 2-60 samples, up to 18 % of a 5 s run, whenever the 2 cores were busy
  for a second: 1 of 3 runs with a 3 s two-process CPU hog, 0 of 4 with depth 5000, and the control
  process' resident memory did not change measurably, 230-235 MB); the history costs memory only, the
  writer never blocks on it; the control subscribers are BEST_EFFORT /
  KEEP_LAST, so a lost sample is never retransmitted late (a 1 kHz loop wants the newest value, and
  reliable retransmission over a lossy link turns 1 % loss into 100+ ms latency tails). DDS matches a
  RELIABLE writer with a BEST_EFFORT reader; the reverse would not match.
- Relay/recorder readers: BEST_EFFORT (relay) or RELIABLE (recorder) with deep history, so bursts are
  not overwritten before the callback runs.
- Commands of state (e-stop): RELIABLE + TRANSIENT_LOCAL (latched), depth 1.

Middleware: :func:`configure_middleware` (called by every lff process before ``rclpy.init``) makes Fast DDS
publish synchronously, unless ``RMW_FASTRTPS_PUBLICATION_MODE`` is already set. rmw_fastrtps 8 (Jazzy)
publishes asynchronously by default: every ``publish`` queues the sample and wakes a writer thread,
which then serves each remote reader. With a DDS recorder process on the 1 kHz topics, that thread and
the event thread cost the composed control process 0.54 of its 1.27 cores (issue 15 measured 9-13 %
late ticks for that layout). Published synchronously (the sample goes to shared memory or UDP in the
publishing thread, with no hand-off), the same run used 0.76 cores, its loop 0.41-0.59 % late ticks at
996-997 Hz (1.5-12.7 % over three rounds of bench_graph's compose+dds-record, load 0.6-1.7). The control
thread itself did not get dearer (0.53 -> 0.50 cores). The Fast
DDS documentation says the same: synchronous "typically yields higher throughput rates at lower
latencies", and it is Fast DDS 3's default. KEEP_LAST writers never block on a slow reader in either mode.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = [
    "CONTROL_PUB_QOS",
    "CONTROL_SUB_QOS",
    "RELAY_SUB_QOS",
    "RECORDER_SUB_QOS",
    "LATCHED_QOS",
    "DIAGNOSTICS_QOS",
    "PUBLICATION_MODE_VAR",
    "configure_middleware",
]

PUBLICATION_MODE_VAR = "RMW_FASTRTPS_PUBLICATION_MODE"


def configure_middleware(environ: MutableMapping[str, str] | None = None) -> str:
    """Set lff's middleware defaults in ``environ`` (``os.environ``), before ``rclpy.init``; returns the
    publication mode in effect. A value the user set is kept (``ASYNCHRONOUS`` restores rmw_fastrtps'
    own default). Child processes inherit it through the environment. See the module docstring for
    why lff publishes synchronously."""
    env = os.environ if environ is None else environ
    return env.setdefault(PUBLICATION_MODE_VAR, "SYNCHRONOUS")


CONTROL_PUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
CONTROL_SUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
RELAY_SUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
RECORDER_SUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
DIAGNOSTICS_QOS = CONTROL_PUB_QOS
