"""``lff-identify`` on bags written from lockstep runs (``write_run_bag``, ROS-free): outputs, the YAML through
the real config loader, and clear errors for bad bags."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mcap")
pytest.importorskip("rosbags")

import yaml  # noqa: E402

from lff_bringup.config import load_config_file, resolve_graph  # noqa: E402
from lff_bringup.offline.lockstep import run_lockstep  # noqa: E402
from lff_bringup.tuning.identify_cli import main, split_ros_args  # noqa: E402

DEVICE = {"device.mass": 8.0, "device.damping": 4.0, "device.coulomb": 3.0, "sensor.noise_std": 0.2, "sensor.bias": 0.6}


@pytest.fixture(scope="module")
def run() -> tuple[dict, dict]:
    values = resolve_graph({"master_device_sim": DEVICE})
    r = run_lockstep(values, duration_s=13.0)
    return r.series, values


def _bag(path: Path, series: dict, values: dict, n: int | None = None, *, skip: tuple[str, ...] = (),
         applied: bool = False, twist_type: str = "Twist", command_type: str = "WrenchStamped",
         names: dict[str, str] | None = None, **changes: np.ndarray) -> Path:
    """The device's topics of a lockstep run as the graph publishes them: per tick k the F/T sample (stamped
    t_k) and the twist, then the controller's command for that tick (log time 0.1 ms later), the parameter
    snapshot first; ``applied``: also the command applied over the last tick, stamped as the F/T (the sim's
    ``/lff/master/applied_command``). ``twist_type`` / ``command_type``: a driver's types (issue 14), on the
    topics ``names`` maps lff's names to."""
    from rosbags.typesys import Stores, get_typestore

    from lff_bringup.bag import BagWriter, qos_dict
    from lff_bringup.bag.analyze import _nest

    s = {k: (v[:n] if n else v).copy() for k, v in series.items()}
    s.update(changes)
    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    Time, Header, Wrench, WS, Vec, Twist, TS, FMA, MAL, String = (T[k] for k in (
        "builtin_interfaces/msg/Time", "std_msgs/msg/Header", "geometry_msgs/msg/Wrench",
        "geometry_msgs/msg/WrenchStamped", "geometry_msgs/msg/Vector3", "geometry_msgs/msg/Twist",
        "geometry_msgs/msg/TwistStamped", "std_msgs/msg/Float64MultiArray", "std_msgs/msg/MultiArrayLayout",
        "std_msgs/msg/String"))
    zero = Vec(0.0, 0.0, 0.0)
    qos = [qos_dict(reliability=1, durability=2)]
    w = BagWriter(path, compression="none")
    types = {"Twist": "geometry_msgs/msg/Twist", "TwistStamped": "geometry_msgs/msg/TwistStamped",
             "WrenchStamped": "geometry_msgs/msg/WrenchStamped", "Wrench": "geometry_msgs/msg/Wrench",
             "Float64MultiArray": "std_msgs/msg/Float64MultiArray"}
    tw_type, cmd_type = types[twist_type], types[command_type]
    name = dict(names or {})
    ids = {t: w.add_topic(name.get(t, t), typ, offered_qos_profiles=qos) for t, typ in (
        ("/lff/master/ft_wrench", "geometry_msgs/msg/WrenchStamped"), ("/lff/master/device_twist", tw_type),
        ("/lff/master/force_command", cmd_type), ("/lff/recorder/parameters", "std_msgs/msg/String"),
        ("/lff/master/applied_command", "geometry_msgs/msg/WrenchStamped"))
        if t not in skip and (applied or t != "/lff/master/applied_command")}

    def command(hdr: object, u: float) -> bytes:
        msg = {"WrenchStamped": lambda: WS(hdr, Wrench(Vec(u, 0.0, 0.0), zero)),
               "Wrench": lambda: Wrench(Vec(u, 0.0, 0.0), zero),
               "Float64MultiArray": lambda: FMA(MAL([], 0), np.array([u]))}[command_type]()
        return bytes(store.serialize_cdr(msg, cmd_type))

    t0 = 1_700_000_000_000_000_000
    doc = {f"/{node}": {"ros__parameters": _nest(dict(v))} for node, v in values.items()}
    w.write(ids["/lff/recorder/parameters"], t0 - 1_000_000,
            bytes(store.serialize_cdr(String(yaml.safe_dump(doc)), "std_msgs/msg/String")))
    for k in range(s["t"].size):
        tk = t0 + round(s["t"][k] * 1e9)
        hdr = Header(Time(tk // 1_000_000_000, tk % 1_000_000_000), "lff_handle_ft")
        ws = WS(hdr, Wrench(Vec(float(s["f_h"][k]), 0.0, 0.0), zero))
        w.write(ids["/lff/master/ft_wrench"], tk, bytes(store.serialize_cdr(ws, "geometry_msgs/msg/WrenchStamped")))
        if "/lff/master/device_twist" in ids:
            tw = Twist(Vec(float(s["v_m"][k]), 0.0, 0.0), zero)
            if twist_type == "TwistStamped":
                tw = TS(Header(hdr.stamp, "handle_base"), tw)
            w.write(ids["/lff/master/device_twist"], tk + 10_000, bytes(store.serialize_cdr(tw, tw_type)))
        if applied:
            prev = float(s["force_command"][k - 1]) if k else 0.0
            ap = WS(hdr, Wrench(Vec(prev, 0.0, 0.0), zero))
            w.write(ids["/lff/master/applied_command"], tk + 20_000, bytes(store.serialize_cdr(ap, "geometry_msgs/msg/WrenchStamped")))
        w.write(ids["/lff/master/force_command"], tk + 100_000, command(hdr, float(s["force_command"][k])))
    w.close()
    return path


@pytest.mark.parametrize("applied", [False, True], ids=["force_command", "applied_command"])
def test_identify_writes_json_yaml_and_plot(run: tuple[dict, dict], tmp_path: Path, capsys, applied: bool) -> None:
    series, values = run
    bag = _bag(tmp_path / "bag", series, values, applied=applied)
    out = tmp_path / "out"
    assert main([str(bag), "--out", str(out), "--ros-args", "--log-level", "warn"]) == 0
    doc = json.loads((out / "identify.json").read_text())
    est = doc["estimates"]
    assert est["mass_kg"]["value"] == pytest.approx(8.0, rel=0.05)
    assert est["damping_Ns_m"]["value"] == pytest.approx(4.0, rel=0.05)
    assert est["coulomb_N"]["value"] == pytest.approx(3.0, rel=0.15)
    assert est["sensor_bias_N"]["value"] == pytest.approx(0.6, abs=0.05)
    assert est["mass_kg"]["ci_low"] < 8.0 * 1.05 and est["mass_kg"]["ci_high"] > 8.0 * 0.95
    assert doc["bags"][0]["recorded_device_sim"]["device.mass"] == 8.0
    assert ("applied_command" in doc["bags"][0]["command_source"]) == applied
    assert doc["segments"]["fit"] >= 2 and doc["validation"]["fit_percent"] > 90.0
    assert (out / "identify.png").stat().st_size > 10_000
    cfg = load_config_file(out / "identify.yaml")
    resolved = resolve_graph(cfg)  # the real loader accepts it (ranges, names)
    assert resolved["master_controller"]["passivity.model_mass"] == pytest.approx(8.0, rel=0.05)
    assert resolved["master_device_sim"]["device.damping"] == pytest.approx(4.0, rel=0.05)
    assert "mass_kg" in capsys.readouterr().out
    client = pytest.importorskip("lff_bringup.params.client")  # lff-param load's file reader
    assert client.read_parameter_file(out / "identify.yaml", "/master_device_sim")["device.mass"] == pytest.approx(8.0, rel=0.05)


@pytest.mark.parametrize("twist_type, command_type", [("TwistStamped", "Float64MultiArray"), ("Twist", "Wrench")])
def test_identify_reads_a_drivers_types_on_its_topics(run: tuple[dict, dict], tmp_path: Path, capsys,
                                                      twist_type: str, command_type: str) -> None:
    """A hardware bag as a ros2_control device records it (docs/hardware.md, worked example 1): the twist
    and the command in the driver's types on the driver's topics, named to lff-identify by remapping."""
    series, values = run
    names = {"/lff/master/ft_wrench": "/handle_ft/wrench", "/lff/master/device_twist": "/handle/twist",
             "/lff/master/force_command": "/handle_effort/commands"}
    bag = _bag(tmp_path / "bag", series, values, twist_type=twist_type, command_type=command_type, names=names)
    out = tmp_path / "out"
    remaps = [a for src, dst in names.items() for a in ("-r", f"{src}:={dst}")]
    assert main([str(bag), "--out", str(out), "--no-plot", "--ros-args", *remaps]) == 0, capsys.readouterr().err
    est = json.loads((out / "identify.json").read_text())["estimates"]
    assert est["mass_kg"]["value"] == pytest.approx(8.0, rel=0.05)
    assert est["damping_Ns_m"]["value"] == pytest.approx(4.0, rel=0.05)
    assert est["coulomb_N"]["value"] == pytest.approx(3.0, rel=0.15)


def test_missing_topic_is_named(run: tuple[dict, dict], tmp_path: Path, capsys) -> None:
    series, values = run
    bag = _bag(tmp_path / "bag", series, values, n=3000, skip=("/lff/master/device_twist",))
    assert main([str(bag), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "/lff/master/device_twist" in err and "missing" in err and "/lff/master/ft_wrench" in err  # what is there
    bag2 = _bag(tmp_path / "bag2", series, values, n=3000)
    assert main([str(bag2), "--out", str(tmp_path / "o"), "--ros-args", "-r", "/lff/master/ft_wrench:=/hw/ft"]) == 2
    assert "/hw/ft" in capsys.readouterr().err


def test_not_a_bag(tmp_path: Path, capsys) -> None:
    (tmp_path / "empty").mkdir()
    assert main([str(tmp_path / "empty"), "--out", str(tmp_path / "o")]) == 2
    assert "not a readable bag" in capsys.readouterr().err
    assert not (tmp_path / "o" / "identify.json").exists()


@pytest.mark.parametrize("case, text", [("no_motion", "no motion"), ("too_short", "too short"), ("nan", "non-finite")])
def test_bad_data_says_why(run: tuple[dict, dict], tmp_path: Path, capsys, case: str, text: str) -> None:
    series, values = run
    n = series["t"].size
    if case == "no_motion":
        bag = _bag(tmp_path / "bag", series, values, n=4000, v_m=np.zeros(4000), force_command=np.zeros(4000))
    elif case == "too_short":
        bag = _bag(tmp_path / "bag", series, values, n=600)
    else:
        bag = _bag(tmp_path / "bag", series, values, force_command=np.full(n, np.nan))
    assert main([str(bag), "--out", str(tmp_path / "o"), "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert text in err, err


def test_split_ros_args() -> None:
    own, remaps, rest = split_ros_args(["b", "--ros-args", "-r", "/a:=/b", "--log-level", "info", "--", "--out", "x"])
    assert own == ["b", "--out", "x"] and remaps == {"/a": "/b"} and rest == ["--log-level", "info"]
