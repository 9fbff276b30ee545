"""ROS-free parameter specifications (lff_common.paramspec): kinds, validation, resolve, README tables."""

from __future__ import annotations

import math

import pytest

from lff_common.paramspec import ParamSpec, ParamValueError, markdown_table, resolve, validate_value

GAIN = ParamSpec("gain.alpha_max", 1.4, "Maximum gain", "1", 0.0, 10.0)
COUNT = ParamSpec("n_dof", 1, "Degrees of freedom", "", 1, 6, read_only=True)
FLAG = ParamSpec("bilateral.channel_tdpa", True, "Channel PC on")
METHOD = ParamSpec("passivity.method", "tdpa", "Gain-port PC", choices=("none", "full", "model_based", "tdpa"))
TOPICS = ParamSpec("forward.topics", ["/a", "/b"], "Topics", read_only=True)
GAINS = ParamSpec("gains", [1.0, 2.0], "Gains")
IDS = ParamSpec("ids", [1, 2], "Ids")
SPECS = [GAIN, COUNT, FLAG, METHOD, TOPICS, GAINS, IDS]


@pytest.mark.parametrize(
    "spec, kind",
    [(GAIN, "double"), (COUNT, "int"), (FLAG, "bool"), (METHOD, "string"), (TOPICS, "string_array"),
     (GAINS, "double_array"), (IDS, "integer_array"), (ParamSpec("mixed", [1, 2.5], "x"), "double_array")],
)
def test_kind(spec, kind) -> None:
    assert spec.kind == kind


@pytest.mark.parametrize(
    "spec, value, expected",
    [
        (GAIN, 2.0, 2.0),
        (GAIN, 2, 2.0),  # an int where a double is expected is coerced
        (GAIN, "1e-5", 1e-5),  # YAML 1.1 reads 1e-5 as a string; rcl reads a double
        (GAIN, 0.0, 0.0),  # the range is inclusive
        (GAIN, 10.0, 10.0),
        (COUNT, 6, 6),
        (COUNT, 3.0, 3),  # an integral float is an int
        (COUNT, "4", 4),
        (FLAG, False, False),
        (METHOD, "model_based", "model_based"),
        (TOPICS, ("/x",), ["/x"]),
        (GAINS, [1, 2.5], [1.0, 2.5]),
        (IDS, [3.0, 4], [3, 4]),
    ],
)
def test_validate_accepts_and_coerces(spec, value, expected) -> None:
    got = validate_value(spec, value)
    assert got == expected
    assert type(got) is type(expected)


@pytest.mark.parametrize(
    "spec, value, reason",
    [
        (GAIN, -0.1, "below the minimum"),
        (GAIN, 10.5, "above the maximum"),
        (GAIN, float("nan"), "finite"),
        (GAIN, float("inf"), "finite"),
        (GAIN, "abc", "expected a number"),
        (GAIN, True, "expected a number"),  # a bool is not a number here
        (GAIN, None, "expected a number"),
        (COUNT, 2.5, "expected an integer"),
        (COUNT, 0, "below the minimum"),
        (FLAG, 1, "expected a bool"),
        (FLAG, "true", "expected a bool"),
        (METHOD, "magic", "not one of"),
        (METHOD, 3, "expected a string"),
        (TOPICS, "/a", "expected a list"),
        (TOPICS, ["/a", 3], "list of strings"),
        (GAINS, [1.0, float("nan")], "finite numbers"),
        (GAINS, [1.0, True], "finite numbers"),
        (GAINS, [1.0, "x"], "finite numbers"),
    ],
)
def test_validate_rejects_with_a_reason(spec, value, reason) -> None:
    with pytest.raises(ParamValueError, match=reason):
        validate_value(spec, value)


def test_resolve_defaults_and_overrides() -> None:
    values = resolve(SPECS, {"gain.alpha_max": 0.7, "n_dof": 6})
    assert values["gain.alpha_max"] == 0.7 and values["n_dof"] == 6
    assert values["passivity.method"] == "tdpa"  # untouched default
    assert set(values) == {s.name for s in SPECS}


def test_resolve_unknown_key_strict_with_hint_and_lenient() -> None:
    with pytest.raises(ParamValueError, match=r"unknown parameter 'alpha_max' \(did you mean 'gain.alpha_max'\?\)"):
        resolve(SPECS, {"alpha_max": 1.0})
    with pytest.raises(ParamValueError, match="unknown parameter 'zzz'$"):
        resolve(SPECS, {"zzz": 1.0})
    assert "zzz" not in resolve(SPECS, {"zzz": 1.0}, strict=False)


def test_resolve_validates_overrides() -> None:
    with pytest.raises(ParamValueError, match="above the maximum"):
        resolve(SPECS, {"gain.alpha_max": 11.0})


def test_full_description_and_markdown_table() -> None:
    assert GAIN.full_description() == "Maximum gain [1]."
    assert METHOD.full_description() == "Gain-port PC. One of: none, full, model_based, tdpa."
    table = markdown_table([GAIN, COUNT, METHOD, TOPICS, ParamSpec("lo", 1.0, "Only a lower bound", "m", min=0.5)])
    rows = table.splitlines()
    assert rows[0] == "| name | type | unit | default | range | live | description |"
    assert rows[2] == "| `gain.alpha_max` | double | 1 | `1.4` | 0 .. 10 | yes | Maximum gain |"
    assert rows[3] == "| `n_dof` | int |  | `1` | 1 .. 6 | no | Degrees of freedom |"
    assert "none / full / model_based / tdpa" in rows[4]
    assert "`[/a, /b]`" in rows[5]
    assert "0.5 .. inf" in rows[6]
    assert len(rows) == 7


def test_every_project_spec_default_validates() -> None:
    """The project's own tables: every default passes its own validation, names are unique per node."""
    from lff_bringup.config import NODE_SPECS

    for node, specs in NODE_SPECS.items():
        names = [s.name for s in specs]
        assert len(names) == len(set(names)), node
        for s in specs:
            got = validate_value(s, s.default)
            if isinstance(got, float):
                assert math.isfinite(got)
            assert s.description, f"{node}.{s.name} has no description"


def test_integer_array_rejects_non_integral_numbers() -> None:
    # as the scalar int kind: 3.5 is refused with the reason, not truncated to 3
    with pytest.raises(ParamValueError, match="expected a list of integers, got 3.5"):
        validate_value(IDS, [1, 3.5])
    assert validate_value(IDS, [1, 3.0]) == [1, 3]
