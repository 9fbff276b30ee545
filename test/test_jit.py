"""The kernel cache is keyed on every kernel source: editing a callee's module gives a fresh cache, so a
caller compiled against the old callee (numba's own index only checks the caller's file) is never reused."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lff_common import jit
from lff_common.jit import cache_dir, kernel


def _tree(tmp_path: Path) -> Path:
    src = tmp_path / "src"
    for package in ("lff_channel", "lff_master/core", "lff_slave", "lff_bringup"):
        (src / package).mkdir(parents=True)
    (src / "lff_master/core/gain.py").write_text("@kernel\ndef alpha(x):\n    return 2.0 * x\n")
    (src / "lff_bringup/loop.py").write_text("@kernel\ndef run(x):\n    return alpha(x)\n")
    (src / "lff_bringup/cli.py").write_text("def main():\n    pass\n")
    return src


def test_editing_any_kernel_source_changes_the_cache_dir(tmp_path: Path) -> None:
    src = _tree(tmp_path)
    first = cache_dir(src)
    assert cache_dir(src) == first  # deterministic
    (src / "lff_master/core/gain.py").write_text("@kernel\ndef alpha(x):\n    return 3.0 * x\n")  # the callee only
    second = cache_dir(src)
    assert second != first
    assert second.parent == first.parent and second.name.startswith("kernels-")


def test_files_without_kernels_do_not_change_it(tmp_path: Path) -> None:
    src = _tree(tmp_path)
    first = cache_dir(src)
    (src / "lff_bringup/cli.py").write_text("def main():\n    return 1\n")
    assert cache_dir(src) == first


def test_the_process_caches_into_the_keyed_dir() -> None:
    import numba

    assert numba.config.CACHE_DIR == str(jit.CACHE_DIR)
    assert jit.CACHE_DIR == cache_dir()


def test_a_kernel_runs_compiled_with_numpy_semantics() -> None:
    @kernel
    def ratio(a: np.ndarray, b: float) -> float:
        return a[0] / b

    assert ratio(np.array([1.0]), 0.0) == np.inf  # the numpy error model: no ZeroDivisionError
    assert ratio.nopython_signatures  # really compiled
