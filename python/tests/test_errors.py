"""Refusals: the same message as the CLI's, word for word, and its parts as attributes."""

from __future__ import annotations

import pytest

import flotilla
from conftest import PAPER, SCENARIOS, check_message

TEXT = PAPER.read_text()

#: Scenario files the CLI refuses, each for another reason (and through another path of the
#: loader: the TOML parser, serde, validation, the finite check, the reader).
BAD = {
    "syntax": TEXT.replace("k_f = 1.0", "k_f = = 1.0"),
    "unknown_key": TEXT.replace("k_f = 1.0", "k_ff = 1.0"),
    "wrong_type": TEXT.replace("k_f = 1.0", 'k_f = "fast"'),
    "negative_gain": TEXT.replace("k_f = 1.0", "k_f = -1.0"),
    "short_pose": TEXT.replace("pose = [1.45, -0.15, 1.77]", "pose = [1.45, -0.15]"),
    "non_finite": TEXT.replace("k_w = 0.1", "k_w = nan"),
    "missing_section": TEXT.replace("[controller]", "[controler]"),
    "bad_leader": TEXT.replace("robot = 1\n", "robot = 7\n"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_refusal_is_the_cli_s(case, cli, tmp_path):
    f = tmp_path / f"{case}.toml"
    f.write_text(BAD[case])
    code, message = check_message(cli, f)
    assert code == 2
    with pytest.raises(flotilla.ScenarioError) as e:
        flotilla.load(f)
    assert str(e.value) == message
    assert isinstance(e.value, ValueError)
    assert e.value.file == str(f)
    assert message.endswith(e.value.reason)
    if e.value.field is not None:
        # `FILE: FIELD (line L, column C): REASON` as the CLI prints it
        place = f" (line {e.value.line}, column {e.value.column})" if e.value.line else ""
        assert message == f"{f}: {e.value.field}{place}: {e.value.reason}"
    # the same text given as text, named as the file: the same refusal
    with pytest.raises(flotilla.ScenarioError) as t:
        flotilla.load(BAD[case], name=str(f))
    assert str(t.value) == message


def test_the_parts_of_a_refusal_place_it_in_the_file(tmp_path):
    f = tmp_path / "negative_gain.toml"
    f.write_text(BAD["negative_gain"])
    with pytest.raises(flotilla.ScenarioError) as e:
        flotilla.load(f)
    err = e.value
    assert err.field == "controller.k_f"
    lines = BAD["negative_gain"].splitlines()
    # the value -1.0, on its line
    assert lines[err.line - 1].startswith("k_f = -1.0")
    assert err.column == len("k_f = ") + 1
    assert err.reason == "is -1; it must be > 0"


def test_a_syntax_error_has_its_line_and_column(tmp_path, cli):
    f = tmp_path / "syntax.toml"
    f.write_text(BAD["syntax"])
    with pytest.raises(flotilla.ScenarioError) as e:
        flotilla.load(f)
    lines = BAD["syntax"].splitlines()
    assert e.value.field is None
    assert "k_f = = 1.0" in lines[e.value.line - 1]
    assert e.value.column is not None


def test_a_file_that_cannot_be_read(tmp_path, cli):
    missing = tmp_path / "nowhere.toml"
    code, message = check_message(cli, missing)
    assert code == 2
    with pytest.raises(flotilla.ScenarioError) as e:
        flotilla.load(missing)
    assert str(e.value) == message
    assert (e.value.field, e.value.line, e.value.column) == (None, None, None)
    # not UTF-8: the byte, its offset, line and column
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(TEXT.encode() + b"# caf\xe9\n")
    code, message = check_message(cli, bad)
    with pytest.raises(flotilla.ScenarioError) as e:
        flotilla.load(bad)
    assert (code, str(e.value)) == (2, message)


def test_an_overridden_value_is_refused_as_the_file_s_naming_its_path(tmp_path):
    f = tmp_path / "negative_gain.toml"
    f.write_text(BAD["negative_gain"])
    with pytest.raises(flotilla.ScenarioError) as in_file:
        flotilla.load(f)
    with pytest.raises(flotilla.ScenarioError) as by_path:
        flotilla.load(PAPER, overrides={"controller.k_f": -1.0})
    e = by_path.value
    assert (e.field, e.reason) == (in_file.value.field, in_file.value.reason)
    # the value is not in the file: no place in it
    assert (e.line, e.column) == (None, None)
    assert str(e) == f"{PAPER}: controller.k_f: is -1; it must be > 0"


@pytest.mark.parametrize(
    "path, value, reason",
    [
        ("robots[3].pose", [0.0, 0.0, 0.0], "`robots[3]` does not exist: the scenario has 3 entries (robots[0] to robots[2])"),
        ("controller.k_ff", 2.0, "unknown field `k_ff`"),
        ("controller..k_f", 2.0, "is not a field path"),
        ("controller.k_f", "fast", "invalid type"),
        ("robots[1].pose", [1.0, float("nan"), 0.0], "not a finite number"),
    ],
)
def test_a_bad_path_or_value_names_the_field(path, value, reason):
    with pytest.raises(flotilla.ScenarioError) as e:
        flotilla.load(PAPER, overrides={path: value})
    assert e.value.field.startswith(path)
    assert e.value.line is None
    assert reason in e.value.reason


def test_a_refusal_elsewhere_keeps_its_place_with_overrides(tmp_path):
    f = tmp_path / "negative_gain.toml"
    f.write_text(BAD["negative_gain"])
    with pytest.raises(flotilla.ScenarioError) as plain:
        flotilla.load(f)
    with pytest.raises(flotilla.ScenarioError) as with_override:
        flotilla.load(f, overrides={"controller.k_d": 50.0})
    assert str(with_override.value) == str(plain.value)
    assert with_override.value.line == plain.value.line


def test_every_shipped_scenario_loads():
    for f in sorted(SCENARIOS.glob("*.toml")):
        sc = flotilla.load(f)
        assert sc.robots >= 1, f


def test_values_of_every_python_type_are_taken():
    import numpy as np

    sc = flotilla.load(PAPER, overrides={
        "robots[2].pose": np.array([1.1, -0.6, 1.5]),
        "controller.k_f": np.float64(2.0),
        "adaptation.gamma": 20,
        "robot.shape": {"kind": "disc", "radius_m": 0.1},
        "name": "renamed",
    })
    assert sc.name == "renamed"
    with pytest.raises(TypeError, match="a field takes a bool, int, float, str, list or dict"):
        flotilla.load(PAPER, overrides={"controller.k_f": object()})


def test_text_beyond_the_file_limit_is_refused_before_it_is_parsed():
    """Issue 34, item 6: `flotilla.load(text)` is held to the CLI's 8 MiB file limit (54 MB
    aborted the process on an allocation failure), and so is a scenario with its overrides
    written in (a million robots took 31 s and 4.7 GB before "at most 100000")."""
    text = PAPER.read_text()
    with pytest.raises(flotilla.ScenarioError, match="holds more than 8388608 bytes"):
        flotilla.load(text + "\n# " + "x" * (8 << 20) + "\n")
    with pytest.raises(flotilla.ScenarioError, match="with the fields set by path written in, it holds more than 8388608 bytes"):
        flotilla.load(text, overrides={"robots": [{"pose": [float(i), 0.0, 0.0]} for i in range(1_000_000)]})


def test_only_the_step_of_the_plant_that_runs_is_budgeted(tmp_path):
    # issue 34, item 2: a physics step of 1e-12 s is Rapier's alone; the kinematic plant does
    # not take it, so it runs, and the physics plant is refused through every door, as the CLI
    # refuses it
    sc = flotilla.load(PAPER, overrides={
        "simulation.duration_secs": 1.0,
        "physics.dt_secs": 1e-12,
    })
    r = flotilla.run(sc, "kinematic")
    assert r.status == "completed"
    flotilla.Simulation(sc, "kinematic", law_kind="velocity").close()
    for door in (
        lambda: flotilla.run(sc, "physics"),
        lambda: flotilla.Simulation(sc, "physics"),
        lambda: flotilla.compare(sc, ["ideal", "physics"], tmp_path / "cmp"),
    ):
        with pytest.raises(flotilla.ScenarioError) as e:
            door()
        assert e.value.field == "physics.dt_secs"
        assert (e.value.line, e.value.column) == (None, None)
        assert "gives 1.000e12 steps for 1 s; at most 2e9 steps are accepted" in e.value.reason
    assert not (tmp_path / "cmp").exists()
