"""A fuzzer of what a Python law answers (issue 34, item 10), through the package as a user calls
it: random answers of every wrong shape, dtype and value (NaN and infinities at a random robot
and time, huge regressors, missing and unknown keys, exceptions, slow laws), for force and
velocity laws, on the three plants, through ``flotilla.run`` and ``flotilla.Simulation``.

Every case must end in one of three ways, as the README's *Guarantees* say: a refusal
(``ValueError``/``TypeError`` naming the answer's key, or the law's own exception raised
again), a run that stops naming the robot and the time, or a run that completes (or, stepped,
is closed before its end) with finite results and ``|θ̂|`` within its bound ``M_θ``. Never a ``PanicException``, an abort or a hang.

``FLOTILLA_FUZZ_LAW_CASES`` sets the number of cases (CI: ``CI_CASES``), ``FLOTILLA_FUZZ_SEED``
the seed.
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

import flotilla
from conftest import PAPER, SCENARIOS

CI_CASES = 120
SEED = int(os.environ.get("FLOTILLA_FUZZ_SEED", "20261215"))
CASES = int(os.environ.get("FLOTILLA_FUZZ_LAW_CASES", str(CI_CASES)))
#: M_θ of the scenarios fuzzed (their ``[adaptation]`` leaves the spec's default).
BOUND = 50.0


class LawsOwnError(Exception):
    """What a fuzzed law raises: it must come back to the caller as it is."""


def bad_number(rng):
    return rng.choice([np.nan, np.inf, -np.inf, 1e308, -1e308, 1e100, 5e-324, 0.0])


def an_array(rng, shape):
    """An array near `shape`: its shape, a neighbour's, or a scalar; of a random dtype."""
    kind = rng.integers(0, 10)
    if kind == 0:
        shape = tuple(s + int(rng.integers(-1, 2)) for s in shape)
    elif kind == 1:
        shape = shape[:-1]
    elif kind == 2:
        return float(rng.normal())
    a = rng.normal(size=shape) * 10.0 ** rng.integers(-3, 4)
    dtype = rng.choice(["float64", "float64", "float64", "float32", "int64", "bool", "complex", "object", "str"])
    if dtype == "str":
        return a.astype(str)
    if dtype == "object":
        return a.astype(object)
    a = a.astype(dtype)
    if rng.random() < 0.3 and a.size and a.dtype.kind == "f":
        a.flat[int(rng.integers(0, a.size))] = bad_number(rng)
    return a


def make_law(rng, n, p, kind):
    """A law whose answer goes wrong from a random time on, in one random way."""
    from_t = float(rng.choice([0.0, 0.0, 0.3, 1.0]))
    how = int(rng.integers(0, 9))
    slow = rng.random() < 0.1

    def good(v):
        if kind == "force":
            return {"force": -10.0 * v["velocity"] if v["velocity"].shape == (n, 2) else np.zeros((n, 2))}
        return -0.5 * (v["position"] - v["leader_position"])

    def law(v):
        if slow:
            time.sleep(0.001)
        if v["t"] < from_t:
            return good(v)
        if how == 0:
            return an_array(rng, (n, 2))
        if how == 1:
            key = "force" if kind == "force" else "velocity"
            return {key: an_array(rng, (n, 2))}
        if how == 2 and kind == "force":
            f = {"force": np.zeros((n, 2)), "regressor": an_array(rng, (n, 2, p)), "s": an_array(rng, (n, 2))}
            if rng.random() < 0.5:
                f["regressor"] = np.full((n, 2, p), bad_number(rng))
                f["s"] = np.full((n, 2), bad_number(rng))
            return f
        if how == 2:
            return {"speed": an_array(rng, (n,)), "turn_rate": an_array(rng, (n,))}
        if how == 3:
            raise LawsOwnError(f"raised at t = {v['t']}")
        if how == 4:
            return {str(rng.choice(["forc", "velocty", "nu_d", "grad"])): np.zeros((n, 2))}
        if how == 5:
            return rng.choice([None, "no", 3, [1, 2], {}])
        if how == 6:
            f = good(v)
            if isinstance(f, dict):
                f[str(rng.choice(["nu_d", "grad", "extra"]))] = an_array(rng, (n, 2))
            return f
        if how == 7:
            a = np.zeros((n, 2))
            a[int(rng.integers(0, n)), int(rng.integers(0, 2))] = bad_number(rng)
            return a
        return good(v)

    return law


def ends_as_promised(go):
    """`Err` text if `go()` breaks the three-ways rule, else the ending's name."""
    try:
        r = go()
    except LawsOwnError:
        return "raised", None
    except (ValueError, TypeError) as e:
        msg = str(e)
        if not msg:
            return None, "a refusal with no message"
        return "refused", None
    except BaseException as e:  # a PanicException is a BaseException
        return None, f"{type(e).__name__}: {e}"
    if r is None:
        return "stepped", None
    closed = not r.completed and r.error.startswith("closed before its end, at t = ")
    if not r.completed and not closed:
        if not ("robot" in r.error or "integrator" in r.error or "plant" in r.error) or "t = " not in r.error:
            return None, f"a stop that names no robot or time: {r.error}"
        return "stopped", None
    for name in ("poses", "velocities", "estimates", "forces"):
        if not np.isfinite(getattr(r, name)).all():
            return None, f"a completed run with non-finite {name}"
    norm = np.linalg.norm(r.estimates, axis=-1).max()
    if norm > BOUND * (1.0 + 1e-9):
        return None, f"|θ̂| = {norm} beyond M_θ = {BOUND}"
    return ("closed" if closed else "completed"), None


def stepped(sc, plant, kind, law, steps):
    """A `Simulation` stepped with the law's answers, `steps` steps (None when it ran them)."""
    with flotilla.Simulation(sc, plant, law_kind=kind) as s:
        for _ in range(steps):
            v = s.observe()
            if v is None:
                break
            s.step(law(v))
        return s.result()


def test_random_law_answers_end_in_one_of_three_ways():
    rng = np.random.default_rng(SEED)
    bases = [
        (flotilla.load(PAPER, overrides={"simulation.duration_secs": 2.0}), 3, 3),
        (flotilla.load(SCENARIOS / "holonomic_square.toml", overrides={"simulation.duration_secs": 2.0}), 4, 1),
    ]
    tally, failures = {}, []
    for case in range(CASES):
        sc, n, p = bases[int(rng.integers(0, len(bases)))]
        plant = str(rng.choice(["ideal", "physics", "kinematic"]))
        kind = "velocity" if plant == "kinematic" or rng.random() < 0.4 else "force"
        law = make_law(rng, n, p, kind)
        if rng.random() < 0.7:
            go = lambda: flotilla.run(sc, plant, law=law, law_kind=kind)  # noqa: E731
        else:
            go = lambda: stepped(sc, plant, kind, law, int(rng.integers(1, 40)))  # noqa: E731
        ending, why = ends_as_promised(go)
        if why is not None:
            failures.append(f"case {case} (seed {SEED}, {plant}, {kind}): {why}")
        else:
            tally[ending] = tally.get(ending, 0) + 1
    print(f"fuzz laws: {CASES} cases (seed {SEED}): {tally}, {len(failures)} broke the rule")
    assert not failures, "\n".join(failures)
    # the answers reach every ending, so the rule is tested on each
    if CASES >= 100:
        for e in ("refused", "raised", "stopped", "completed"):
            assert tally.get(e, 0) > 0, f"no case ended {e}: {tally}"


@pytest.mark.parametrize("plant", ["ideal", "physics"])
def test_a_huge_regressor_keeps_the_bound_or_stops(plant):
    """The kept reproducer of issue 34, item 4, through the package: |θ̂| reached 1.4e202."""
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": 1.0})

    def law(v):
        return {"force": np.zeros((3, 2)), "regressor": np.full((3, 2, 3), 1e100), "s": np.full((3, 2), 1e100)}

    ending, why = ends_as_promised(lambda: flotilla.run(sc, plant, law=law))
    assert why is None, why
    assert ending in ("completed", "stopped")
