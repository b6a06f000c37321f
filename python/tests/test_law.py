"""Laws written in Python (issue 22, item 3): one vectorised call per evaluation, on both plants.

The reference test is the paper's unicycle law written here in numpy from the raw views
(relative positions, not the crate's pair terms), which must reproduce the built-in law to
within 1e-9 m over the whole 600 s paper run, on the ideal and the physics plant.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

import flotilla
from conftest import PAPER, SCENARIOS

FOLLOWER_TURN_DEADBAND = 1e-9  # control::FOLLOWER_TURN_DEADBAND


class PaperLaw:
    """The paper's unicycle law, Section 4 (36)-(39), (42)-(44), without neighbour velocities,
    vectorised over the formation. Every number is computed here from the raw view; the
    parameters are read from the scenario file."""

    def __init__(self, path):
        with open(path, "rb") as f:
            doc = tomllib.load(f)
        c = doc["controller"]
        self.k_d, self.k_f, self.k_w, self.k_r = c["k_d"], c["k_f"], c["k_w"], c["k_r"]
        self.b = doc["robot"]["half_track_m"]
        p = doc["potential"]
        self.a, self.rep = p["attraction"], p["repulsion"]
        d = doc["graph"]["spacing_m"]
        # J_ij = (a/2)|z|² + (bc/2) exp(−|z|²/c), c = d²/ln(b/a) (erratum 6)
        self.inv_width = 1.0 / (d * d / math.log(self.rep / self.a))

    def field(self, v, own_velocity):
        """g = ∇_{p_i} J and ġ along the robot's own motion, from the relative positions."""
        n = len(v["heading"])
        i, z = v["neighbour_robot"], v["relative_position"]
        zx, zy = z[:, 0], z[:, 1]
        be = self.rep * np.exp(-(zx * zx + zy * zy) * self.inv_width)
        k, q = self.a - be, 2.0 * be * self.inv_width
        qx, qy = q * zx, q * zy
        # each edge counted twice (erratum 5)
        terms = [2.0 * k * zx, 2.0 * k * zy, 2.0 * (k + qx * zx), 2.0 * (qx * zy), 2.0 * (k + qy * zy)]
        gx, gy, hxx, hxy, hyy = (np.bincount(i, weights=t, minlength=n) for t in terms)
        env_h = v["field_hessian"]
        g = v["field_gradient"] + np.stack([gx, gy], axis=1)
        hxx = env_h[:, 0, 0] + hxx
        hxy1, hxy2 = env_h[:, 0, 1] + hxy, env_h[:, 1, 0] + hxy
        hyy = env_h[:, 1, 1] + hyy
        g_dot_others = np.zeros((n, 2))
        lead = v["has_leader"]
        e = v["position"] - v["leader_position"]
        g = np.where(lead[:, None], g + 2.0 * e, g)
        hxx = np.where(lead, hxx + 2.0, hxx)
        hyy = np.where(lead, hyy + 2.0, hyy)
        g_dot_others = np.where(lead[:, None], g_dot_others - 2.0 * v["leader_velocity"], g_dot_others)
        ox, oy = own_velocity[:, 0], own_velocity[:, 1]
        g_dot = np.stack([hxx * ox + hxy1 * oy, hxy2 * ox + hyy * oy], axis=1) + g_dot_others
        return g, g_dot

    def __call__(self, v):
        h = v["facing"]
        hx, hy = h[:, 0], h[:, 1]
        nx, ny = -hy, hx
        w = v["turn_rate"]
        nu = v["nu"]
        u = 0.5 * (nu[:, 0] + nu[:, 1])
        g, g_dot = self.field(v, u[:, None] * h)
        gx, gy = g[:, 0], g[:, 1]
        e_f = gx * hx + gy * hy
        e_f_dot = (g_dot[:, 0] * hx + g_dot[:, 1] * hy) + w * (gx * nx + gy * ny)
        # leaders, (36)-(37) with erratum 3
        dpsi = v["leader_heading"] - v["heading"]
        sin_d, cos_d = np.sin(dpsi), np.cos(dpsi)
        dpsi_dot = v["leader_turn_rate"] - w
        ur, ur_dot = v["leader_speed"], v["leader_speed_rate"]
        lu_d = -self.k_f * e_f + ur * cos_d
        lu_d_dot = -self.k_f * e_f_dot + ur_dot * cos_d - ur * sin_d * dpsi_dot
        rel = v["leader_position"] - v["position"]
        e_bar = rel[:, 0] * nx + rel[:, 1] * ny
        rv = v["leader_velocity"]
        e_bar_dot = (rv[:, 0] * nx + rv[:, 1] * ny) - w * (rel[:, 0] * hx + rel[:, 1] * hy)
        lw_d = v["leader_turn_rate"] + self.k_r * ur * e_bar + self.k_w * sin_d
        lw_d_dot = (
            v["leader_turn_accel"]
            + self.k_r * (ur_dot * e_bar + ur * e_bar_dot)
            + self.k_w * cos_d * dpsi_dot
        )
        # followers, (38)-(39) with erratum 4
        fu_d, fu_d_dot = -self.k_f * e_f, -self.k_f * e_f_dot
        gn = np.sqrt(gx * gx + gy * gy)
        turns = gn >= FOLLOWER_TURN_DEADBAND
        safe = np.where(turns, gn, 1.0)
        g_n = gx * nx + gy * ny
        g_n_dot = (g_dot[:, 0] * nx + g_dot[:, 1] * ny) - w * e_f
        g_g_dot = gx * g_dot[:, 0] + gy * g_dot[:, 1]
        fw_d = np.where(turns, -self.k_w * g_n / safe, 0.0)
        fw_d_dot = np.where(turns, -self.k_w * (g_n_dot / safe - g_n * g_g_dot / (safe * safe * safe)), 0.0)
        lead = v["has_leader"]
        u_d, u_d_dot = np.where(lead, lu_d, fu_d), np.where(lead, lu_d_dot, fu_d_dot)
        w_d, w_d_dot = np.where(lead, lw_d, fw_d), np.where(lead, lw_d_dot, fw_d_dot)
        b = self.b
        nu_d = np.stack([u_d + b * w_d, u_d - b * w_d], axis=1)
        nd = np.stack([u_d_dot + b * w_d_dot, u_d_dot - b * w_d_dot], axis=1)
        s = nu - nu_d  # (42)
        y = np.empty((len(w), 2, 3))
        y[:, 0, 0], y[:, 0, 1], y[:, 0, 2] = nd[:, 0], nd[:, 1], w * nu_d[:, 1]
        y[:, 1, 0], y[:, 1, 1], y[:, 1, 2] = nd[:, 1], nd[:, 0], -w * nu_d[:, 0]
        th = v["theta_hat"]
        yth = np.stack(
            [y[:, r, 0] * th[:, 0] + y[:, r, 1] * th[:, 1] + y[:, r, 2] * th[:, 2] for r in (0, 1)], axis=1
        )
        return {"force": yth - self.k_d * s, "regressor": y, "s": s, "nu_d": nu_d, "grad": g}  # (44)


@pytest.mark.parametrize("plant", ["ideal", "physics"])
def test_the_papers_law_in_numpy_reproduces_the_built_in_one(plant):
    paper = flotilla.load(PAPER)
    assert paper.duration_secs == 600.0
    built_in = flotilla.run(paper, plant)
    law = PaperLaw(PAPER)
    mine = flotilla.run(paper, plant, law=law)
    assert built_in.completed and mine.completed, (built_in.error, mine.error)
    # one call per evaluation: RK4's four stages per 1 ms step, one per physics control period,
    # one per output sample
    per_s = {"ideal": 4000, "physics": round(1.0 / paper.physics_dt_secs)}[plant]
    assert mine.law_calls == per_s * 600 + paper.samples
    dev = np.abs(mine.poses[:, :, :2] - built_in.poses[:, :, :2]).max()
    assert dev < 1e-9, f"{plant}: {dev:e} m"
    est = np.abs(mine.estimates - built_in.estimates).max()
    assert est < 1e-6, f"{plant}: θ̂ {est:e}"
    # the paper's claims hold for the law from Python as well
    assert max(mine.metrics["tracking_error_final"]) < 0.05
    assert np.linalg.norm(mine.estimates, axis=2).max() <= 50.0 * (1 + 1e-12)


def consensus(v):
    """A distance-based velocity law: ṗ_d,i = −10 Σ_j (|z|² − d²) 2z, plus the leader's velocity and
    a pull to it for leaders."""
    n = len(v["heading"])
    z = v["relative_position"]
    r2 = (z * z).sum(axis=1)
    push = -20.0 * (r2 - 0.3**2)[:, None] * z
    vel = np.stack([np.bincount(v["neighbour_robot"], weights=push[:, k], minlength=n) for k in (0, 1)], axis=1)
    lead = v["has_leader"]
    vel[lead] += v["leader_velocity"][lead] - 2.0 * (v["position"][lead] - v["leader_position"][lead])
    return vel


@pytest.mark.parametrize("plant", ["ideal", "physics"])
def test_a_velocity_law_runs_through_the_adaptive_layer(plant):
    """A kinematic law in numpy, closed by (42)-(45) with (15)-(16) with the mass unknown:
    the formation's sides reach 0.3 m and θ̂ adapts."""
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": 60.0})
    r = flotilla.run(sc, plant, law=consensus, law_kind="velocity")
    assert r.completed, r.error
    p = r.poses[-1, :, :2]
    sides = [np.linalg.norm(p[i] - p[j]) for i, j in [(0, 1), (1, 2), (0, 2)]]
    assert max(abs(s - 0.3) for s in sides) < 0.01, sides
    assert np.abs(r.estimates[-1] - r.estimates[0]).max() > 1e-3
    # no potential given: the Lyapunov figure has no value, not a zero
    assert r.law_calls > 0


@pytest.mark.parametrize("plant", ["ideal", "physics"])
def test_a_numpy_velocity_laws_filter_starts_at_its_first_velocity(plant):
    """Issue 33: the adapter's filter starts at ξ(0) = ν_d(0), the law's first velocity, as for
    the same law in Rust. The paper's unicycles start at rest, so Y = 0 at t = 0 (ν̇_d = 0 and
    ω = 0) and the force is −K_D s = K_D ν_d(0), ν_d the wheel speeds of the look-ahead map
    (ℓ = 0.05 m). The filter started at 0, and the force was 310 N instead of 52 N."""
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": 1.0})
    doc = tomllib.loads(PAPER.read_text())
    k_d, b, ell = doc["controller"]["k_d"], doc["robot"]["half_track_m"], 0.05
    first = []

    def law(v):
        out = consensus(v)
        if not first:
            first.append((out.copy(), v["heading"].copy()))
        return out

    r = flotilla.run(sc, plant, law=law, law_kind="velocity")
    assert r.completed, r.error
    p_d, psi = first[0]
    assert (r.velocities[0] == 0.0).all()  # at rest
    u_d = np.cos(psi) * p_d[:, 0] + np.sin(psi) * p_d[:, 1]
    w_d = (-np.sin(psi) * p_d[:, 0] + np.cos(psi) * p_d[:, 1]) / ell
    nu_d = np.stack([u_d + b * w_d, u_d - b * w_d], axis=1)
    assert np.abs(nu_d).max() > 0.1  # the robots start away from their places
    np.testing.assert_allclose(r.forces[0], k_d * nu_d, rtol=1e-9, atol=1e-9)


def test_a_force_law_on_the_kinematic_plant_is_refused_naming_both():
    """Issue 33: the kinematic plant applies no force, so a force law (the default kind) was
    called 2,003 times, its forces ignored, and the run `completed` with no robot moved."""
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": 1.0})
    with pytest.raises(ValueError, match=r'law_kind="force" on plant="kinematic"'):
        flotilla.run(sc, "kinematic", law=lambda v: np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r'law_kind="force" on plant="kinematic"'):
        flotilla.Simulation(sc, "kinematic")
    # a velocity law is what the kinematic plant takes
    assert flotilla.run(sc, "kinematic", law=consensus, law_kind="velocity").completed


@pytest.mark.parametrize("plant", ["ideal", "physics"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_non_finite_answer_stops_the_run_naming_the_robot(plant, bad):
    """Issue 34, item 3: a NaN or infinite force stops the run on every plant, naming the robot
    and the time; the physics plant reported `completed` with the robots at rest and NaN in
    `Result.forces`."""
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": 2.0})

    def law(v):
        f = np.zeros((3, 2))
        if v["t"] >= 0.5:
            f[1, 0] = bad
        return f

    r = flotilla.run(sc, plant, law=law)
    assert not r.completed
    assert "robot 1's" in r.error and "non-finite at t = 0.5" in r.error, r.error
    assert np.isfinite(r.forces).all()


def test_a_point_mass_force_law_with_the_force_alone():
    sc = flotilla.load(
        SCENARIOS / "holonomic_square.toml",
        overrides={"simulation.duration_secs": 2.0},
    )
    held = flotilla.run(sc, "ideal", law=lambda v: -100.0 * v["velocity"])
    assert held.completed
    # held still from rest: nobody moves, θ̂ stays θ̂(0)
    assert np.abs(held.poses[-1, :, :2] - held.poses[0, :, :2]).max() < 1e-12
    assert (held.estimates == held.estimates[0]).all()


def test_a_law_that_raises_stops_the_run_with_its_exception():
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": 5.0})
    calls = []

    def fails_at_1s(v):
        calls.append(v["t"])
        if v["t"] >= 1.0:
            raise ZeroDivisionError("the law's own error")
        return np.zeros((3, 2))

    with pytest.raises(ZeroDivisionError, match="the law's own error"):
        flotilla.run(sc, "physics", law=fails_at_1s)
    assert calls[-1] >= 1.0 and calls[-1] < 1.1  # stopped at once


@pytest.mark.parametrize(
    "answer, message",
    [
        (np.zeros((2, 2)), r'"force" has shape \(2, 2\); it must be \(3, 2\)'),
        ({"forc": np.zeros((3, 2))}, 'has no "force"'),
        ({"force": np.zeros((3, 2)), "regressor": np.zeros((3, 2))}, r'"regressor" has shape \(3, 2\); it must be \(3, 2, 3\)'),
        ("no", r'"force" is not an array of numbers'),
    ],
)
def test_a_wrong_answer_is_refused_with_what_it_must_be(answer, message):
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": 1.0})
    with pytest.raises((ValueError, TypeError), match=message):
        flotilla.run(sc, law=lambda v: answer)


def test_law_arguments_are_checked():
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": 1.0})
    with pytest.raises(TypeError, match="law must be a callable"):
        flotilla.run(sc, law=3)
    with pytest.raises(ValueError, match="law_kind"):
        flotilla.run(sc, law=consensus, law_kind="speed")


SWAP_8 = SCENARIOS.parent / "studies" / "safety" / "swap_8.toml"
#: The [safety] tables of the safety study (assets/studies/safety.toml), without and with the CBF.
NO_FILTER = {"filter": "none", "safety_distance_m": 0.22, "goal_tolerance_m": 0.05, "deadlock_secs": 5.0}
CBF = {"filter": "cbf", "gamma": 1.0, "class_k": "linear", "safety_distance_m": 0.22, "max_speed_mps": 1.0,
       "sensing_radius_m": 1.0, "goal_tolerance_m": 0.05, "deadlock_secs": 5.0}


def straight_to_goal(v):
    """Each robot heads for its goal (its leader's point) at up to 0.5 m/s, blind to the others."""
    d = v["leader_position"] - v["position"]
    dist = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)[:, None]
    return d * np.minimum(1.0, 0.5 / np.maximum(dist, 1e-12))


@pytest.mark.parametrize("plant", ["ideal", "kinematic"])
def test_a_numpy_velocity_law_gets_the_scenarios_cbf_filter(plant):
    """Issue 23, item 5, from Python: a numpy velocity law gets the scenario's [safety] filter.
    In the antipodal swap of 8 discs (radius 0.1 m) the law drives every robot through the
    centre: without a filter the discs overlap there (clearance −0.2 m: they meet), with the
    CBF (D = 0.22 m) h = |p_i − p_j|² − D² stays ≥ 0 at every step, to integration accuracy
    (so the clearance stays at least D − 0.2 m = 2 cm), the filter acts and no QP is
    infeasible."""
    base = {"simulation.duration_secs": 12.0}
    blind = flotilla.run(flotilla.load(SWAP_8, overrides={**base, "safety": NO_FILTER}), plant,
                         law=straight_to_goal, law_kind="velocity")
    assert blind.completed, blind.error
    assert blind.metrics["every_step"]["min_clearance"] < -0.19
    r = flotilla.run(flotilla.load(SWAP_8, overrides={**base, "safety": CBF}), plant,
                     law=straight_to_goal, law_kind="velocity")
    assert r.completed, r.error
    s = r.metrics["safety"]
    assert s["filter"] == "cbf"
    assert s["h_min_m2"] >= -1e-9, s
    assert r.metrics["every_step"]["min_clearance"] > 0.02 - 1e-8
    assert s["cbf_infeasible"] == 0
    assert s["cbf_active_steps"] > s["cbf_robot_steps"] / 2


OBSTACLES = SCENARIOS / "obstacle_course.toml"


def box_distance(p, centre, half):
    """Distance from point p to an axis-aligned box (0 inside)."""
    d = np.maximum(np.abs(p - centre) - half, 0.0)
    return float(np.hypot(d[0], d[1]))


def test_a_law_given_a_sensing_radius_sees_every_shape_within_it():
    """`sensing_radius=R`: the views list every other robot and obstacle whose shape is within
    R of the robot's (parry's closest-point distance), and nothing else. Checked against the
    geometry at a sample of evaluations of a run through obstacle_course (discs of radius
    0.125 m, two walls and a post): robot entries against every pair, the walls and the post
    against their closed-form distances."""
    doc = tomllib.loads(OBSTACLES.read_text())
    r = doc["robot"]["shape"]["radius_m"]
    walls = [(np.array(o["position_m"]), np.array(o["shape"]["half_extents_m"])) for o in doc["obstacles"][:2]]
    post_c, post_r = np.array(doc["obstacles"][2]["position_m"]), doc["obstacles"][2]["shape"]["radius_m"]
    radius = 0.6
    seen = {}

    def east(v):
        # every robot east at 0.4 m/s: past the walls' gap (x = 1 m) and through the post
        # (x = 3 m); the first view of every half second kept
        seen.setdefault(round(v["t"] * 2), v)
        return np.tile([0.4, 0.0], (len(v["heading"]), 1))

    sc = flotilla.load(OBSTACLES, overrides={"simulation.duration_secs": 16.0})
    res = flotilla.run(sc, "ideal", law=east, law_kind="velocity", sensing_radius=radius)
    assert res.completed, res.error
    assert len(seen) == 33
    robots_seen = obstacles_seen = 0
    for v in seen.values():
        p, n = v["position"], len(v["heading"])
        nbrs = set(zip(v["neighbour_robot"].tolist(), v["neighbour_index"].tolist()))
        got = {}
        for k in range(len(v["sensed_robot"])):
            key = (int(v["sensed_robot"][k]), bool(v["sensed_is_obstacle"][k]), int(v["sensed_index"][k]))
            assert key not in got, key
            got[key] = k
        want = set()
        for i in range(n):
            for j in range(n):
                if i != j and np.hypot(*(p[i] - p[j])) - 2 * r <= radius:
                    want.add((i, False, j))
            for w, (c, h) in enumerate(walls):
                if box_distance(p[i], c, h) - r <= radius:
                    want.add((i, True, w))
            if np.hypot(*(p[i] - post_c)) - r - post_r <= radius:
                want.add((i, True, 2))
        # the same set (an entry right at the radius could fall either side by rounding: none here)
        assert set(got) == want
        for (i, obstacle, j), k in got.items():
            z, d, nrm = v["sensed_relative_position"][k], v["sensed_distance"][k], v["sensed_normal"][k]
            assert d <= radius
            assert abs(np.hypot(*nrm) - 1.0) < 1e-12
            if obstacle:
                obstacles_seen += 1
                assert not v["sensed_is_neighbour"][k]
                assert (v["sensed_velocity"][k] == 0).all()
                if d >= 0:
                    # apart: p_i − q, q the obstacle's closest point, is along the normal and
                    # |p_i − q| − r is the distance
                    assert abs(np.hypot(*z) - r - d) < 1e-9
                    assert np.abs(nrm - z / np.hypot(*z)).max() < 1e-9
                if j == 2:
                    # the post, a disc: |p_i − c| − r − r_post, also when they overlap (the
                    # ideal plant lets the robots drive through it)
                    assert abs(np.hypot(*(p[i] - post_c)) - post_r - r - d) < 1e-9
                elif d >= 0:
                    assert abs(box_distance(p[i], *walls[j]) - r - d) < 1e-9
            else:
                robots_seen += 1
                assert (z == p[i] - p[j]).all()
                assert abs(np.hypot(*z) - 2 * r - d) < 1e-12
                assert np.abs(nrm - z / np.hypot(*z)).max() < 1e-12
                assert bool(v["sensed_is_neighbour"][k]) == ((i, j) in nbrs)
                assert (v["sensed_velocity"][k] == v["velocity"][j]).all()
    # the run went past the walls and the post, with robots close to each other
    assert robots_seen > 50 and obstacles_seen > 20, (robots_seen, obstacles_seen)


def test_no_sensing_radius_no_sensed_entries_and_a_bad_one_is_refused():
    sc = flotilla.load(OBSTACLES, overrides={"simulation.duration_secs": 1.0})
    keys = set()

    def hold(v):
        keys.update(v)
        return np.zeros((len(v["heading"]), 2))

    flotilla.run(sc, "ideal", law=hold)
    assert not any(k.startswith("sensed_") for k in keys)
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="sensing_radius: is"):
            flotilla.run(sc, "ideal", law=hold, sensing_radius=bad)
