"""flotilla.run gives the CLI's numbers: trajectory.csv and metrics.json, to the bit."""

from __future__ import annotations

import os
import subprocess
import threading
import time

import numpy as np
import pytest

import flotilla
from conftest import DURATION_SECS, PAPER, read_metrics, read_trajectory


@pytest.fixture(scope="module")
def paper():
    return flotilla.load(PAPER, overrides={"simulation.duration_secs": DURATION_SECS})


@pytest.fixture(scope="module")
def runs(paper):
    return {p: flotilla.run(paper, plant=p) for p in flotilla.PLANTS}


def test_the_scenario_is_the_file_shortened(paper):
    assert paper.name == "paper_circle"
    assert paper.kind == "unicycle"
    assert (paper.robots, paper.parameters) == (3, 3)
    assert paper.duration_secs == DURATION_SECS
    assert paper.samples == 21  # output every 1 s, t = 0 included
    assert paper.leader_robots == [0, 1]


@pytest.mark.parametrize("plant", flotilla.PLANTS)
def test_arrays_are_the_cli_trajectory_to_the_bit(plant, runs, cli_runs):
    r = runs[plant]
    header, rows = read_trajectory(cli_runs(plant))
    assert r.columns() == header
    assert r.t.shape == (21,)
    assert r.poses.shape == (21, 3, 3)
    assert r.velocities.shape == (21, 3, 2)
    assert r.estimates.shape == (21, 3, 3)
    assert r.forces.shape == (21, 3, 2)
    expected = np.array(rows)
    assert expected.shape == (21 * 3, 10)
    # exact: the CSV's numbers are the shortest text that reads back to the same f64
    assert np.array_equal(r.table(), expected)
    # the array views themselves, against the file's columns
    assert np.array_equal(r.t, expected[::3, 0])
    for i in range(3):
        mine = expected[i::3]
        assert np.array_equal(r.poses[:, i, :], mine[:, 2:5])
        assert np.array_equal(r.velocities[:, i, :], mine[:, 5:7])
        assert np.array_equal(r.estimates[:, i, :], mine[:, 7:10])
    # the robots moved; the estimates adapted (the kinematic plant has no mass to estimate)
    assert not np.array_equal(r.poses[0], r.poses[-1])
    assert np.array_equal(r.estimates[0], r.estimates[-1]) == (plant == "kinematic")


@pytest.mark.parametrize("plant", flotilla.PLANTS)
def test_metrics_are_metrics_json(plant, runs, cli_runs):
    r = runs[plant]
    cli = read_metrics(cli_runs(plant))
    mine = dict(r.metrics)
    assert mine.keys() == cli.keys()
    # wall time is the only figure that differs between two runs
    assert mine.pop("wall_time_secs") > 0
    cli.pop("wall_time_secs")
    assert mine == cli
    assert r.status == cli["status"] == "completed"
    assert r.completed and r.error is None


def test_forces_are_the_applied_ones(runs):
    # the physics plant reports the saturated force of the last control period; the ideal plant
    # the law's command; the kinematic plant applies none and shows the command
    for r in runs.values():
        assert np.isfinite(r.forces).all()
    assert np.abs(runs["ideal"].forces).max() > 0
    assert not np.array_equal(runs["ideal"].forces, runs["physics"].forces)
    # the kinematic law asks for velocities, not forces
    assert not runs["kinematic"].forces.any()


def test_to_pandas_is_trajectory_csv(runs, cli_runs):
    pd = pytest.importorskip("pandas")
    for plant in ("ideal", "physics"):
        df = runs[plant].to_pandas()
        # parsed by Python's float (exact whatever pandas' own parser does), robot as int64
        header, rows = read_trajectory(cli_runs(plant))
        csv = pd.DataFrame(rows, columns=header).astype({"robot": "int64"})
        pd.testing.assert_frame_equal(df, csv, check_exact=True)
        assert list(pd.read_csv(cli_runs(plant) / "trajectory.csv").columns) == list(df.columns)


def test_runs_on_several_threads_give_the_same_numbers(paper, runs):
    # the GIL is released during a run: threads run at once and give the same bits
    out = {}

    def go(k, plant):
        out[k] = flotilla.run(paper, plant=plant)

    threads = [threading.Thread(target=go, args=(k, p)) for k, p in enumerate(["ideal", "physics", "ideal"])]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert np.array_equal(out[0].poses, runs["ideal"].poses)
    assert np.array_equal(out[2].poses, runs["ideal"].poses)
    assert np.array_equal(out[1].poses, runs["physics"].poses)


def os_threads() -> int:
    return len(os.listdir("/proc/self/task"))


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="counts threads through /proc")
def test_runs_and_simulations_on_threads_of_their_own_leave_no_threads_behind(paper):
    """Only the main thread gets a rayon pool of its own (kept for the process): a run on a
    new thread, or a Simulation, uses the global pool, so twenty of them leave no pool and no
    thread behind (the global pool's threads are started by the first)."""
    def one():
        flotilla.run(paper, plant="ideal")
        with flotilla.Simulation(paper, "physics") as sim:
            sim.step(np.zeros((3, 2)))

    t = threading.Thread(target=one)
    t.start()
    t.join()
    before = os_threads()
    for _ in range(20):
        t = threading.Thread(target=one)
        t.start()
        t.join()
    time.sleep(0.2)  # a Simulation's own thread ends after close()
    assert os_threads() <= before


def test_an_unknown_plant_is_refused(paper):
    with pytest.raises(ValueError, match="unknown plant `rapier`: the plants are ideal, physics and kinematic"):
        flotilla.run(paper, plant="rapier")


def test_overrides_change_the_run_as_the_file_would(paper, tmp_path):
    # k_f = 2 by path, and the same value written into the file: the same run, to the bit
    by_path = flotilla.load(PAPER, overrides={"simulation.duration_secs": 5, "controller.k_f": 2.0})
    text = PAPER.read_text().replace("k_f = 1.0", "k_f = 2.0").replace("duration_secs = 600.0", "duration_secs = 5.0")
    f = tmp_path / "paper_circle.toml"
    f.write_text(text)
    written = flotilla.load(f)
    a, b = flotilla.run(by_path), flotilla.run(written)
    assert np.array_equal(a.poses, b.poses)
    shorter = flotilla.run(paper.with_overrides({"simulation.duration_secs": 5}))
    assert shorter.t.shape == (6,)
    assert not np.array_equal(a.poses, shorter.poses)


def test_a_run_that_stops_early_is_returned_with_its_reason(cli, tmp_path):
    # k_d huge and a coarse step: RK4 diverges; the CLI says the same reason (exit 1)
    import subprocess

    ov = {"simulation.duration_secs": 20.0, "simulation.dt_secs": 0.1, "controller.k_d": 1.0e5}
    r = flotilla.run(flotilla.load(PAPER, overrides=ov))
    assert not r.completed
    assert r.status.startswith("stopped: ")
    assert r.metrics["status"] == r.status
    text = PAPER.read_text().replace("k_d = 100.0", "k_d = 100000.0").replace("dt_secs = 0.001", "dt_secs = 0.1")
    f = tmp_path / "paper_circle.toml"
    f.write_text(text)
    p = subprocess.run([str(cli), "run", str(f), "--duration", "20", "--out", str(tmp_path / "out"), "--quiet"],
                       capture_output=True, text=True)
    assert p.returncode == 1
    assert p.stderr == f"error: the run stopped early: {r.error}; the files hold everything up to that point\n"
    header, rows = read_trajectory(tmp_path / "out")
    assert np.array_equal(r.table(), np.array(rows).reshape(-1, len(header)))


@pytest.mark.skipif(not flotilla.has_rerun(), reason="built without the rerun feature")
@pytest.mark.parametrize("plant", ["ideal", "physics"])
def test_a_rerun_recording_holds_what_the_clis_holds(plant, cli, tmp_path):
    """The recording of `run(..., rerun=)` holds, entity by entity, the rows of the CLI's
    `--rerun-save` for the same run: the world, every plot, the blueprint's entities; and it
    appears whole (no `.partial` left)."""
    secs = 3
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": secs})
    rrd = tmp_path / "rec" / "paper.rrd"
    r = flotilla.run(sc, plant=plant, rerun=rrd)
    assert r.completed
    assert not (tmp_path / "rec" / "paper.rrd.partial").exists()
    theirs = tmp_path / "cli.rrd"
    subprocess.run(
        [str(cli), "run", str(PAPER), "--plant", plant, "--duration", str(secs), "--out",
         str(tmp_path / "out"), "--quiet", "--rerun-save", str(theirs)],
        check=True, capture_output=True, text=True,
    )
    ours, cli_has = flotilla.recording_contents(rrd), flotilla.recording_contents(theirs)
    assert ours == cli_has
    # and what it holds is the run: one row per output time of every robot's body, heading,
    # trail and force, and of each leader's tracking error
    assert r.t.size == secs + 1
    for i in range(3):
        for part in ("shape", "heading", "trail", "force"):
            assert ours[f"/world/robots/{i}/{part}"] == (r.t.size, 0), part
    for k in range(2):
        assert ours[f"/plots/tracking_error/{k}"][0] == r.t.size


@pytest.mark.skipif(not flotilla.has_rerun(), reason="built without the rerun feature")
def test_a_recording_that_is_not_one_is_refused(tmp_path):
    bad = tmp_path / "not.rrd"
    bad.write_text("hello")
    with pytest.raises(OSError, match="not.rrd: holds no recording"):
        flotilla.recording_contents(bad)
    with pytest.raises(OSError, match="missing.rrd"):
        flotilla.recording_contents(tmp_path / "missing.rrd")
