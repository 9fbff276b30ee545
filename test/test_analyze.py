"""lff-analyze on synthetic bags (ROS-free): the metrics equal the lockstep's own, delays, remaps, figures.

A lockstep run (the offline experiment's simulation) is written as a bag with the graph's topics
(:func:`lff_bringup.bag.analyze.write_run_bag`: master/slave state, operator target, port energies received
15 ms later, channel stats, parameter snapshots, a live parameter change). Analysing that bag must give
the same ``metrics.summarize`` numbers as ``lockstep.compute_run_metrics`` on the run itself: the same
code path the live bringup summary uses, fed from the bag.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("mcap")
pytest.importorskip("rosbags")
pytest.importorskip("matplotlib")

from lff_bringup.bag import analyze as A  # noqa: E402
from lff_bringup.bag import BagWriter, check_bag, qos_dict  # noqa: E402
from lff_bringup.config import resolve_graph  # noqa: E402
from lff_bringup.offline.lockstep import run_lockstep  # noqa: E402
from lff_bringup.offline.plots import plot_fig15, plot_run  # noqa: E402


@pytest.fixture(scope="module")
def full_run():
    """The default configuration: both free-motion parts and the first push into the wall (17 s)."""
    return run_lockstep(resolve_graph({}), duration_s=17.0)


@pytest.fixture(scope="module")
def full_bag(full_run, tmp_path_factory):
    bag = tmp_path_factory.mktemp("analyze") / "tdpa_run"
    A.write_run_bag(bag, full_run.series, full_run.values, delay_s=(0.015, 0.017),
                    parameter_changes=[(5.0, "/lff/master_controller", "gain.alpha_max", 1.2)])
    return bag


def _assert_same_metrics(got: dict, want: dict) -> None:
    for key, value in want.items():
        if isinstance(value, float):
            if math.isnan(value):
                assert math.isnan(got[key]), key
            else:
                assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
        else:
            assert got[key] == value, key


def test_synthetic_bag_is_a_valid_jazzy_bag(full_bag) -> None:
    assert check_bag(full_bag) == []


def test_metrics_from_the_bag_equal_the_lockstep_metrics(full_run, full_bag) -> None:
    run = A.load_run(full_bag)
    assert run.method == full_run.method == "tdpa"
    assert run.series["t"].size == full_run.series["t"].size
    np.testing.assert_allclose(run.series["t"], full_run.series["t"], atol=1e-9)
    for key in ("f_h", "f_e", "x_m", "x_s", "gamma", "alpha", "phase_contact"):
        np.testing.assert_array_equal(run.series[key], full_run.series[key], err_msg=key)
    assert run.sources["phase_contact"].startswith("/lff/operator/target")
    assert run.extra["device_model_source"].startswith("/lff/master_device_sim")
    assert run.wall_position == pytest.approx(0.2)
    metrics = A.run_metrics(run)
    _assert_same_metrics(metrics, full_run.metrics)
    assert metrics["phase_source"] == "trajectory"
    assert metrics["pc_activity"]["gain_port_gamma_active_fraction"] == pytest.approx(full_run.metrics["pc_active_fraction"])


def test_delay_parameter_changes_and_channel_stats(full_bag) -> None:
    run = A.load_run(full_bag)
    delay = run.extra["delay"]
    assert delay["forward_seq"]["matched"] == run.series["t"].size
    assert delay["forward_seq"]["mean_s"] == pytest.approx(0.015, abs=1e-9)
    assert delay["backward_seq"]["p99_s"] == pytest.approx(0.017, abs=1e-9)
    assert delay["round_trip_mean_s"] == pytest.approx(0.032, abs=1e-9)
    assert delay["forward_seq"]["not_arrived"] == 0
    stats = run.extra["channel_stats"]
    assert stats["forward"]["configured_delay_s"] == pytest.approx(0.015)
    assert stats["backward"]["measured_delay_mean_s"] == pytest.approx(0.017)
    (change,) = run.extra["parameter_changes"]
    assert change["node"] == "/lff/master_controller" and change["name"] == "gain.alpha_max"
    assert change["value"] == pytest.approx(1.2) and change["t"] == pytest.approx(5.0, abs=1e-6)


def test_force_threshold_phases_without_the_operator_target(full_run, tmp_path) -> None:
    """Without /lff/operator/target the phases come from |F_e| (metrics.contact_mask), as summarize does."""
    from lff_bringup.offline.lockstep import SimResult, compute_run_metrics

    bag = tmp_path / "nophase"
    A.write_run_bag(bag, full_run.series, full_run.values)
    run = A.load_run(bag, remap={"operator_target": "/not/recorded"})
    assert "x_d" not in run.series and "phase_contact" not in run.series
    metrics = A.run_metrics(run)
    series = {k: v for k, v in full_run.series.items() if k != "phase_contact"}
    want = compute_run_metrics(SimResult(values=full_run.values, series=series))
    _assert_same_metrics(metrics, want)
    assert metrics["phase_source"] == "force_threshold"


def test_remapped_raw_topics_of_another_setup(tmp_path) -> None:
    """A bag with other names and only raw wrench/twist topics (no lff state messages): --remap roles."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    H, Tm, V = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"], T["geometry_msgs/msg/Vector3"]
    W, Wr, Tw = T["geometry_msgs/msg/WrenchStamped"], T["geometry_msgs/msg/Wrench"], T["geometry_msgs/msg/Twist"]
    bag = tmp_path / "hw"
    w = BagWriter(bag)
    q = [qos_dict()]
    c_ft = w.add_topic("/hw/handle_ft", "geometry_msgs/msg/WrenchStamped", offered_qos_profiles=q)
    c_env = w.add_topic("/hw/env_ft", "geometry_msgs/msg/WrenchStamped", offered_qos_profiles=q)
    c_tw = w.add_topic("/hw/handle_twist", "geometry_msgs/msg/Twist", offered_qos_profiles=q)
    n = 4000
    t = np.arange(n) * 1e-3
    f_e = np.where((t > 1.0) & (t < 2.5), 10.0 * np.sin(np.pi * (t - 1.0) / 1.5), 0.0)
    f_h = f_e + 0.5 * np.cos(7 * t)
    v = 0.1 * np.sin(3 * t)
    t0 = 1_700_000_000_000_000_000
    for k in range(n):
        ns = t0 + k * 1_000_000
        hdr = H(Tm(ns // 1_000_000_000, ns % 1_000_000_000), "ft")
        w.write(c_ft, ns, bytes(store.serialize_cdr(W(hdr, Wr(V(f_h[k], 0, 0), V(0, 0, 0))), "geometry_msgs/msg/WrenchStamped")))
        w.write(c_env, ns, bytes(store.serialize_cdr(W(hdr, Wr(V(f_e[k], 0, 0), V(0, 0, 0))), "geometry_msgs/msg/WrenchStamped")))
        w.write(c_tw, ns, bytes(store.serialize_cdr(Tw(V(v[k], 0, 0), V(0, 0, 0)), "geometry_msgs/msg/Twist")))
    w.close()
    with pytest.raises(A.BagError, match="master/state"):
        A.load_run(bag)
    remap = A.parse_remaps(["ft_wrench:=/hw/handle_ft", "slave_wrench:=/hw/env_ft", "device_twist:=/hw/handle_twist"])
    run = A.load_run(bag, remap=remap)
    assert run.sources["alpha"] == "not recorded (zero)"
    assert run.method == "unknown"  # no parameters, no MasterState: both violation figures, the larger reported
    assert run.extra["device_model_source"].startswith("declared defaults")
    m = A.run_metrics(run)
    from lff_bringup.offline.metrics import MetricParams, contact_mask

    contact = contact_mask(f_e, 1e-3, MetricParams())
    err = f_e - f_h
    assert m["rmse_contact_N"] == pytest.approx(float(np.sqrt(np.mean(err[contact] ** 2))), rel=1e-9)
    assert m["rmse_free_N"] == pytest.approx(float(np.sqrt(np.mean(err[~contact] ** 2))), rel=1e-9)
    assert m["peak_fe_N"] == pytest.approx(10.0, rel=1e-3)
    np.testing.assert_allclose(run.series["v_m"], v, atol=1e-12)


def test_parse_remaps_rejects_unknown_roles() -> None:
    assert A.parse_remaps(["master_state:=/x/state"]) == {"master_state": "/x/state"}
    with pytest.raises(ValueError, match="unknown role"):
        A.parse_remaps(["nope:=/x"])
    with pytest.raises(ValueError, match="role:=/topic"):
        A.parse_remaps(["master_state=/x"])


def test_cli_two_bags_metrics_json_and_figures(full_run, full_bag, tmp_path, capsys) -> None:
    values = {k: dict(v) for k, v in full_run.values.items()}
    values["master_controller"]["passivity.method"] = "model_based"
    short = run_lockstep(values, duration_s=4.0)
    bag2 = tmp_path / "model_based_run"
    A.write_run_bag(bag2, short.series, short.values)
    out = tmp_path / "out"
    A.main([str(full_bag), str(bag2), "--out", str(out), "--label", "TDPA", "--label", "model-based"])
    doc = json.loads((out / "metrics.json").read_text())
    assert [r["label"] for r in doc["runs"]] == ["TDPA", "model-based"]
    assert [r["method"] for r in doc["runs"]] == ["tdpa", "model_based"]
    first = doc["runs"][0]["metrics"]
    for key in ("rmse_free_N", "rmse_contact_N", "nrmse_free", "nrmse_contact", "peak_fe_N", "peak_fh_N",
                "passivity_violation_J", "pc_active_fraction", "pc_activity"):
        assert key in first
    assert first["nrmse_contact"] == pytest.approx(full_run.metrics["nrmse_contact"], rel=1e-9)
    assert doc["runs"][1]["metrics"]["nrmse_contact"] is None  # 4 s: no contact phase (NaN -> null)
    assert doc["runs"][0]["delay"]["forward_seq"]["mean_s"] == pytest.approx(0.015)
    for name in ("TDPA.png", "model-based.png", "fig15.png"):
        assert (out / name).stat().st_size > 10_000, name
    assert "TDPA: tdpa" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        A.main([str(full_bag), "--out", str(out), "--remap", "bad:=/x"])
    assert exc.value.code == 2


def test_plots_tolerate_missing_series_and_nan(tmp_path) -> None:
    t = np.linspace(0, 1, 200)
    p = plot_run({"t": t, "x_m": np.sin(t), "f_h": np.cos(t)}, "partial", tmp_path / "partial.png")
    assert p.stat().st_size > 5_000
    results = [{"case": "a", "nrmse_free": 0.3, "nrmse_contact": float("nan")},
               {"label": "b", "nrmse_free": 0.1, "nrmse_contact": 0.2, "stable": False}]
    assert plot_fig15(results, tmp_path / "f15.png").stat().st_size > 5_000


def _recorded_bringup(bag, *args: str) -> dict:
    """``lff-bringup --compose --record BAG ARGS`` on this run's domain; its summary.json."""
    import os
    import subprocess
    import sys

    pytest.importorskip("rclpy")
    env = dict(os.environ)
    dom = env.get("ROS_DOMAIN_ID", "")
    domain = dom if dom.isdigit() and 1 <= int(dom) <= 101 else str(os.getpid() % 101 + 1)
    proc = subprocess.run([sys.executable, "-m", "lff_bringup.bringup", "--compose", "--record", str(bag), *args,
                           "--domain-id", domain, "--quiet"], env=env, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads((bag / "summary.json").read_text())


@pytest.mark.ros
@pytest.mark.slow
def test_bag_of_a_bringup_run_gives_its_summary_metrics(tmp_path) -> None:
    """A composed ``lff-bringup --record`` run (recorder in the graph's process: nothing lost): analysing its
    bag reproduces the metrics bringup wrote into summary.json (same series, same window, same code)."""
    bag = tmp_path / "bringup_run"
    summary = _recorded_bringup(bag, "--recorder", "composed", "--duration", "6")["metrics"]
    assert check_bag(bag) == []
    run = A.load_run(bag)
    metrics = A.run_metrics(run)
    assert metrics["samples"] == summary["samples"]
    for key in ("rmse_free_N", "nrmse_free", "peak_fh_N", "peak_fe_N", "pc_active_fraction", "contact_fraction",
                "hf_coupling_force_rms_N", "passivity_violation_perceived_J", "passivity_violation_power_J"):
        want = summary[key]
        if want is None:
            assert metrics[key] is None or math.isnan(metrics[key]), key
        else:
            assert metrics[key] == pytest.approx(want, rel=1e-3, abs=1e-9), key
    assert metrics["stable"] == summary["stable"]


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize("recorder", ["tap", "process"])
def test_compose_records_completely_with_the_tap_by_default(tmp_path, recorder: str) -> None:
    """``lff-bringup --record`` (compose) records through the bag tap by default (``--recorder process``:
    the DDS recorder process): the bag is complete and well-formed and its metrics agree with the
    summary's (the DDS recorder is a RELIABLE reader of publishers with 5 s of history, the tap a ring that
    counts what it drops, so nothing should be lost on a quiet machine; the tolerance allows a few samples)."""
    bag = tmp_path / "bringup_run"
    extra = [] if recorder == "tap" else ["--recorder", "process"]
    summary = _recorded_bringup(bag, "--duration", "5", *extra)
    assert summary["recorder"] == recorder, summary.get("recorder")
    if recorder == "tap":
        assert summary["tap"]["dropped"] == 0 and summary["tap"]["published"] > 0, summary["tap"]
    else:  # the publishers outlived the recorder's acknowledgements (without: the bag lost its last 0.2-1.5 s)
        assert summary["recorder_drain"]["unacked"] == [], summary["recorder_drain"]
    assert check_bag(bag) == []
    metrics = A.run_metrics(A.load_run(bag))
    want = summary["metrics"]
    assert abs(metrics["samples"] - want["samples"]) <= 0.02 * want["samples"], (metrics["samples"], want["samples"])
    assert metrics["rmse_free_N"] == pytest.approx(want["rmse_free_N"], rel=0.05, abs=0.05)



@pytest.mark.parametrize("cols, want", [
    ({"wrench.force.x": np.array([1.0, 2.0])}, [1.0, 2.0]),                 # WrenchStamped
    ({"force.x": np.array([3.0])}, [3.0]),                                  # Wrench
    ({"data": np.array([[4.0, 9.0], [5.0, 9.0]])}, [4.0, 5.0]),             # Float64MultiArray, axis 0
    ({"linear.x": np.array([1.0])}, None),                                  # a twist is no wrench
])
def test_wrench_columns_of_every_driver_type(cols: dict, want: list | None) -> None:
    got = A._wrench(cols, 0)
    assert (got is None) if want is None else got.tolist() == want


@pytest.mark.parametrize("cols, want", [
    ({"linear.x": np.array([0.5])}, [0.5]),                                 # Twist
    ({"twist.linear.x": np.array([0.25])}, [0.25]),                         # TwistStamped
    ({"wrench.force.x": np.array([1.0])}, None),
])
def test_twist_columns_of_both_types(cols: dict, want: list | None) -> None:
    got = A._twist(cols, 0)
    assert (got is None) if want is None else got.tolist() == want
