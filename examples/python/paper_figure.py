"""The paper's figure from numpy arrays: the three unicycles of paper_circle.toml on the ideal
and the physics plant, their paths, the formation error and the estimates over time.

    pip install ./python matplotlib
    python examples/python/paper_figure.py            # 600 s, figure in out/paper_circle/python
    FLOTILLA_EXAMPLE_SHORT=1 python examples/python/paper_figure.py   # 60 s (what CI runs)

Without matplotlib it prints the figures' numbers and draws nothing.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
from pathlib import Path

import numpy as np

import flotilla

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "assets" / "scenarios" / "paper_circle.toml"
SIDE_M = 0.3  # the triangle's side (graph.spacing_m)


def formation_error(poses: np.ndarray) -> np.ndarray:
    """max over edges of |‖p_i − p_j‖ − d| at each sample, m (the complete graph of 3)."""
    n = poses.shape[1]
    errs = [
        np.abs(np.linalg.norm(poses[:, i, :2] - poses[:, j, :2], axis=1) - SIDE_M)
        for i, j in itertools.combinations(range(n), 2)
    ]
    return np.max(errs, axis=0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "paper_circle" / "python")
    args = ap.parse_args()
    short = os.environ.get("FLOTILLA_EXAMPLE_SHORT") == "1"
    overrides = {"simulation.duration_secs": 60.0} if short else {}
    scenario = flotilla.load(SCENARIO, overrides=overrides)
    runs = {plant: flotilla.run(scenario, plant=plant) for plant in ("ideal", "physics")}

    for plant, r in runs.items():
        if not r.completed:
            print(f"{plant}: {r.error}", file=sys.stderr)
            return 1
        m = r.metrics
        fe = formation_error(r.poses)
        # the figure's number is metrics.json's: the same samples, the same formula
        quarter = r.t >= 0.75 * r.t[-1]
        assert np.isclose(fe[quarter].max(), m["formation_error_max_abs_last_quarter"], rtol=0, atol=1e-12)
        print(
            f"{plant:8} {r.t[-1]:.0f} s: formation error {fe[-1]:.2e} m at the end "
            f"(max last quarter {m['formation_error_max_abs_last_quarter']:.2e} m), "
            f"tracking error {max(m['tracking_error_final']):.2e} m, theta_hat[0] = {np.round(r.estimates[-1, 0], 3)}"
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
    ax.plot(np.cos(a), np.sin(a), color="0.8", lw=1, label="reference circle")
    for plant, style in (("ideal", "-"), ("physics", ":")):
        r = runs[plant]
        for i in range(r.poses.shape[1]):
            ax.plot(r.poses[:, i, 0], r.poses[:, i, 1], style, lw=1.2, color=f"C{i}",
                    label=f"robot {i} ({plant})")
    r = runs["ideal"]
    ax.plot(*np.append(r.poses[-1, :, :2], r.poses[-1, :1, :2], axis=0).T, "k-", lw=0.8)
    ax.set_aspect("equal")
    ax.set(xlabel="x [m]", ylabel="y [m]", title=f"paths, {r.t[-1]:.0f} s")
    ax.legend(fontsize=7, loc="lower left")

    ax = axes[1]
    for plant, style in (("ideal", "-"), ("physics", ":")):
        ax.semilogy(runs[plant].t, formation_error(runs[plant].poses), style, label=plant)
    ax.set(xlabel="t [s]", ylabel="max |‖p_i − p_j‖ − d| [m]", title="formation error")
    ax.legend()

    ax = axes[2]
    r = runs["ideal"]
    for k, name in enumerate(("m11", "m12", "c")):
        ax.plot(r.t, r.estimates[:, 0, k], color=f"C{k}", label=f"{name} (robot 0)")
    for k, v in enumerate(r.metrics["theta_star"][0]):
        ax.axhline(v, color=f"C{k}", ls="--", lw=0.8)
    ax.set(xlabel="t [s]", ylabel="θ̂", title="estimates (dashed: θ*)")
    ax.legend(fontsize=8)

    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "paper_figure.png"
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
