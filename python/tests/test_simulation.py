"""flotilla.Simulation: a run stepped from Python gives the numbers of the same law run as a
callable (the commands of each step held over it), on both plants; and its edges."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

import flotilla
from conftest import PAPER
from test_law import PaperLaw


@pytest.mark.parametrize("plant", ["ideal", "physics"])
def test_a_stepped_paper_law_tracks_and_its_result_is_a_run(plant):
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": 30.0})
    law = PaperLaw(PAPER)
    sim = flotilla.Simulation(sc, plant)
    views = sim.observe()
    assert sim.t == 0.0 and sim.steps == 0 and not sim.done
    assert views["position"].shape == (3, 2)
    while views is not None:
        views = sim.step(law(views))
    assert sim.done and sim.observe() is None
    dt = sc.dt_secs if plant == "ideal" else sc.physics_dt_secs
    assert sim.steps == round(30.0 / dt)
    r = sim.result()
    assert r.completed, r.error
    assert r.t[-1] == 30.0 and r.poses.shape == (31, 3, 3)
    assert r.law_calls == sim.steps
    # the paper's law held over 1 ms steps is the paper's law to within what the hold costs
    ref = flotilla.run(sc, plant)
    dev = np.abs(r.poses[:, :, :2] - ref.poses[:, :, :2]).max()
    assert dev < 1e-3, f"{plant}: {dev:e} m"
    assert max(r.metrics["tracking_error_final"]) < 0.05
    # on physics the control holds its command over the period anyway: the same run
    if plant == "physics":
        assert dev < 1e-9, dev
    # asked again, the same result
    assert (sim.result().poses == r.poses).all()


def test_close_ends_the_run_where_it_is():
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": 10.0})
    with flotilla.Simulation(sc, "physics") as sim:
        for _ in range(2500):
            sim.step(np.zeros((3, 2)))
        assert abs(sim.t - 2.5) < 1e-9
    assert sim.done
    r = sim.result()
    assert not r.completed and "closed" in r.error
    assert r.t[-1] == 2.0  # the samples up to there
    with pytest.raises(ValueError, match="the run is over"):
        sim.step(np.zeros((3, 2)))


def test_a_wrong_command_leaves_the_step_untaken():
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": 1.0})
    sim = flotilla.Simulation(sc, "ideal")
    with pytest.raises(ValueError, match=r'"force" has shape \(2, 2\); it must be \(3, 2\)'):
        sim.step(np.zeros((2, 2)))
    assert sim.steps == 0 and sim.t == 0.0
    sim.step(np.zeros((3, 2)))
    assert sim.steps == 1 and abs(sim.t - sc.dt_secs) < 1e-15
    sim.close()


def test_velocity_commands_and_refusals():
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": 2.0})
    sim = flotilla.Simulation(sc, "physics", law_kind="velocity")
    v = sim.observe()
    # drive every robot forward at 5 cm/s through the adaptive layer
    while v is not None:
        v = sim.step({"speed": np.full(3, 0.05), "turn_rate": np.zeros(3)})
    r = sim.result()
    assert r.completed
    assert np.allclose(r.velocities[-1, :, 0], 0.05, atol=5e-3)
    with pytest.raises(ValueError, match="unknown plant|plant"):
        flotilla.Simulation(sc, "rapier")


@pytest.mark.parametrize("integrator", ["rk4", "dopri5"])
def test_a_stepped_run_is_the_run_of_the_same_commands_held(integrator):
    """Issue 33: `Simulation` is the Rust `sim::Simulation`, so error-controlled integrators
    step too (one accepted step at a time), and commands that do not depend on the state give
    `flotilla.run`'s numbers to the bit: a law of constant wheel speeds, given as a callable
    and stepped."""
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": 3.0, "simulation.integrator": integrator})
    speeds = {"speed": np.array([0.05, 0.04, 0.03]), "turn_rate": np.array([0.1, 0.0, -0.2])}
    ref = flotilla.run(sc, "ideal", law=lambda v: speeds, law_kind="velocity")
    assert ref.completed, ref.error
    with flotilla.Simulation(sc, "ideal", law_kind="velocity") as sim:
        v = sim.observe()
        while v is not None:
            v = sim.step(speeds)
        r = sim.result()
    assert r.completed, r.error
    if integrator == "rk4":
        assert sim.steps == 3000
    else:
        assert 0 < sim.steps < 3000  # its own steps
    for name in ("t", "poses", "velocities", "estimates", "forces"):
        assert (getattr(r, name) == getattr(ref, name)).all(), name


def test_a_stepped_run_senses_within_its_radius():
    """`Simulation(..., sensing_radius=R)` gives the sensed entries in `observe()` as `run` gives
    them to a law: the paper's three robots start within 0.5 m of each other, so each senses
    the two others, with the distance between their discs."""
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": 1.0})
    with flotilla.Simulation(sc, "physics", law_kind="velocity", sensing_radius=0.5) as sim:
        v = sim.observe()
        p = v["position"]
        pairs = sorted(zip(v["sensed_robot"].tolist(), v["sensed_index"].tolist()))
        assert pairs == [(i, j) for i in range(3) for j in range(3) if i != j]
        assert not v["sensed_is_obstacle"].any()
        z = p[v["sensed_robot"]] - p[v["sensed_index"]]
        assert (v["sensed_relative_position"] == z).all()
        # the paper's robots are discs of 0.125 m centred on the centre of mass, d_c ahead of
        # the axle point p along the heading: the distance is between those centres, less
        # both radii
        doc = tomllib.loads(PAPER.read_text())["robot"]
        c = p + doc["com_offset_m"] * v["facing"]
        gap = c[v["sensed_robot"]] - c[v["sensed_index"]]
        d = np.hypot(gap[:, 0], gap[:, 1]) - 2 * doc["shape"]["radius_m"]
        assert np.abs(d - v["sensed_distance"]).max() < 1e-12
        sim.step(np.zeros((3, 2)))


def test_a_simulation_may_be_stepped_and_dropped_on_another_thread():
    """The native object holds the Rust simulation behind a lock: made on one thread, stepped
    on another and dropped on a third, as a Python object may be (a pool of workers), with no
    panic and no warning."""
    import gc
    import threading

    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": 1.0})
    holder = [flotilla.Simulation(sc, "ideal")]
    seen = []

    def step():
        holder[0].step(np.zeros((3, 2)))
        seen.append(holder[0].steps)

    def drop():
        holder.clear()
        gc.collect()

    for f in (step, drop):
        t = threading.Thread(target=f)
        t.start()
        t.join()
    assert seen == [1]
