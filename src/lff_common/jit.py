"""Compilation of the control core's per-tick kernels (numba).

The core's equations are written once, as plain functions over float64 arrays and scalars, and
compiled in nopython mode with IEEE arithmetic (no ``fastmath``: results are deterministic and the
same wherever the kernel runs). The ROS nodes call them through the core's objects, one call per tick;
the offline lockstep simulation calls the very same functions from one compiled loop, which is what
makes it run hundreds of times faster than real time.

Conventions of a kernel: arguments are float64 arrays (per-axis vectors of shape (n,)), Python
floats, ints and bools, or a ``numpy.random.Generator`` (numba draws the same stream as numpy); state
arrays are updated in place, results are returned or written into caller-provided arrays; no Python
objects, no exceptions in the hot path (inputs are validated by the calling object first).

``NUMBA_DISABLE_JIT=1`` runs the kernels as plain Python (debugging, coverage): same equations, far
slower.

Compiled code is cached on disk, in a directory named after a hash of every source file that defines a
kernel: ``$NUMBA_CACHE_DIR`` (else ``$XDG_CACHE_HOME``, else ``~/.cache``) ``/lff/kernels-<hash>``. numba's
own cache index only checks the file that defines a function, so a kernel that calls a kernel of another
module (the master tick calls alpha(F_e), the lockstep loop calls them all) would keep a stale copy of the
callee after the callee's file changed; a new hash is a fresh cache instead. This sets
``numba.config.CACHE_DIR`` for the process. ``make setup`` warms the cache
(:func:`lff_bringup.offline.lockstep.warm_up`), and every node warms its kernels before its timer starts, so no
node compiles inside its control loop.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numba

__all__ = ["CACHE_DIR", "cache_dir", "kernel"]

F = TypeVar("F", bound=Callable[..., object])

_PACKAGES = ("lff_common", "lff_channel", "lff_master", "lff_slave", "lff_bringup")


def cache_dir(src: Path | None = None) -> Path:
    """The kernel cache directory of this exact set of kernel sources (module docstring): a hash of the
    numba version and of every ``.py`` file under ``src`` (default: where the lff packages are) that
    defines a kernel."""
    digest = hashlib.sha256(numba.__version__.encode())
    src = Path(__file__).resolve().parent.parent if src is None else src
    for package in _PACKAGES:
        for path in sorted((src / package).rglob("*.py")):
            text = path.read_bytes()
            if b"@kernel" in text:
                digest.update(path.relative_to(src).as_posix().encode() + b"\0" + text)
    base = os.environ.get("NUMBA_CACHE_DIR") or os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "lff" / f"kernels-{digest.hexdigest()[:16]}"


CACHE_DIR = cache_dir()
numba.config.CACHE_DIR = str(CACHE_DIR)


def kernel(fn: F) -> F:
    """Compile ``fn`` as a core kernel: nopython, cached, GIL released, numpy's float error model
    (x / 0 gives inf/nan like numpy instead of raising; the callers guard every division)."""
    return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)  # type: ignore[no-any-return]
