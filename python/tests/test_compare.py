"""flotilla.compare: the files of `flotilla compare --plants`, as a dict and DataFrames equal to
the CLI's, and its refusals."""

from __future__ import annotations

import json
import subprocess

import pytest

import flotilla
from conftest import PAPER

pd = pytest.importorskip("pandas")

SECS = 5.0


def _cli_compare(cli, out, plants):
    subprocess.run(
        [str(cli), "compare", str(PAPER), "--plants", ",".join(plants), "--duration", str(SECS),
         "--out", str(out)],
        check=True, capture_output=True, text=True,
    )


def _timeless(summary: dict) -> dict:
    """comparison.json without its wall times (the only figures two runs do not share)."""
    s = json.loads(json.dumps(summary))
    for m in s.values():  # each plant's metrics.json, by the plant's name
        if isinstance(m, dict):
            m.pop("wall_time_secs", None)
    return s


@pytest.mark.parametrize("plants", [("ideal", "physics"), ("ideal", "physics", "kinematic")])
def test_compare_equals_the_cli_files(cli, tmp_path, plants):
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": SECS})
    c = flotilla.compare(sc, plants, out=tmp_path / "py")
    _cli_compare(cli, tmp_path / "cli", plants)
    cli_json = json.loads((tmp_path / "cli" / "comparison.json").read_text())
    assert _timeless(c.summary) == _timeless(cli_json)
    pd.testing.assert_frame_equal(c.deviation, pd.read_csv(tmp_path / "cli" / "comparison.csv"))
    assert sorted(c.others) == sorted(plants[2:])
    for p, df in c.others.items():
        pd.testing.assert_frame_equal(df, pd.read_csv(tmp_path / "cli" / f"comparison_{p}.csv"))
    # the physics plant follows the ideal model's ODE (README, "Ideal vs physics")
    assert c.max_position_deviation_m < 1e-4
    assert c.folder == str(tmp_path / "py")


def test_compare_without_a_folder_leaves_nothing(tmp_path):
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": 2.0})
    c = flotilla.compare(sc, "ideal,kinematic")
    assert c.folder is None and c.plants == ("ideal", "kinematic")
    assert set(c.deviation.columns) == {"t", "robot", "position_deviation_m", "heading_deviation_rad"}
    assert len(c.deviation) == sc.samples * sc.robots


@pytest.mark.parametrize(
    "plants, says",
    [
        (("ideal",), "at least two"),
        (("ideal", "ideal"), "twice"),
        (("ideal", "rapier"), "rapier"),
    ],
)
def test_compare_refuses_bad_plants(plants, says):
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": 1.0})
    with pytest.raises(ValueError) as e:
        flotilla.compare(sc, plants)
    assert says in str(e.value)
