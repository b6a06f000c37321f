"""What a law written in numpy costs (issue 22's targets), measured as ratios in one run.

    python python/bench/law_overhead.py [--cli target/release/flotilla]

1. ``flotilla.run`` on the paper scenario (60 s, ideal) against the CLI's ``flotilla run`` of the
   same (a process that also writes its files), interleaved, best of ten each.
2. The overhead of a Python law per evaluation at N = 3 (paper_circle, 20 s, ideal, 80,021
   calls): a law that returns a constant array against the built-in law, and the paper's
   unicycle law in numpy (tests/test_law.py) beyond its own time (timed alone on a view).
3. N = 1,000 (swarm_1000, 1 s, physics): the paper's point-mass law (Section 3.2) in numpy
   against the built-in law, per step.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

import flotilla

ROOT = Path(__file__).resolve().parents[2]
SCEN = ROOT / "assets" / "scenarios"
sys.path.insert(0, str(ROOT / "python" / "tests"))
from test_law import PaperLaw  # noqa: E402


def best(f, reps=5):
    out = math.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        f()
        out = min(out, time.perf_counter() - t0)
    return out


class PointMassLaw:
    """Section 3.2 (without neighbour velocities), vectorised: ż_d = −k_f g + ż_r,
    s = ż − ż_d (9), Y = z̈_r for leaders and 0 for followers (23), τ = Y θ̂ − K_D s (24)."""

    def __init__(self, path):
        with open(path, "rb") as f:
            doc = tomllib.load(f)
        c, p = doc["controller"], doc["potential"]
        self.k_d, self.k_f = c["k_d"], c["k_f"]
        self.a, self.rep = p["attraction"], p["repulsion"]
        d = doc["formation"]["spacing_m"]
        self.inv_width = 1.0 / (d * d / math.log(self.rep / self.a))

    def __call__(self, v):
        n = len(v["heading"])
        i, z = v["neighbour_robot"], v["relative_position"]
        x, y = z[:, 0], z[:, 1]
        # |z|² by columns: numpy's sum over a length-2 axis takes 8× as long (139 µs against
        # 18 µs for the swarm's 5,766 pairs)
        k2 = 2.0 * (self.a - self.rep * np.exp(-(x * x + y * y) * self.inv_width))
        g = v["field_gradient"] + np.stack(
            [np.bincount(i, weights=k2 * x, minlength=n), np.bincount(i, weights=k2 * y, minlength=n)], axis=1
        )
        lead = v["has_leader"][:, None]
        g = np.where(lead, g + 2.0 * (v["position"] - v["leader_position"]), g)
        z_d = -self.k_f * g + np.where(lead, v["leader_velocity"], 0.0)
        s = v["velocity"] - z_d
        y = np.where(lead, v["leader_accel"], 0.0)[:, :, None]
        return {"force": y[:, :, 0] * v["theta_hat"] - self.k_d * s, "regressor": y, "s": s, "nu_d": z_d, "grad": g}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cli", type=Path, default=Path(os.environ.get("FLOTILLA_CLI", ROOT / "target" / "release" / "flotilla")))
    args = ap.parse_args()

    # 1. flotilla.run against the CLI
    paper60 = flotilla.load(SCEN / "paper_circle.toml", overrides={"simulation.duration_secs": 60.0})
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [str(args.cli), "run", str(SCEN / "paper_circle.toml"), "--duration", "60", "--quiet", "--out", tmp]
        # interleaved, best of ten each: the machines are shared and the two differ by little
        cli = lib = inner = math.inf
        for _ in range(10):
            cli = min(cli, best(lambda: subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL), 1))
            t0 = time.perf_counter()
            r = flotilla.run(paper60, "ideal")
            lib = min(lib, time.perf_counter() - t0)
            inner = min(inner, r.metrics["wall_time_secs"])
    print(
        f"1. paper_circle 60 s ideal: flotilla.run {lib:.3f} s, CLI {cli:.3f} s: ratio {lib / cli:.3f}; "
        f"the run loop inside flotilla.run {inner:.3f} s: the Python call adds {100 * (lib / inner - 1):.1f} %"
    )

    # 2. N = 3
    paper20 = flotilla.load(SCEN / "paper_circle.toml", overrides={"simulation.duration_secs": 20.0})
    zeros = np.zeros((3, 2))
    law = PaperLaw(SCEN / "paper_circle.toml")
    seen = {}

    def keep(v):
        seen.setdefault("v", v)
        return zeros

    calls = flotilla.run(paper20, "ideal", law=keep).law_calls
    builtin = best(lambda: flotilla.run(paper20, "ideal"), 3)
    trivial = best(lambda: flotilla.run(paper20, "ideal", law=lambda v: zeros), 3)
    numpy_law = best(lambda: flotilla.run(paper20, "ideal", law=law), 3)
    v = seen["v"]
    own = best(lambda: [law(v) for _ in range(10_000)], 3) / 10_000
    print(
        f"2. N = 3, {calls} calls: built-in {builtin:.3f} s, constant law {trivial:.3f} s "
        f"({1e6 * (trivial - builtin) / calls:.1f} µs per call over the built-in), numpy paper law "
        f"{numpy_law:.3f} s; its own time {1e6 * own:.1f} µs per call, so "
        f"{1e6 * ((numpy_law - builtin) / calls - own):.1f} µs of overhead per call"
    )

    # 3. N = 1,000 on physics
    swarm = flotilla.load(SCEN / "swarm_1000.toml", overrides={"simulation.duration_secs": 1.0})
    pm = PointMassLaw(SCEN / "swarm_1000.toml")
    a = flotilla.run(swarm, "physics")
    seen = {}

    def keep_pm(v):
        seen.setdefault("v", v)
        return pm(v)

    b = flotilla.run(swarm, "physics", law=keep_pm)
    own = best(lambda: [pm(seen["v"]) for _ in range(100)], 3) / 100
    dev = np.abs(a.poses[:, :, :2] - b.poses[:, :, :2]).max()
    builtin = best(lambda: flotilla.run(swarm, "physics"), 3)
    numpy_law = best(lambda: flotilla.run(swarm, "physics", law=pm), 3)
    steps = b.law_calls
    print(
        f"3. N = 1000 physics, 1 s ({steps} law calls): built-in {builtin:.3f} s, numpy law "
        f"{numpy_law:.3f} s: ratio {numpy_law / builtin:.2f} (positions agree to {dev:.1e} m); the law's own "
        f"numpy time {1e3 * own:.3f} ms per call, {own * steps / builtin:.2f} of the built-in run; "
        f"without it the ratio is {(numpy_law - own * steps) / builtin:.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
