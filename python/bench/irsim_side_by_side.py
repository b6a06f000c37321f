"""flotilla's physics plant with a numpy law, on the world IR-SIM's benchmark uses
(../shared/tools/irsim_bench.py: N differential-drive discs of radius 0.125 m on a 0.5 m square
lattice, each dashing to the point reflection of its start through the lattice centre, so that
all of them cross the centre and collide), timed per step and per robot-step.

    python python/bench/irsim_side_by_side.py 20 200 1000

The robots are the paper's dynamic unicycles (45.76 kg, mass unknown to the adaptive layer)
as Rapier bodies with contact; the law is IR-SIM's DiffDash written in numpy as a velocity law
(`law_kind="velocity"`), closed by the dynamic adaptive layer (42)-(45). Rapier steps at 2 ms
(IR-SIM's step is 0.1 s): the table gives the time per step and per simulated second.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

import flotilla

ROOT = Path(__file__).resolve().parents[2]
SPACING, MARGIN, DT = 0.5, 2.0, 0.002


def world(n: int) -> tuple[str, np.ndarray]:
    """The scenario's TOML text and the goals, (N, 2)."""
    side = math.ceil(math.sqrt(n))
    rows = math.ceil(n / side)
    cx, cy = MARGIN + (side - 1) * SPACING / 2, MARGIN + (rows - 1) * SPACING / 2
    robots, goals, edges = [], [], []
    for k in range(n):
        i, j = k % side, k // side
        x, y = MARGIN + i * SPACING, MARGIN + j * SPACING
        gx, gy = 2 * cx - x, 2 * cy - y
        th = math.atan2(gy - y, gx - x) if (gx, gy) != (x, y) else 0.0
        robots.append(f"[[robots]]\npose = [{x!r}, {y!r}, {th!r}]\n")
        goals.append((gx, gy))
        if i + 1 < side and k + 1 < n:
            edges.append(f"  {{ i = {k}, j = {k + 1}, spacing_m = {SPACING} }},")
        if k + side < n:
            edges.append(f"  {{ i = {k}, j = {k + side}, spacing_m = {SPACING} }},")
    base = (ROOT / "assets" / "scenarios" / "paper_circle.toml").read_text()
    head = base[: base.index("[[robots]]")].replace('name = "paper_circle"', f'name = "dash_{n}"')
    tail = base[base.index("[potential]") :].replace("offset_m = [0.0, -0.3]", "offset_m = [0.0, -0.5]")
    text = f"{head}{''.join(robots)}\n[graph]\nkind = \"edges\"\nedges = [\n" + "\n".join(edges) + f"\n]\n\n{tail}\n[physics]\ndt_secs = {DT}\n"
    return text, np.array(goals)


def dash(goals: np.ndarray, vmax=1.0, wmax=1.0, tol=0.1, thr=0.1):
    """IR-SIM's DiffDash for every robot at once (as irsim_bench.py's `ext` actions)."""

    def law(v):
        d = goals - v["position"]
        dist = np.hypot(d[:, 0], d[:, 1])
        err = (np.arctan2(d[:, 1], d[:, 0]) - v["heading"] + np.pi) % (2 * np.pi) - np.pi
        u = vmax * np.cos(err)
        w = np.where(np.abs(err) < tol, 0.0, np.sign(err) * wmax)
        near = dist < thr
        u[near] = 0.0
        w[near] = 0.0
        return {"speed": u, "turn_rate": w}

    return law


def main() -> int:
    ns = [int(a) for a in sys.argv[1:]] or [20, 200, 1000]
    print("N, steps, s per step, µs per robot-step, wall s per simulated s, contact events")
    for n in ns:
        text, goals = world(n)
        secs = 2.0 if n <= 200 else 0.4
        sc = flotilla.load(text, overrides={"simulation.duration_secs": secs, "simulation.output_every_secs": secs / 4})
        law = dash(goals)
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            r = flotilla.run(sc, "physics", law=law, law_kind="velocity")
            best = min(best, time.perf_counter() - t0)
            assert r.completed, r.error
        steps = round(secs / DT)
        print(
            f"{n}, {steps}, {best / steps:.3e}, {1e6 * best / steps / n:.2f}, {best / secs:.3f}, "
            f"{len(r.metrics.get('contacts') or [])}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
