"""Process supervision for ``lff-bringup --isolate``: one child process per node, each in its own
process group, watched for death, and stopped in escalating steps.

- Start: ``subprocess.Popen(..., start_new_session=True)``: the child leads its own session and process
  group, so a terminal Ctrl-C reaches only bringup (which then stops the children in order) and a whole
  child group can be signalled at once. ``PR_SET_PDEATHSIG = SIGTERM`` (Linux) makes a child stop by itself
  if bringup is killed with SIGKILL and cannot clean up. stdout and stderr go to one log file per child.
- Environment: the parent's, with ``ROS_DOMAIN_ID`` set. ``_ROS_WHEELS_BOOTSTRAP_COMPLETE`` is kept only for
  the venv's own interpreter (``sys.executable``), which the bootstrapper already prepared; for any other
  interpreter it is removed so that interpreter's own bootstrapper runs (PLATFORM.md, docs/install.md).
- Stop: SIGINT to each group, wait; SIGTERM to the rest, wait; SIGKILL to what is still there, reap. Every
  member of each child's process group is signalled, so nothing a node started survives it. ``stages``
  stops the children in steps, each one completely (with its escalation) before the next: bringup stops
  the master controller first, so the device (driver or sim) still applies the command ramp the
  controller publishes on its way out, then the rest, the recorder last.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Child", "Supervisor", "describe_exit", "child_env", "group_members", "descendants"]

_PR_SET_PDEATHSIG = 1
BOOTSTRAP_VAR = "_ROS_WHEELS_BOOTSTRAP_COMPLETE"


def _pdeathsig() -> None:  # runs in the child between fork and exec
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except OSError:
        pass


def child_env(domain_id: int | None, executable: str = sys.executable, extra: Mapping[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    if os.path.realpath(executable) != os.path.realpath(sys.executable):
        env.pop(BOOTSTRAP_VAR, None)
    env.setdefault("PYTHONUNBUFFERED", "1")
    env.update(extra or {})
    return env


def describe_exit(returncode: int | None, codes: Mapping[int, str] | None = None) -> str:
    if returncode is None:
        return "running"
    if returncode < 0:
        try:
            name = signal.Signals(-returncode).name
        except ValueError:
            name = f"signal {-returncode}"
        return f"killed by {name}"
    if codes and returncode in codes:
        return f"exited with code {returncode} ({codes[returncode]})"
    return f"exited with code {returncode}"


def group_members(pgid: int) -> list[int]:
    """Pids of live processes whose process group is ``pgid`` (a /proc scan; zombies excluded)."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if fields[0] != "Z" and int(fields[2]) == pgid:
            out.append(int(entry))
    return out


def descendants(pid: int) -> list[int]:
    """Live descendants of ``pid`` (a /proc scan of parent links; zombies excluded)."""
    parent: dict[int, int] = {}
    state: dict[int, str] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        parent[int(entry)] = int(fields[1])
        state[int(entry)] = fields[0]
    out, frontier = [], [pid]
    while frontier:
        p = frontier.pop()
        for child, ppid in parent.items():
            if ppid == p:
                frontier.append(child)
                if state.get(child) != "Z":
                    out.append(child)
    return out


@dataclass
class Child:
    name: str
    cmd: list[str]
    log_path: Path
    proc: subprocess.Popen
    started_s: float
    stats_path: Path | None = None
    trace_path: Path | None = None
    stop_signal: str = ""           # the signal that ended it during stop_all
    exit_reason: str = ""
    _reported: bool = field(default=False, repr=False)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def tail(self, lines: int = 15) -> str:
        try:
            data = self.log_path.read_bytes()[-8000:].decode(errors="replace")
        except OSError:
            return ""
        return "\n".join(data.splitlines()[-lines:])


class Supervisor:
    """Starts, watches and stops the node processes of one bringup run."""

    def __init__(self, log_dir: Path, exit_codes: Mapping[int, str] | None = None) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.children: dict[str, Child] = {}
        self.exit_codes = dict(exit_codes or {})
        self.escalations: list[str] = []

    def start(self, name: str, cmd: Sequence[str], env: Mapping[str, str], *, stats_path: Path | None = None,
              trace_path: Path | None = None) -> Child:
        log_path = self.log_dir / f"{name}.log"
        with open(log_path, "wb") as log:
            proc = subprocess.Popen(
                list(cmd), env=dict(env), stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                start_new_session=True, preexec_fn=_pdeathsig, close_fds=True,
            )
        child = Child(name, list(cmd), log_path, proc, time.monotonic(), stats_path, trace_path)
        self.children[name] = child
        return child

    def poll(self) -> list[Child]:
        """Children that ended since the last call (each reported once)."""
        dead = []
        for child in self.children.values():
            if not child._reported and child.proc.poll() is not None:
                child._reported = True
                child.exit_reason = describe_exit(child.proc.returncode, self.exit_codes)
                dead.append(child)
        return dead

    def alive(self) -> list[Child]:
        return [c for c in self.children.values() if c.proc.poll() is None]

    def _signal_group(self, child: Child, signum: int) -> None:
        try:
            os.killpg(child.pid, signum)
        except (ProcessLookupError, PermissionError):
            try:
                child.proc.send_signal(signum)
            except ProcessLookupError:
                pass

    def _wait(self, children: Sequence[Child], timeout_s: float) -> list[Child]:
        deadline = time.monotonic() + timeout_s
        pending = list(children)
        while pending and time.monotonic() < deadline:
            pending = [c for c in pending if c.proc.poll() is None or group_members(c.pid)]
            if pending:
                time.sleep(0.02)
        return [c for c in pending if c.proc.poll() is None or group_members(c.pid)]

    def stage_of(self, stages: Sequence[Sequence[str]]) -> list[list[Child]]:
        """The children in ``stages`` of node names: a child (label ``a+b``: the nodes of a group process)
        belongs to the first stage naming one of its nodes; children named nowhere form a last stage."""
        out: list[list[Child]] = [[] for _ in stages]
        rest: list[Child] = []
        for child in self.children.values():
            nodes = set(child.name.split("+"))
            for k, stage in enumerate(stages):
                if nodes & set(stage):
                    out[k].append(child)
                    break
            else:
                rest.append(child)
        return [s for s in out + [rest] if s]

    def stop_all(self, int_timeout_s: float = 6.0, term_timeout_s: float = 3.0, kill_timeout_s: float = 3.0,
                 order: Sequence[str] | None = None, stages: Sequence[Sequence[str]] | None = None) -> None:
        """SIGINT -> SIGTERM -> SIGKILL, each to every member of each child's process group; with
        ``stages`` (lists of node names, :meth:`stage_of`) one stage after the other."""
        if stages:
            for group in self.stage_of(stages):
                self._stop(group, int_timeout_s, term_timeout_s, kill_timeout_s)
        else:
            names = [n for n in (order or []) if n in self.children]
            names += [n for n in self.children if n not in names]
            self._stop([self.children[n] for n in names], int_timeout_s, term_timeout_s, kill_timeout_s)
        for child in self.children.values():
            try:
                child.proc.wait(timeout=1.0)
            except subprocess.TimeoutExpired:  # pragma: no cover (SIGKILL failed?)
                pass
            if not child.exit_reason:
                child.exit_reason = describe_exit(child.proc.returncode, self.exit_codes)

    def _stop(self, pending: list[Child], int_timeout_s: float, term_timeout_s: float, kill_timeout_s: float) -> None:
        steps = ((signal.SIGINT, int_timeout_s), (signal.SIGTERM, term_timeout_s), (signal.SIGKILL, kill_timeout_s))
        for signum, timeout in steps:
            pending = [c for c in pending if c.proc.poll() is None or group_members(c.pid)]
            if not pending:
                break
            if signum != signal.SIGINT:
                self.escalations.append(f"{signal.Signals(signum).name}: {', '.join(c.name for c in pending)}")
            for child in pending:
                if child.proc.poll() is None:
                    child.stop_signal = signal.Signals(signum).name
                self._signal_group(child, signum)
            pending = self._wait(pending, timeout)

    def leftovers(self) -> list[int]:
        """Live pids left in any child's process group (should be empty after stop_all)."""
        out: list[int] = []
        for child in self.children.values():
            out += group_members(child.pid)
        return out
