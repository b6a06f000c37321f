"""Shared fixtures: the repository, the CLI the tests compare against, its runs."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "assets" / "scenarios"
PAPER = SCENARIOS / "paper_circle.toml"
#: The runs compared with the CLI's: the paper scenario shortened (600 s takes minutes with
#: three plants, and 20 s already covers the transient, contacts aside).
DURATION_SECS = 20.0


def _cli() -> Path:
    given = os.environ.get("FLOTILLA_CLI")
    if given:
        return Path(given)
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    return target / "release" / "flotilla"


@pytest.fixture(scope="session")
def cli() -> Path:
    """The `flotilla` binary (FLOTILLA_CLI, else $CARGO_TARGET_DIR/release/flotilla): the
    reference every number here is compared with. Missing, the tests fail: build it with
    `cargo build --release` (.ci/python-test does)."""
    path = _cli()
    if not path.is_file():
        pytest.fail(f"the flotilla CLI is not at {path}: run `cargo build --release` or set FLOTILLA_CLI")
    return path


@pytest.fixture(scope="session")
def cli_runs(cli, tmp_path_factory):
    """`flotilla run paper_circle.toml --plant P --duration 20` into a folder, once per plant;
    returns a function plant -> folder."""
    done = {}

    def get(plant: str) -> Path:
        if plant not in done:
            out = tmp_path_factory.mktemp(f"cli-{plant}")
            subprocess.run(
                [str(cli), "run", str(PAPER), "--plant", plant, "--duration", str(DURATION_SECS),
                 "--out", str(out), "--quiet"],
                check=True, capture_output=True, text=True,
            )
            done[plant] = out
        return done[plant]

    return get


def read_metrics(folder: Path) -> dict:
    return json.loads((folder / "metrics.json").read_text())


def read_trajectory(folder: Path):
    """trajectory.csv: its header and its rows as floats, parsed by Python's float (exact)."""
    lines = (folder / "trajectory.csv").read_text().splitlines()
    header = lines[0].split(",")
    rows = [[float(x) for x in line.split(",")] for line in lines[1:]]
    return header, rows


def check_message(cli: Path, path: Path) -> tuple[int, str]:
    """`flotilla check PATH`: exit code and the message after `error: `."""
    p = subprocess.run([str(cli), "check", str(path)], capture_output=True, text=True)
    err = p.stderr
    assert err.startswith("error: ") or p.returncode == 0, err
    return p.returncode, err[len("error: "):].rstrip("\n")
