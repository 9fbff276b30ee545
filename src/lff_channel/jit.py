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
slower. Compiled code is cached on disk next to the sources (``__pycache__``); ``make setup`` warms the
cache (:func:`lff_bringup.lockstep.warm_up`), so a node never compiles inside its control loop.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import numba

__all__ = ["kernel"]

F = TypeVar("F", bound=Callable[..., object])


def kernel(fn: F) -> F:
    """Compile ``fn`` as a core kernel: nopython, cached, GIL released, numpy's float error model
    (x / 0 gives inf/nan like numpy instead of raising; the callers guard every division)."""
    return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)  # type: ignore[no-any-return]
