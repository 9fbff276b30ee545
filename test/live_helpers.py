"""What the live tests (those that start ROS processes) share: the domain they run on, the environment of
the processes they start, a free TCP port, a bounded wait, and ``lff-param`` as a subprocess.

Every test module of one pytest process runs on the same domain (the runner's ``ROS_DOMAIN_ID``, else one
from the pid), so two test runs on one machine do not see each other's nodes; the modules run one after
the other, and each stops what it started. ``fault_injector.domain_id`` goes further (it probes for a
domain no other node is on) for the tests that kill processes.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path

__all__ = ["DOMAIN_ID", "LOOPS", "REPO", "STALL_MS", "child_env", "domain_id", "free_port", "lff_param", "starved_loops",
           "until"]

REPO = Path(__file__).resolve().parents[1]


def domain_id() -> int:
    """The runner's ``ROS_DOMAIN_ID`` when it is 1..101, else 1..101 from this process's pid."""
    env = os.environ.get("ROS_DOMAIN_ID", "")
    if env.isdigit() and 1 <= int(env) <= 101:
        return int(env)
    return os.getpid() % 101 + 1


DOMAIN_ID = domain_id()


def child_env(domain: int = DOMAIN_ID, *, src_path: bool = False, drop: Iterable[str] = (),
              **extra: str) -> dict[str, str]:
    """The environment of a started process: ``ROS_DOMAIN_ID``, unbuffered output, the repo's ``src/``
    first on ``PYTHONPATH`` when ``src_path`` (a child that imports the working tree, not the install),
    ``drop`` removed (e.g. a fault-injection switch of the runner's), then ``extra``."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["PYTHONUNBUFFERED"] = "1"
    if src_path:
        env["PYTHONPATH"] = os.pathsep.join([str(REPO / "src"), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    for key in drop:
        env.pop(key, None)
    env.update(extra)
    return env


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (the server under test binds it next)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def until(pred: Callable[[], object], timeout_s: float, step: float = 0.05) -> object:
    """``pred()``'s first truthy value within ``timeout_s``, else None. An exception counts as not yet
    (a page still loading, no sample yet)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            got = pred()
            if got:
                return got
        except Exception:  # noqa: BLE001 - not there yet
            pass
        time.sleep(step)
    return None


def lff_param(*args: str, env: dict[str, str] | None = None, timeout: float = 40.0) -> subprocess.CompletedProcess[str]:
    """``lff-param ARGS`` (10 s service timeout) on this run's domain; its exit code, stdout and stderr."""
    return subprocess.run([sys.executable, "-m", "lff_bringup.params.cli", "--timeout", "10", *args],
                          env=env if env is not None else child_env(), capture_output=True, text=True,
                          timeout=timeout)


# The control loops of a run, and what "did not keep time" means for a test that compares a live run's
# numbers with the offline lockstep: a loop under 900 Hz, with >= 10 % of its periods late, or with one
# period over STALL_MS (a stall of the process). Such a run measures the machine, not the control law
# (the timing targets are bench_graph.py's, against a floor measured in the same run): the tests report
# it as an xfail with its numbers, as test_multihost does, and hold a run that kept time to the band.
LOOPS = ("master_controller", "slave", "master_device_sim")
STALL_MS = 100.0


def starved_loops(summary: dict, stall_ms: float = STALL_MS) -> dict[str, tuple[int, float, float]]:
    """The loops of a bringup ``summary.json`` that did not keep time: name -> (rate Hz, longest period
    ms, late fraction)."""
    out: dict[str, tuple[int, float, float]] = {}
    for name in LOOPS:
        node = (summary.get("nodes") or {}).get(name)
        if not node or node.get("rate_hz") is None:
            continue
        if node["rate_hz"] < 900.0 or node["late_fraction"] >= 0.10 or node["period_ms_max"] > stall_ms:
            out[name] = (round(node["rate_hz"]), round(node["period_ms_max"], 1), round(node["late_fraction"], 3))
    return out
