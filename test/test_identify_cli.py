"""``lff-identify`` on bags written from lockstep runs (``write_run_bag``, ROS-free): outputs, the YAML through
the real config loader, and clear errors for bad bags."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mcap")
pytest.importorskip("rosbags")

from lff_bringup.bag.analyze import write_run_bag  # noqa: E402
from lff_bringup.config import load_config_file, resolve_graph  # noqa: E402
from lff_bringup.offline.lockstep import run_lockstep  # noqa: E402
from lff_bringup.tuning.identify_cli import main, split_ros_args  # noqa: E402

DEVICE = {"device.mass": 8.0, "device.damping": 4.0, "device.coulomb": 3.0, "sensor.noise_std": 0.2, "sensor.bias": 0.6}


@pytest.fixture(scope="module")
def run() -> tuple[dict, dict]:
    values = resolve_graph({"master_device_sim": DEVICE})
    r = run_lockstep(values, duration_s=13.0)
    return r.series, values


def _bag(path: Path, series: dict, values: dict, n: int | None = None, **changes: np.ndarray) -> Path:
    s = {k: (v[:n] if n else v).copy() for k, v in series.items()}
    s.update(changes)
    return write_run_bag(path, s, values, compression="none")


def test_identify_writes_json_yaml_and_plot(run: tuple[dict, dict], tmp_path: Path, capsys) -> None:
    series, values = run
    bag = _bag(tmp_path / "bag", series, values)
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
    assert doc["segments"]["fit"] >= 2 and doc["validation"]["fit_percent"] > 90.0
    assert (out / "identify.png").stat().st_size > 10_000
    cfg = load_config_file(out / "identify.yaml")
    resolved = resolve_graph(cfg)  # the real loader accepts it (ranges, names)
    assert resolved["master_controller"]["passivity.model_mass"] == pytest.approx(8.0, rel=0.05)
    assert resolved["master_device_sim"]["device.damping"] == pytest.approx(4.0, rel=0.05)
    assert "mass_kg" in capsys.readouterr().out


def test_missing_topic_is_named(run: tuple[dict, dict], tmp_path: Path, capsys) -> None:
    series, values = run
    bag = _bag(tmp_path / "bag", series, values, n=3000)
    assert main([str(bag), "--out", str(tmp_path / "o"), "--ros-args", "-r", "/lff/master/state:=/elsewhere"]) == 2
    err = capsys.readouterr().err
    assert "/elsewhere" in err and "missing" in err and "/lff/slave/state" in err  # what is there, too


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
