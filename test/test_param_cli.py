"""Tests for lff-param (lff_bringup.params.cli) and lff_bringup.params.client.

The ``ros`` tests start ``test/param_target_node.py`` in a subprocess and run
the CLI as ``python -m lff_bringup.params.cli``; the rest are pure.
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Dict, Iterator, List, Tuple

import pytest
import yaml

pytest.importorskip("rcl_interfaces")

from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402

from lff_bringup.params.cli import format_yaml_value, split_ros_args  # noqa: E402
from lff_bringup.params.client import (  # noqa: E402
    NodeNotFoundError,
    ParamClientError,
    ParamFileError,
    ParameterNotFoundError,
    ParameterRejectedError,
    ParamSession,
    ServiceTimeoutError,
    coerce_value,
    flatten_parameters,
    nest_parameters,
    parameters_from_file_dict,
    raise_for_outcomes,
    resolve_node_name,
    value_from_python,
    value_from_text,
    value_to_python,
    values_equal,
)

ROOT = Path(__file__).resolve().parents[1]
TARGET_SCRIPT = Path(__file__).resolve().parent / "param_target_node.py"
NAMESPACE = "/lff_param_test"
CLI_TIMEOUT = "10"  # generous service wait for the CLI under test (first discovery can be slow)
_counter = itertools.count()


# --------------------------------------------------------------------------- pure tests


@pytest.mark.parametrize(
    "text, ptype, value",
    [
        ("1.5", ParameterType.PARAMETER_DOUBLE, 1.5),
        ("3", ParameterType.PARAMETER_INTEGER, 3),
        ("-2", ParameterType.PARAMETER_INTEGER, -2),
        ("true", ParameterType.PARAMETER_BOOL, True),
        ("hello", ParameterType.PARAMETER_STRING, "hello"),
        ("'1.0'", ParameterType.PARAMETER_STRING, "1.0"),
        ("[1, 2]", ParameterType.PARAMETER_INTEGER_ARRAY, [1, 2]),
        ("[1, 2.5]", ParameterType.PARAMETER_DOUBLE_ARRAY, [1.0, 2.5]),
        ("[a, b]", ParameterType.PARAMETER_STRING_ARRAY, ["a", "b"]),
        ("[true, false]", ParameterType.PARAMETER_BOOL_ARRAY, [True, False]),
        ("{a: 1}", ParameterType.PARAMETER_STRING, "{a: 1}"),
        ("[1, a]", ParameterType.PARAMETER_STRING, "[1, a]"),
        ("a: b: c", ParameterType.PARAMETER_STRING, "a: b: c"),
    ],
)
def test_value_from_text(text: str, ptype: int, value: object) -> None:
    pv = value_from_text(text)
    assert pv.type == ptype
    assert value_to_python(pv) == value


def test_coerce_value() -> None:
    d = coerce_value(value_from_text("3"), ParameterType.PARAMETER_DOUBLE)
    assert d.type == ParameterType.PARAMETER_DOUBLE and d.double_value == 3.0
    da = coerce_value(value_from_text("[1, 2]"), ParameterType.PARAMETER_DOUBLE_ARRAY)
    assert da.type == ParameterType.PARAMETER_DOUBLE_ARRAY and list(da.double_array_value) == [1.0, 2.0]
    empty = coerce_value(value_from_text("[]"), ParameterType.PARAMETER_INTEGER_ARRAY)
    assert empty.type == ParameterType.PARAMETER_INTEGER_ARRAY and value_to_python(empty) == []
    raw = coerce_value(value_from_text("12"), ParameterType.PARAMETER_STRING, "12")
    assert raw.type == ParameterType.PARAMETER_STRING and raw.string_value == "12"
    sci = coerce_value(value_from_text("1e3"), ParameterType.PARAMETER_DOUBLE, "1e3")
    assert sci.type == ParameterType.PARAMETER_DOUBLE and sci.double_value == 1000.0
    ba = coerce_value(value_from_python([1, 255]), ParameterType.PARAMETER_BYTE_ARRAY)
    assert ba.type == ParameterType.PARAMETER_BYTE_ARRAY and value_to_python(ba) == [1, 255]
    # lossy or senseless conversions are left for the node to reject
    kept = coerce_value(value_from_text("1.5"), ParameterType.PARAMETER_INTEGER)
    assert kept.type == ParameterType.PARAMETER_DOUBLE
    assert values_equal(value_from_python(float("nan")), value_from_python(float("nan")))
    with pytest.raises(ValueError):
        value_from_python(None)
    with pytest.raises(ValueError):
        value_from_python([True, 1])


def test_nest_and_flatten() -> None:
    flat = {"a.b.c": 1, "a.d": 2.0, "e": "x", "f": [1, 2]}
    nested = nest_parameters(flat)
    assert nested == {"a": {"b": {"c": 1}, "d": 2.0}, "e": "x", "f": [1, 2]}
    assert flatten_parameters(nested) == flat
    clash = {"a": 1, "a.b": 2}  # a name that is also a prefix stays flat
    assert flatten_parameters(nest_parameters(clash)) == clash


def test_parameters_from_file_dict() -> None:
    doc = {
        "/**": {"ros__parameters": {"gain": {"k_p": 1.0, "k_d": 0.5}}},
        "/lff/*": {"ros__parameters": {"gain": {"k_d": 0.7}}},
        "/lff/master": {"ros__parameters": {"gain.k_p": 2.0}},
        "/other": {"ros__parameters": {"x": 1}},
    }
    assert parameters_from_file_dict(doc, "/lff/master") == {"gain.k_p": 2.0, "gain.k_d": 0.7}
    assert parameters_from_file_dict(doc, "/lff/master", use_wildcard=False) == {"gain.k_p": 2.0}
    assert parameters_from_file_dict({"lff/master": {"ros__parameters": {"a": 1}}}, "/lff/master") == {"a": 1}
    with pytest.raises(ParamFileError):
        parameters_from_file_dict(doc, "/nobody", use_wildcard=False)
    with pytest.raises(ParamFileError):
        parameters_from_file_dict({"/n": {"x": 1}}, "/n")
    with pytest.raises(ParamFileError):
        parameters_from_file_dict([1, 2], "/n")


def test_names_and_args() -> None:
    assert resolve_node_name("/lff/master_controller") == "/lff/master_controller"
    assert resolve_node_name("master_controller") == "/master_controller"
    assert resolve_node_name("master_controller", "/lff") == "/lff/master_controller"
    for bad in ("", "/", "a//b", "/lff/", "1abc", "a-b"):
        with pytest.raises(ParamClientError):
            resolve_node_name(bad)
    user, ros = split_ros_args(["get", "--ros-args", "-r", "__ns:=/lff", "--", "n", "p"])
    assert user == ["get", "n", "p"] and ros == ["--ros-args", "-r", "__ns:=/lff"]
    assert format_yaml_value(1.4) == "1.4"
    assert format_yaml_value("1.0") == "'1.0'"
    assert format_yaml_value([1.0, 2.0]) == "[1.0, 2.0]"


# --------------------------------------------------------------------------- ROS fixtures


def _domain_id() -> str:
    return os.environ.get("ROS_DOMAIN_ID") or str(1 + os.getpid() % 101)


@pytest.fixture(scope="module")
def ros_env() -> Dict[str, str]:
    """Environment for the child processes: a unique domain, our sources on PYTHONPATH."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = _domain_id()
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    src = str(ROOT / "src")
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.fixture
def target_process(ros_env: Dict[str, str]) -> Iterator[Tuple[str, "subprocess.Popen[str]"]]:
    """Start a param_target_node with a unique name; yield (full name, process); kill it afterwards."""
    name = f"tgt_{os.getpid()}_{next(_counter)}"
    proc = subprocess.Popen(
        [sys.executable, str(TARGET_SCRIPT), name, NAMESPACE],
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: List[str] = []
    ready = threading.Event()

    def reader() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("READY"):
                ready.set()

    threading.Thread(target=reader, daemon=True).start()
    try:
        if not ready.wait(20.0):
            pytest.fail(f"target node did not start: {''.join(lines)}")
        yield f"{NAMESPACE}/{name}", proc
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGCONT)  # in case a test stopped it
        proc.terminate()
        try:
            proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5.0)


@pytest.fixture
def target(target_process: Tuple[str, "subprocess.Popen[str]"]) -> str:
    """Full name of a freshly started target node."""
    return target_process[0]


def cli(env: Dict[str, str], *args: str, timeout: str = CLI_TIMEOUT) -> subprocess.CompletedProcess[str]:
    """Run ``python -m lff_bringup.params.cli --timeout T ARGS`` (bounded)."""
    return subprocess.run(
        [sys.executable, "-m", "lff_bringup.params.cli", "--timeout", timeout, *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )


def get_yaml(env: Dict[str, str], node: str, name: str) -> object:
    res = cli(env, "get", node, name, "--yaml")
    assert res.returncode == 0, res.stderr
    return yaml.safe_load(res.stdout)


# --------------------------------------------------------------------------- ROS tests


@pytest.mark.ros
def test_list_shows_parameters(ros_env: Dict[str, str], target: str) -> None:
    res = cli(ros_env, "list", target)
    assert res.returncode == 0, res.stderr
    names = [line.strip() for line in res.stdout.splitlines()]
    for name in ("gain.k_p", "gain.k_d", "limits.f_min", "limits.f_max", "rate_hz", "mode", "weights", "frame_id"):
        assert name in names
    typed = cli(ros_env, "list", target, "--param-type", "--prefix", "gain")
    assert typed.returncode == 0, typed.stderr
    assert typed.stdout.split("\n")[:2] == ["  gain.k_d (type: double)", "  gain.k_p (type: double)"]


@pytest.mark.ros
def test_get_returns_value(ros_env: Dict[str, str], target: str) -> None:
    res = cli(ros_env, "get", target, "gain.k_p")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "Double value is: 1.4"
    assert cli(ros_env, "get", target, "rate_hz").stdout.strip() == "Integer value is: 1000"
    assert cli(ros_env, "get", target, "weights").stdout.strip() == "Double values are: [1.0, 2.0, 3.0]"
    assert cli(ros_env, "get", target, "mode", "--hide-type").stdout.strip() == "impedance"
    assert get_yaml(ros_env, target, "weights") == [1.0, 2.0, 3.0]


@pytest.mark.ros
def test_set_changes_value(ros_env: Dict[str, str], target: str) -> None:
    res = cli(ros_env, "set", target, "gain.k_p", "3")  # int text, double parameter: coerced
    assert res.returncode == 0, res.stderr
    assert "Set parameter successful" in res.stdout
    assert cli(ros_env, "get", target, "gain.k_p").stdout.strip() == "Double value is: 3.0"
    res = cli(ros_env, "set", target, "weights", "[4, 5]", "label", "12", "enabled", "false")
    assert res.returncode == 0, res.stderr
    assert get_yaml(ros_env, target, "weights") == [4.0, 5.0]
    assert get_yaml(ros_env, target, "label") == "12"  # string parameter keeps the text
    assert get_yaml(ros_env, target, "enabled") is False


@pytest.mark.ros
def test_out_of_range_set_rejected(ros_env: Dict[str, str], target: str) -> None:
    res = cli(ros_env, "set", target, "gain.k_p", "30.0")
    assert res.returncode == 4
    assert "out of range" in res.stderr
    assert get_yaml(ros_env, target, "gain.k_p") == 1.4
    res = cli(ros_env, "set", target, "rate_hz", "5000")
    assert res.returncode == 4
    assert get_yaml(ros_env, target, "rate_hz") == 1000


@pytest.mark.ros
def test_inconsistent_set_rejected_with_reason(ros_env: Dict[str, str], target: str) -> None:
    res = cli(ros_env, "set", target, "limits.f_min", "6")
    assert res.returncode == 4
    assert "inconsistent limits: limits.f_min (6.0) must be < limits.f_max (5.0)" in res.stderr
    assert get_yaml(ros_env, target, "limits.f_min") == -5.0
    # one at a time the pair is inconsistent; atomically it is fine
    res = cli(ros_env, "set", target, "limits.f_min", "6", "limits.f_max", "7", "--atomic")
    assert res.returncode == 0, res.stderr
    assert get_yaml(ros_env, target, "limits.f_min") == 6.0
    assert get_yaml(ros_env, target, "limits.f_max") == 7.0
    res = cli(ros_env, "set", target, "mode", "bogus")
    assert res.returncode == 4 and "mode must be one of" in res.stderr
    # negative values: plain ones parse as values, '--' protects the rest
    assert cli(ros_env, "set", target, "limits.f_min", "-5.5").returncode == 0
    assert cli(ros_env, "set", target, "limits.f_min", "--", "-1e1").returncode == 0
    assert get_yaml(ros_env, target, "limits.f_min") == -10.0


@pytest.mark.ros
def test_describe_shows_range(ros_env: Dict[str, str], target: str) -> None:
    res = cli(ros_env, "describe", target, "gain.k_p", "frame_id", "limits.f_min")
    assert res.returncode == 0, res.stderr
    out = res.stdout
    assert "Parameter name: gain.k_p\n  Type: double\n  Description: proportional gain [N/m]" in out
    assert "    Min value: 0.0\n    Max value: 10.0" in out
    assert "Parameter name: frame_id" in out and "Read only: true" in out
    assert "Additional constraints: must be < limits.f_max" in out
    doc = yaml.safe_load(cli(ros_env, "describe", target, "rate_hz", "--yaml").stdout)
    assert doc["rate_hz"]["type"] == "integer"
    assert doc["rate_hz"]["integer_range"] == [{"from_value": 1, "to_value": 2000, "step": 1}]
    assert doc["rate_hz"]["read_only"] is False


@pytest.mark.ros
def test_dump_load_round_trip(ros_env: Dict[str, str], target: str, tmp_path: Path) -> None:
    dump_file = tmp_path / "params.yaml"
    res = cli(ros_env, "dump", target, "--output", str(dump_file))
    assert res.returncode == 0, res.stderr
    doc = yaml.safe_load(dump_file.read_text())
    params = doc[target]["ros__parameters"]
    assert params["gain"] == {"k_p": 1.4, "k_d": 0.2}
    assert params["limits"] == {"f_min": -5.0, "f_max": 5.0}
    assert params["frame_id"] == "base"
    assert cli(ros_env, "dump", target).stdout == dump_file.read_text()

    assert cli(ros_env, "set", target, "gain.k_p", "7.5", "weights", "[9.0]", "mode", "admittance").returncode == 0
    assert get_yaml(ros_env, target, "gain.k_p") == 7.5

    res = cli(ros_env, "load", target, str(dump_file))
    assert res.returncode == 0, res.stdout + res.stderr
    assert "Set parameter gain.k_p successful" in res.stdout
    assert "Skipped parameter frame_id: read-only, unchanged" in res.stdout
    assert get_yaml(ros_env, target, "gain.k_p") == 1.4
    assert get_yaml(ros_env, target, "weights") == [1.0, 2.0, 3.0]
    assert get_yaml(ros_env, target, "mode") == "impedance"
    again = tmp_path / "again.yaml"
    assert cli(ros_env, "dump", target, "-o", str(again)).returncode == 0
    assert yaml.safe_load(again.read_text()) == doc


@pytest.mark.ros
def test_load_wildcard_reports_each_rejection(ros_env: Dict[str, str], target: str, tmp_path: Path) -> None:
    f = tmp_path / "w.yaml"
    f.write_text(
        yaml.safe_dump(
            {
                "/**": {"ros__parameters": {"gain": {"k_p": 2, "k_d": 9.0}, "frame_id": "other"}},
                target: {"ros__parameters": {"mode": "bogus", "rate_hz": 500}},
            }
        )
    )
    res = cli(ros_env, "load", target, str(f))
    assert res.returncode == 4
    assert "Set parameter gain.k_p successful" in res.stdout
    assert "Set parameter rate_hz successful" in res.stdout
    assert "Set parameter gain.k_d failed: Parameter gain.k_d out of range" in res.stderr
    assert "Set parameter frame_id failed: Trying to set a read-only parameter" in res.stderr
    assert "Set parameter mode failed: mode must be one of" in res.stderr
    assert get_yaml(ros_env, target, "gain.k_p") == 2.0
    assert get_yaml(ros_env, target, "gain.k_d") == 0.2

    good = tmp_path / "good.yaml"
    good.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"gain.k_d": 1.0, "limits": {"f_min": 8.0}}}}))
    res = cli(ros_env, "load", target, str(good), "--atomic")  # f_min 8 > f_max 5: all or nothing
    assert res.returncode == 4 and "inconsistent limits" in res.stderr
    assert get_yaml(ros_env, target, "gain.k_d") == 0.2
    res = cli(ros_env, "load", target, str(good), "--no-wildcard")
    assert res.returncode == 1 and "no entry for node" in res.stderr


@pytest.mark.ros
def test_unknown_node_exits_2_within_timeout(ros_env: Dict[str, str]) -> None:
    start = time.monotonic()
    res = cli(ros_env, "get", f"{NAMESPACE}/no_such_node_{os.getpid()}", "x", timeout="1.0")
    elapsed = time.monotonic() - start
    assert res.returncode == 2
    assert f"node '{NAMESPACE}/no_such_node_{os.getpid()}' not found (no parameter services within 1.0 s)" in res.stderr
    assert elapsed < 1.0 + 8.0  # the wait is bounded (plus interpreter and rclpy start-up)


@pytest.mark.ros
def test_unknown_parameter_exits_3(ros_env: Dict[str, str], target: str) -> None:
    res = cli(ros_env, "get", target, "no_such_param")
    assert res.returncode == 3
    assert "'no_such_param' not declared" in res.stderr
    assert cli(ros_env, "describe", target, "gain.k_p", "no_such_param").returncode == 3
    res = cli(ros_env, "set", target, "no_such_param", "1")
    assert res.returncode == 3 and "not declared" in res.stderr


@pytest.mark.ros
def test_ros_args_and_relative_name(ros_env: Dict[str, str], target: str) -> None:
    relative = target.rsplit("/", 1)[1]
    res = cli(ros_env, "get", relative, "gain.k_p", "--ros-args", "-r", f"__ns:={NAMESPACE}")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "Double value is: 1.4"
    bad = cli(ros_env, "get", target, "gain.k_p", "--ros-args", "--no-such-ros-flag")
    assert bad.returncode == 1 and "cannot initialise ROS" in bad.stderr
    assert cli(ros_env, "frobnicate", target).returncode == 1


@pytest.mark.ros
def test_library_in_process(target: str) -> None:
    with ParamSession(timeout=10.0, domain_id=int(_domain_id())) as session:
        client = session.client(target)
        assert "gain.k_p" in client.list_parameters()
        assert value_to_python(client.get_value("gain.k_p")) == 1.4
        outcomes, declared = client.set_from_text({"gain.k_d": "1"})
        assert outcomes[0].successful and declared["gain.k_d"] == ParameterType.PARAMETER_DOUBLE
        assert client.get_values(["gain.k_d"])["gain.k_d"].double_value == 1.0
        with pytest.raises(ParameterNotFoundError) as info:
            client.get_values(["gain.k_p", "nope", "nada"])
        assert info.value.names == ["nope", "nada"]
        doc = client.dump()
        assert doc[target]["ros__parameters"]["gain"]["k_d"] == 1.0
        out = client.load({"gain.k_d": 0.3, "frame_id": "base", "nope": 1, "bad": None})
        by_name = {o.name: o for o in out}
        assert by_name["gain.k_d"].successful
        assert by_name["frame_id"].skipped
        assert not by_name["nope"].successful
        assert not by_name["bad"].successful and "cannot convert" in by_name["bad"].reason
        assert isinstance(client.get_value("gain.k_d"), ParameterValue)
        with pytest.raises(ParameterRejectedError, match="out of range"):
            raise_for_outcomes(client.set_from_text({"gain.k_d": "99"})[0])


@pytest.mark.ros
def test_library_timeouts(target_process: Tuple[str, "subprocess.Popen[str]"]) -> None:
    name, proc = target_process
    with ParamSession(timeout=10.0, domain_id=int(_domain_id())) as session:
        client = session.client(name)
        assert client.get_value("rate_hz").integer_value == 1000
        client.timeout = 0.5
        os.kill(proc.pid, signal.SIGSTOP)  # services stay discovered but nobody answers
        try:
            start = time.monotonic()
            with pytest.raises(ServiceTimeoutError):
                client.get_value("rate_hz")
            assert time.monotonic() - start < 3.0
        finally:
            os.kill(proc.pid, signal.SIGCONT)
        other = session.client(f"{NAMESPACE}/nobody_{os.getpid()}")
        other.timeout = 0.5
        start = time.monotonic()
        with pytest.raises(NodeNotFoundError, match="not found"):
            other.list_parameters()
        assert time.monotonic() - start < 3.0


@pytest.mark.ros
def test_console_api_describe_all_set_reason_and_events(target: str) -> None:
    """What the coming console needs, from a worker thread with its own session and executor."""
    result: Dict[str, object] = {}

    def worker() -> None:
        with ParamSession(timeout=10.0, domain_id=int(_domain_id())) as session:
            client = session.client(target)
            infos = client.describe_all()
            result["k_p_range"] = [
                (r.from_value, r.to_value) for r in infos["gain.k_p"].descriptor.floating_point_range
            ]
            result["k_p"] = infos["gain.k_p"].python_value
            result["frame_id_read_only"] = infos["frame_id"].descriptor.read_only
            result["rate_range"] = [(r.from_value, r.to_value) for r in infos["rate_hz"].descriptor.integer_range]
            events: List[object] = []
            sub = client.on_parameter_event(events.append)
            deadline = time.monotonic() + 10.0
            while sub.get_publisher_count() == 0 and time.monotonic() < deadline:  # matched (bounded)
                session.spin_once(0.05)
            rejected = client.set_from_text({"limits.f_min": "6"})[0][0]
            result["rejected"] = (rejected.successful, rejected.reason)
            assert client.set_from_text({"gain.k_p": "2"})[0][0].successful
            deadline = time.monotonic() + 10.0
            changed: List[Tuple[str, object]] = []
            while time.monotonic() < deadline and not changed:
                session.spin_once(0.05)
                changed = [
                    (p.name, value_to_python(p.value))
                    for e in events
                    for p in e.changed_parameters  # type: ignore[attr-defined]
                    if p.name == "gain.k_p"
                ]
            result["changed"] = changed
            result["event_nodes"] = {e.node for e in events}  # type: ignore[attr-defined]

    thread = threading.Thread(target=worker)
    thread.start()
    thread.join(60.0)
    assert not thread.is_alive()
    assert result["k_p_range"] == [(0.0, 10.0)]
    assert result["k_p"] == 1.4
    assert result["frame_id_read_only"] is True
    assert result["rate_range"] == [(1, 2000)]
    successful, reason = result["rejected"]  # type: ignore[misc]
    assert not successful
    assert "inconsistent limits: limits.f_min (6.0) must be < limits.f_max (5.0)" in reason
    assert result["changed"] == [("gain.k_p", 2.0)]
    assert result["event_nodes"] == {target}
