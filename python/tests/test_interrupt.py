"""Ctrl-C stops a long run promptly with KeyboardInterrupt, and leaves no file behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

import flotilla
from conftest import PAPER

#: Long enough that no run finishes before it is interrupted (1e8 RK4 steps, minutes).
LONG_SECS = 100000.0
#: How soon after SIGINT the run must be over: the signal is looked at every 50 ms of wall
#: time; the rest is slack for a loaded 2-core machine.
PROMPT_SECS = 2.0

SCRIPT = textwrap.dedent(
    """
    import sys, time
    import flotilla
    sc = flotilla.load(sys.argv[1], overrides={"simulation.duration_secs": float(sys.argv[3])})
    print("running", flush=True)
    try:
        flotilla.run(sc, plant=sys.argv[2], rerun=sys.argv[4] if len(sys.argv) > 4 else None)
    except KeyboardInterrupt:
        print("interrupted", flush=True)
        sys.exit(3)
    print("finished", flush=True)
    """
)


@pytest.mark.parametrize("plant", ["ideal", "physics"])
def test_ctrl_c_stops_a_long_run_in_a_subprocess(plant, tmp_path):
    args = [sys.executable, "-c", SCRIPT, str(PAPER), plant, str(LONG_SECS)]
    rrd = tmp_path / "long.rrd"
    if flotilla.has_rerun():
        args.append(str(rrd))
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline() == "running\n"
    time.sleep(1.0)  # well inside the run
    sent = time.monotonic()
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=30)
    took = time.monotonic() - sent
    assert p.returncode == 3, (out, err)
    assert out == "interrupted\n"
    assert took < PROMPT_SECS, took
    # the recording of an interrupted run is not left half-written
    assert not rrd.exists()
    assert not (tmp_path / "long.rrd.partial").exists()


def test_ctrl_c_in_process_raises_keyboard_interrupt():
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": LONG_SECS})
    timer = threading.Timer(0.5, os.kill, args=(os.getpid(), signal.SIGINT))
    started = time.monotonic()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            flotilla.run(sc)
    finally:
        timer.cancel()
    assert time.monotonic() - started < 0.5 + PROMPT_SECS
    # the interpreter is fine afterwards: a short run completes
    assert flotilla.run(sc.with_overrides({"simulation.duration_secs": 2.0})).completed


STUDY = """
name = "long"
scenario = "{scenario}"
plants = ["ideal"]

[set]
"simulation.duration_secs" = {secs}

[[axes]]
path = "controller.k_f"
values = [1.0, 2.0, 3.0, 4.0]
"""


def test_ctrl_c_stops_a_study_keeping_the_runs_done(tmp_path):
    """A study of long runs is stopped by Ctrl-C: KeyboardInterrupt within PROMPT_SECS, the
    run under way discarded (no half-written run folder, no tables), and a resume from the CLI
    could finish it."""
    text = STUDY.format(scenario=PAPER.as_posix(), secs=LONG_SECS)
    out = tmp_path / "study"
    timer = threading.Timer(1.0, os.kill, args=(os.getpid(), signal.SIGINT))
    started = time.monotonic()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            flotilla.study(text, jobs=1, out=out)
    finally:
        timer.cancel()
    assert time.monotonic() - started < 1.0 + PROMPT_SECS
    assert (out / "study.json").exists()
    assert not (out / "runs.csv").exists()
    assert not any(p.name.endswith(".partial") for p in (out / "runs").iterdir())
    assert not any((out / "runs").iterdir())  # no run could finish


def test_ctrl_c_stops_a_comparison():
    """Issue 34, item 9: Ctrl-C during `flotilla.compare` raises KeyboardInterrupt within
    PROMPT_SECS; it was acted on only when the whole comparison ended (still running 30 s
    later), and nothing is written."""
    pytest.importorskip("pandas")
    sc = flotilla.load(PAPER, overrides={"simulation.duration_secs": LONG_SECS})
    timer = threading.Timer(1.0, os.kill, args=(os.getpid(), signal.SIGINT))
    started = time.monotonic()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            flotilla.compare(sc, "ideal,physics")
    finally:
        timer.cancel()
    assert time.monotonic() - started < 1.0 + PROMPT_SECS
