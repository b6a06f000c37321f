"""flotilla.study: the tables of `flotilla study`, as DataFrames equal to its CSV files."""

from __future__ import annotations

import subprocess

import pytest

import flotilla
from conftest import SCENARIOS

pd = pytest.importorskip("pandas")

#: Two gains, two plants, 5 s each: a study of four runs that takes a second.
STUDY = f"""
name = "tiny"
scenario = "{SCENARIOS / 'paper_circle.toml'}"
plants = ["ideal", "physics"]
seed = 1

[set]
"simulation.duration_secs" = 5.0

[[axes]]
path = "controller.k_f"
name = "k_f"
values = [1.0, 2.0]
"""
AXIS = "k_f"


def _timeless(df):
    """Without wall time (columns, or rows of the summary's metric), the only figures that
    differ between two runs."""
    df = df.drop(columns=[c for c in df.columns if "wall_time" in c])
    if "metric" in df.columns:
        df = df[~df["metric"].astype(str).str.contains("wall_time")].reset_index(drop=True)
    return df


def test_the_tables_are_the_cli_s(cli, tmp_path):
    f = tmp_path / "tiny.toml"
    f.write_text(STUDY)
    subprocess.run([str(cli), "study", str(f), "--out", str(tmp_path / "cli"), "--jobs", "1"],
                   check=True, capture_output=True, text=True)
    cli_runs = pd.read_csv(tmp_path / "cli" / "runs.csv")
    cli_summary = pd.read_csv(tmp_path / "cli" / "summary.csv")
    r = flotilla.study(f, jobs=1)
    assert r.failed == 0 and r.folder is None
    assert len(r.runs) == len(cli_runs) == 4
    assert list(r.runs.columns) == list(cli_runs.columns)
    pd.testing.assert_frame_equal(_timeless(r.runs), _timeless(cli_runs), check_exact=True)
    pd.testing.assert_frame_equal(_timeless(r.summary), _timeless(cli_summary), check_exact=True)
    # one row per run and plant, the axis' value in its own column
    assert sorted(r.runs[AXIS].tolist()) == [1.0, 1.0, 2.0, 2.0]


def test_a_study_given_as_text_and_kept_in_a_folder(tmp_path):
    r = flotilla.study(STUDY, jobs=2, out=tmp_path / "kept")
    assert r.folder == str(tmp_path / "kept")
    assert (tmp_path / "kept" / "runs.csv").is_file()
    assert len(r.runs) == 4


def test_a_refused_study_says_why():
    with pytest.raises(ValueError, match="controller.k_ff"):
        flotilla.study(STUDY.replace("controller.k_f", "controller.k_ff"), jobs=1)
