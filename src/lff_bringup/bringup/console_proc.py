"""``lff-bringup --console [PORT] [--console-foxglove PORT]``: lff-console beside the graph, as its own process (it must never share
the control loop's GIL), started before the nodes and stopped after them.

The console is started as ``python -m lff_bringup.console`` (bringup does not import it: docs/architecture.md,
rule 6) in its own process group, with the normal scheduling policy even under ``--rt-priority`` (an observer
must not compete with the loop at real-time priority) and a nice value of +10. In the composed layout it
reads the state topics from its own bag tap (``--tap``: shared memory the control thread copies the
published bytes into, :class:`lff_bringup.bag.tap.TapRing` ``only`` :data:`CONSOLE_TAP_TOPICS`) instead of
over DDS; in the other layouts over DDS.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Sequence

from . import graph as G
from .plan import log

__all__ = ["CONSOLE_NICE", "CONSOLE_TAP_BYTES", "CONSOLE_TAP_TOPICS", "start_console", "stop_console"]

CONSOLE_NICE = 10
# the console's tap (composed layout): the state topics it plots, ~0.9 MB/s at 1 kHz; 16 MiB is ~15 s of a
# stalled console before the producer drops (and counts) instead
CONSOLE_TAP_TOPICS = (G.T_MASTER_STATE, G.T_SLAVE_STATE, G.T_TARGET)
CONSOLE_TAP_BYTES = 16 * 1024 * 1024


def _demote() -> None:  # runs in the child before exec
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass
    try:
        os.nice(CONSOLE_NICE)
    except OSError:
        pass


def start_console(port: int, *, ros_args: Sequence[str] = (), host: str = "127.0.0.1",
                  tap: str | None = None, foxglove: int | None = None) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "lff_bringup.console", "--port", str(port), "--host", host]
    if tap is not None:
        cmd += ["--tap", tap]
    if foxglove is not None:
        cmd += ["--foxglove", str(foxglove)]
    if ros_args:
        cmd += ["--ros-args", *ros_args]
    proc = subprocess.Popen(cmd, preexec_fn=_demote, start_new_session=True)  # noqa: PLW1509 - no threads yet
    log(f"lff-console started (pid {proc.pid}) on http://{host}:{port}/"
        + (f" and ws://{host}:{foxglove} (Foxglove)" if foxglove is not None else ""))
    return proc


def stop_console(proc: subprocess.Popen[bytes], timeout: float = 5.0) -> int | None:
    """SIGINT, then SIGKILL after ``timeout``; returns the exit code."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=timeout)
        except ProcessLookupError:
            pass
    if proc.returncode not in (0, None, -signal.SIGINT):
        log(f"lff-console exited with {proc.returncode}")
    return proc.returncode
