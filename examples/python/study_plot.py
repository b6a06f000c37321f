"""A study from Python into pandas, and a plot: how the formation gain k_f shapes the paper
scenario's tracking and formation errors on the ideal and the physics plant.

    pip install ./python pandas matplotlib
    python examples/python/study_plot.py            # 5 gains × 2 plants, 120 s runs
    FLOTILLA_EXAMPLE_SHORT=1 python examples/python/study_plot.py   # 3 gains, 20 s (CI)

The study is written inline as TOML (a study file's text works the same) and run with
``flotilla.study``; its ``runs`` and ``summary`` tables are the study's runs.csv and summary.csv
as DataFrames.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path

import flotilla

ROOT = Path(__file__).resolve().parents[2]

STUDY = """
name = "k_f_sweep"
description = "formation gain k_f of the paper scenario, both plants"
scenario = "../../assets/scenarios/paper_circle.toml"
plants = ["ideal", "physics"]

[set]
"simulation.duration_secs" = {duration}

[[axes]]
path = "controller.k_f"
name = "k_f"
values = {gains}
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "study_plot")
    args = ap.parse_args()
    try:
        import pandas  # noqa: F401
    except ImportError:
        print("pandas is not installed: flotilla.study needs it (pip install pandas)")
        return 0
    short = os.environ.get("FLOTILLA_EXAMPLE_SHORT") == "1"
    gains = [0.5, 1.0, 2.0] if short else [0.25, 0.5, 1.0, 2.0, 4.0]
    text = STUDY.format(duration=20.0 if short else 120.0, gains=gains)
    args.out.mkdir(parents=True, exist_ok=True)
    # a study folder is never overwritten (flotilla refuses one that holds a study): this
    # example starts its own afresh each time
    folder = args.out / "study"
    shutil.rmtree(folder, ignore_errors=True)
    # the text's scenario path is read relative to `name`'s folder
    s = flotilla.study(text, name=ROOT / "examples" / "python" / "k_f_sweep.toml", out=folder)
    runs = s.runs
    print(f"{len(runs)} runs ({s.failed} failed) in {s.folder}")
    cols = ["plant", "k_f", "tracking_error_last_quarter_m", "formation_error_last_quarter_m"]
    print(runs[cols].to_string(index=False))

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: no figure (pip install matplotlib)")
        return 0
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, metric, title in (
        (axes[0], "tracking_error_last_quarter_m", "tracking error, last quarter"),
        (axes[1], "formation_error_last_quarter_m", "formation error, last quarter"),
    ):
        # the plants agree to about 1e-4 m: hollow markers over filled ones show both
        for (plant, group), (style, face) in zip(runs.groupby("plant"), (("o-", None), ("s--", "none"))):
            g = group.sort_values("k_f")
            ax.loglog(g["k_f"], g[metric], style, mfc=face, ms=9 if face else 5, label=plant)
        ax.set(xlabel="k_f", ylabel=f"{metric} [m]", title=title)
        ax.legend()
    fig.suptitle("paper scenario: the formation gain k_f, from flotilla.study into pandas")
    fig.tight_layout()
    path = args.out / "study_plot.png"
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
