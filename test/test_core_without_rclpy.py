"""The ROS-free core imports and runs in an interpreter where rclpy (and every ROS message package) cannot be
imported: the offline simulation, the tests of the equations and the tools must not need ROS."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# ROS Python packages the core must not need; any import of them fails inside the child interpreter
BLOCKED = (
    "rclpy", "rosidl_runtime_py", "rosidl_parser", "rosidl_pycommon", "rcl_interfaces", "lff_interfaces",
    "builtin_interfaces", "std_msgs", "geometry_msgs", "rosbag2_py", "rpyutils",
)

CHILD = textwrap.dedent(
    """
    import importlib.abc, json, sys
    BLOCKED = {blocked!r}

    class _NoRos(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ImportError(f"{{name}} is blocked: this interpreter has no ROS")
            return None

    sys.meta_path.insert(0, _NoRos())
    sys.modules["rclpy"] = None  # the classic shim as well: `import rclpy` raises ImportError
    try:
        import rclpy  # noqa: F401
    except ImportError:
        pass
    else:
        raise SystemExit("the rclpy block does not work")

    import numpy as np
    import lff_channel
    import lff_channel.delay_line
    import lff_common.tdpn
    import lff_common.driver_msgs
    import lff_master.core
    import lff_slave.core
    import lff_bringup.offline.lockstep
    from lff_bringup.config import resolve_graph

    result = lff_bringup.offline.lockstep.run_lockstep(resolve_graph({{}}), duration_s=0.2)
    s = result.series
    ros = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED and sys.modules[m] is not None)
    print(json.dumps({{
        "ticks": int(s["t"].size),
        "finite": bool(all(np.isfinite(v).all() for v in s.values())),
        "t_last": float(s["t"][-1]),
        "ros_modules": ros,
        "qos_loaded": "lff_common.qos" in sys.modules,
        "metrics": sorted(result.metrics),
    }}))
    """
).format(blocked=BLOCKED)


@pytest.fixture(scope="module")
def child_report() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src")] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    proc = subprocess.run(
        [sys.executable, "-c", CHILD], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, f"child failed:\n{proc.stdout}\n{proc.stderr}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_core_runs_200_lockstep_ticks_without_rclpy(child_report: dict) -> None:
    assert child_report["ticks"] == 200
    assert child_report["t_last"] == pytest.approx(0.199)
    assert child_report["finite"]
    assert "rmse_free_N" in child_report["metrics"]


def test_no_ros_module_was_loaded(child_report: dict) -> None:
    assert child_report["ros_modules"] == []
    assert not child_report["qos_loaded"]  # lff_common.qos imports rclpy: the core must not import it


def test_the_block_really_blocks() -> None:
    """Control: a module that imports rclpy fails under the same block (so the test above can fail)."""
    code = CHILD.split("import numpy as np")[0] + "import lff_common.qos\n"
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    assert "ImportError" in proc.stderr or "ModuleNotFoundError" in proc.stderr
