"""A law of your own in numpy on both plants: a distance-based consensus law for the three
unicycles of paper_circle.toml, written at the velocity level and closed by flotilla's dynamic
adaptive layer (42)-(45) with (15)-(16) (the mass is unknown: θ̂ starts at (10, 0, 0) against
θ* = (22.02, 0.86, 7.94)).

    pip install ./python matplotlib
    python examples/python/consensus_law.py              # 300 s, figure in out/consensus_law
    FLOTILLA_EXAMPLE_SHORT=1 python examples/python/consensus_law.py   # 30 s (what CI runs)

The law is one function of the whole formation's views (numpy arrays, one call per evaluation):

    ṗ_d,i = −k Σ_{j ∈ N_i} (|p_i − p_j|² − d²)(p_i − p_j)  [+ ṗ_r − k_r (p_i − p_r) for leaders]
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
from pathlib import Path

import numpy as np

import flotilla

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "assets" / "scenarios" / "paper_circle.toml"
SIDE_M = 0.3  # graph.spacing_m
K = 20.0  # 1/(m² s)
K_R = 2.0  # 1/s


def consensus(views: dict) -> np.ndarray:
    """Every robot's desired velocity ṗ_d, (N, 2), from its neighbours' relative positions."""
    n = len(views["heading"])
    z = views["relative_position"]  # (E, 2): p_i − p_j for each (robot i, neighbour j)
    r2 = np.einsum("ek,ek->e", z, z)
    push = -K * (r2 - SIDE_M**2)[:, None] * z
    owner = views["neighbour_robot"]
    v = np.stack([np.bincount(owner, weights=push[:, k], minlength=n) for k in (0, 1)], axis=1)
    lead = views["has_leader"]
    v[lead] += views["leader_velocity"][lead] - K_R * (views["position"][lead] - views["leader_position"][lead])
    return v


def sides(poses: np.ndarray) -> np.ndarray:
    """|p_i − p_j| of every pair at each sample, (T, pairs)."""
    n = poses.shape[1]
    return np.stack(
        [np.linalg.norm(poses[:, i, :2] - poses[:, j, :2], axis=1) for i, j in itertools.combinations(range(n), 2)],
        axis=1,
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "consensus_law")
    args = ap.parse_args()
    short = os.environ.get("FLOTILLA_EXAMPLE_SHORT") == "1"
    scenario = flotilla.load(SCENARIO, overrides={"simulation.duration_secs": 30.0 if short else 300.0})
    runs = {}
    for plant in ("ideal", "physics"):
        start = time.perf_counter()
        r = flotilla.run(scenario, plant=plant, law=consensus, law_kind="velocity")
        wall = time.perf_counter() - start
        if not r.completed:
            print(f"{plant}: {r.error}", file=sys.stderr)
            return 1
        runs[plant] = r
        err = np.abs(sides(r.poses)[-1] - SIDE_M).max()
        print(
            f"{plant:8} {r.t[-1]:.0f} s in {wall:.1f} s ({r.law_calls} calls of the law, "
            f"{1e6 * wall / r.law_calls:.0f} µs each): largest side error {err:.2e} m at the end, "
            f"tracking error {max(r.metrics['tracking_error_final']):.2e} m, θ̂ of robot 0 {np.round(r.estimates[-1, 0], 2)}"
        )

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: no figure (pip install matplotlib)")
        return 0

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    ax = axes[0]
    a = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(a), np.sin(a), color="0.8", lw=1, label="leaders' circle")
    for plant, style in (("ideal", "-"), ("physics", ":")):
        r = runs[plant]
        for i in range(r.poses.shape[1]):
            ax.plot(r.poses[:, i, 0], r.poses[:, i, 1], style, lw=1.2, color=f"C{i}", label=f"robot {i} ({plant})")
    ax.set_aspect("equal")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="paths (y up)")
    ax.legend(fontsize=7, loc="lower left")
    ax = axes[1]
    for plant, style in (("ideal", "-"), ("physics", ":")):
        r = runs[plant]
        ax.semilogy(r.t, np.abs(sides(r.poses) - SIDE_M).max(axis=1) + 1e-16, style, label=plant)
    ax.set(xlabel="t [s]", ylabel="max |‖p_i − p_j‖ − d| [m]", title="side error")
    ax.legend()
    ax = axes[2]
    r = runs["physics"]
    for k, name in enumerate(("m11", "m12", "c")):
        ax.plot(r.t, r.estimates[:, 0, k], color=f"C{k}", label=f"{name} (robot 0, physics)")
    for k, v in enumerate(r.metrics["theta_star"][0]):
        ax.axhline(v, color=f"C{k}", ls="--", lw=0.8)
    ax.set(xlabel="t [s]", ylabel="θ̂", title="estimates of the adaptive layer (dashed: θ*)")
    ax.legend(fontsize=8)
    fig.suptitle("a numpy consensus law, closed by the adaptive layer (42)-(45)")
    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "consensus_law.png"
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
