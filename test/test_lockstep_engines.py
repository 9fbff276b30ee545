"""The compiled lockstep loop and the loop of the core objects' methods (what the nodes run) are the same
simulation: bit-identical series for every method, with noise, jitter, reordering, loss and spikes, 1 and
6 DoF."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from lff_bringup.config import resolve_graph
from lff_bringup.offline.experiment import case_values, load_cases
from lff_bringup.offline.lockstep import ENGINES, SERIES, run_lockstep

NOISY_LINK = {
    "master_device_sim": {"sensor.noise_std": 0.2, "sensor.bias": 0.5},
    "channel": {
        "forward.delay_s": 0.015, "forward.jitter_s": 0.004, "forward.reorder": True, "forward.loss": 0.1,
        "backward.delay_s": 0.015, "backward.jitter_s": 0.004, "backward.loss": 0.05,
        "backward.spike_period_s": 2.0, "backward.spike_duration_s": 0.2, "backward.spike_delay_s": 0.1,
    },
}


def _merge(*layers: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for layer in layers:
        for node, values in layer.items():
            out.setdefault(node, {}).update(values)
    return out


def _assert_same(a: Any, b: Any) -> None:
    for name in SERIES:
        np.testing.assert_array_equal(a.series[name], b.series[name], err_msg=name)
    assert repr(a.metrics) == repr(b.metrics)  # (repr: NaN, e.g. no contact phase in a short run, equals itself)


@pytest.mark.parametrize("case", ["fig4_const_nodelay", "fig5_const_delay", "fig12_varying_unpassivated",
                                  "fig13_model_based", "fig14_tdpa"])
def test_engines_agree_on_the_paper_cases(case: str) -> None:
    values = case_values({}, load_cases()[case], [])
    a, b = (run_lockstep(values, duration_s=4.0, engine=e) for e in ENGINES)
    _assert_same(a, b)
    assert np.any(a.series["f_h"] != 0.0)  # a run that did something


@pytest.mark.parametrize("method", ["none", "full", "model_based", "tdpa"])
@pytest.mark.parametrize("n_dof", [1, 6])
def test_engines_agree_with_noise_jitter_reordering_loss_and_spikes(method: str, n_dof: int) -> None:
    dims = {node: {"n_dof": n_dof} for node in ("master_controller", "master_device_sim", "slave")}
    values = resolve_graph(_merge(NOISY_LINK, dims, {"master_controller": {"passivity.method": method}}))
    a, b = (run_lockstep(values, duration_s=3.0, engine=e) for e in ENGINES)
    _assert_same(a, b)
    # the link really was noisy: packets reordered or lost, delays varied
    assert np.ptp(a.series["delay_forward"][500:]) > 0.005


def test_the_whole_trajectory_with_contact_agrees() -> None:
    values = case_values({}, load_cases()["fig14_tdpa"], [])
    a, b = (run_lockstep(values, engine=e) for e in ENGINES)
    _assert_same(a, b)
    assert a.metrics["peak_fe_N"] > 5.0  # it reached the wall


def test_unknown_engine_is_an_error() -> None:
    with pytest.raises(ValueError, match="engine"):
        run_lockstep(resolve_graph({}), duration_s=0.01, engine="fast")
