"""flotilla from Python: load a scenario, run it on a plant, get numpy arrays back.

>>> import flotilla
>>> sc = flotilla.load("assets/scenarios/paper_circle.toml",
...                    overrides={"simulation.duration_secs": 20.0})
>>> r = flotilla.run(sc, plant="physics")
>>> r.poses.shape          # (T, N, 3): x, y, psi of every robot at every output time
(21, 3, 3)
>>> r.metrics["formation_error_max_abs_last_quarter"]   # metrics.json, as a dict

The engine is the Rust crate's, unchanged: a run here gives the numbers of
``flotilla run`` to the bit (the tests compare against the CLI's files).
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Dict, Iterable, Mapping, Optional, Tuple, Union

import numpy as np

from . import _flotilla
from ._errors import ScenarioError
from ._flotilla import Scenario

if TYPE_CHECKING:  # pandas is optional
    import pandas

__all__ = [
    "PLANTS",
    "Comparison",
    "Result",
    "Scenario",
    "Simulation",
    "ScenarioError",
    "has_rerun",
    "recording_contents",
    "compare",
    "load",
    "run",
    "study",
    "StudyResult",
]

__version__: str = _flotilla.__version__

#: The plants of ``run``: the paper's ODE, Rapier rigid bodies, velocities as asked.
PLANTS: Tuple[str, ...] = ("ideal", "physics", "kinematic")

#: The name a scenario given as text has in messages, unless ``load(..., name=)`` says.
TEXT_NAME = "<text>"

Overrides = Union[Mapping[str, Any], Iterable[Tuple[str, Any]], None]


def _plain(value: Any) -> Any:
    """A value as the native side takes it: numpy arrays and scalars as lists and numbers."""
    if isinstance(value, (np.ndarray, np.generic)):
        return value.tolist()
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return value


def _pairs(overrides: Overrides) -> list:
    if overrides is None:
        return []
    items = overrides.items() if isinstance(overrides, Mapping) else overrides
    pairs = []
    for path, value in items:
        if not isinstance(path, str):
            raise TypeError(f"overrides: a field path is a str such as 'controller.k_f', not {path!r}")
        pairs.append((path, _plain(value)))
    return pairs


def load(
    source: Union[str, os.PathLike],
    overrides: Overrides = None,
    *,
    name: Optional[str] = None,
) -> Scenario:
    """Reads and validates a scenario, exactly as ``flotilla run`` and ``flotilla check`` do.

    ``source`` is a path (``str`` or ``os.PathLike``), or TOML text: a ``str`` holding a
    newline is taken as text, named ``name`` (default ``"<text>"``) in messages.

    ``overrides`` sets fields by the studies' paths before validation, as if the file said so:
    ``{"controller.k_f": 2.0, "robots[2].pose": [1.1, -0.6, 1.5], "robots[*].mass_kg": 2}``.
    Values are bool, int, float, str, lists (numpy arrays too) and dicts (a TOML table).

    Raises ``ScenarioError`` (a ``ValueError``) with the CLI's message and its ``file``,
    ``field``, ``line``, ``column`` and ``reason``. A field set by ``overrides`` that is refused
    is named by its path and has no line or column.
    """
    pairs = _pairs(overrides)
    if isinstance(source, str) and "\n" in source:
        return _flotilla.load_text(source, name or TEXT_NAME, pairs)
    if isinstance(source, (str, os.PathLike)):
        if name is not None:
            raise TypeError("load: name= is for a scenario given as text")
        return _flotilla.load_file(os.fspath(source), pairs)
    raise TypeError(f"load: a path or TOML text, not {type(source).__name__}")


@dataclass(frozen=True, eq=False)
class Result:
    """One run: every output sample as arrays, and the run's ``metrics.json`` as a dict.

    Shapes (``T`` output samples, ``t = 0`` included; ``N`` robots; ``P`` estimated
    parameters, 3 for unicycles, 1 for point masses):

    * ``t`` ``(T,)``: output times, s;
    * ``poses`` ``(T, N, 3)``: ``x, y`` of P (the axle midpoint) or of the mass, m, and the
      heading ``psi``, rad (0 for point masses);
    * ``velocities`` ``(T, N, 2)``: unicycles ``(u, omega)`` (forward speed m/s, yaw rate
      rad/s), point masses ``(vx, vy)`` m/s, as in ``trajectory.csv``;
    * ``estimates`` ``(T, N, P)``: ``theta_hat`` (``m11, m12, c`` or ``m``);
    * ``forces`` ``(T, N, 2)``: the force that moved each robot to the sample (wheel forces
      ``(F_R, F_L)`` or the body force, N; the law's command at ``t = 0`` and on the kinematic
      plant).
    """

    scenario: Scenario
    plant: str
    t: np.ndarray
    poses: np.ndarray
    velocities: np.ndarray
    estimates: np.ndarray
    forces: np.ndarray
    #: ``metrics.json``'s keys and values.
    metrics: dict = field(repr=False)
    #: ``"completed"``, or ``"stopped: <why>"`` as ``metrics["status"]`` says.
    status: str = "completed"
    #: Why the run stopped early (the CLI's message after ``the run stopped early:``), or None.
    error: Optional[str] = None
    #: Calls of the run's Python law (``flotilla.run(..., law=...)``), or None without one.
    law_calls: Optional[int] = None

    @property
    def completed(self) -> bool:
        """Whether the run reached its end."""
        return self.error is None

    def columns(self) -> list:
        """The columns of ``trajectory.csv`` for this scenario's robots."""
        if self.estimates.shape[2] == 3:
            return ["t", "robot", "x", "y", "psi", "u", "omega", "theta_0", "theta_1", "theta_2"]
        return ["t", "robot", "x", "y", "vx", "vy", "theta_0"]

    def table(self) -> np.ndarray:
        """The rows of ``trajectory.csv`` as one ``(T*N, columns)`` float array (robot as a
        float)."""
        T, N, _ = self.poses.shape
        t = np.repeat(self.t, N)[:, None]
        robot = np.tile(np.arange(N, dtype=float), T)[:, None]
        if self.estimates.shape[2] == 3:
            parts = [t, robot, self.poses.reshape(T * N, 3), self.velocities.reshape(T * N, 2)]
        else:
            parts = [t, robot, self.poses[:, :, :2].reshape(T * N, 2), self.velocities.reshape(T * N, 2)]
        parts.append(self.estimates.reshape(T * N, -1))
        return np.hstack(parts)

    def to_pandas(self) -> "pandas.DataFrame":
        """``trajectory.csv`` as a DataFrame: the same columns, one row per robot per output
        time (``robot`` as int64). Needs pandas (``pip install pandas``)."""
        try:
            import pandas as pd
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError("Result.to_pandas needs pandas: pip install pandas") from e
        cols = self.columns()
        df = pd.DataFrame(self.table(), columns=cols)
        df["robot"] = df["robot"].astype("int64")
        return df


def run(
    scenario: Scenario,
    plant: str = "ideal",
    rerun: Optional[Union[str, os.PathLike]] = None,
    law: Optional[Callable[[Dict[str, Any]], Any]] = None,
    law_kind: str = "force",
    neighbour_velocities: bool = False,
    sensing_radius: float = 0.0,
) -> Result:
    """Runs ``scenario`` on ``plant`` (``"ideal"``, ``"physics"`` or ``"kinematic"``) with
    the scenario's own laws, as ``flotilla run SCENARIO --plant PLANT`` does, and returns
    every output sample (see ``Result``). No file is written, except the Rerun recording when
    ``rerun="file.rrd"`` (written whole when the run ends; ``rerun FILE`` opens it).

    **Your own law** (``law``): a callable evaluated for the whole formation at once, wherever
    the plant evaluates the laws (each stage of the ideal plant's integrator, each control
    period on physics, each output sample). It gets ``views``, a dict of numpy arrays (``N``
    robots, ``E`` pairs (robot, graph neighbour), ``P`` estimated parameters):

    - ``t`` (float, s); ``position`` ``(N, 2)``; ``heading`` ``(N,)``; ``facing`` ``(N, 2)``
      ``(cos ψ, sin ψ)``; ``velocity`` ``(N, 2)`` world; ``nu`` ``(N, 2)`` wheel speeds
      ``(v_R, v_L)`` (unicycles) or ``ż`` (point masses); ``turn_rate`` ``(N,)``;
      ``theta_hat`` ``(N, P)`` the estimate ``θ̂``;
    - ``neighbour_robot``, ``neighbour_index`` ``(E,)`` (robot ``i`` and its neighbour ``j``,
      robot by robot), ``relative_position`` ``(E, 2)`` the sensed ``p_i − p_j``, and
      ``neighbour_velocity`` ``(E, 2)`` when ``neighbour_velocities=True``;
    - ``field_gradient`` ``(N, 2)``, ``field_hessian`` ``(N, 2, 2)``, ``field_rate`` ``(N, 2)``:
      the summed field of obstacles and non-neighbour robots (zero without avoidance);
    - ``has_leader`` ``(N,)`` bool and the virtual leader's reference (zeros where there is
      none): ``leader_position``, ``leader_velocity``, ``leader_accel``, ``leader_jerk``
      ``(N, 2)``, ``leader_heading``, ``leader_speed``, ``leader_speed_rate``,
      ``leader_turn_rate``, ``leader_turn_accel`` ``(N,)``;
    - with ``sensing_radius=R`` (m, > 0), every other robot and obstacle whose shape lies
      within ``R`` of the robot's (closest-point distance between the real shapes, from
      parry), flat, ``S`` entries robot by robot: ``sensed_robot`` ``(S,)`` the robot ``i``
      that senses; ``sensed_index`` ``(S,)`` the other robot ``j``, or the obstacle's index in
      the scenario's ``[[obstacles]]`` where ``sensed_is_obstacle`` ``(S,)``;
      ``sensed_is_neighbour`` ``(S,)`` whether ``j`` is a graph neighbour of ``i``;
      ``sensed_relative_position`` ``(S, 2)`` ``p_i − p_j`` (for an obstacle ``p_i − q``,
      ``q`` its closest point); ``sensed_distance`` ``(S,)`` (negative: overlapping, by that
      depth); ``sensed_normal`` ``(S, 2)`` unit, at the other's closest point, towards ``i``;
      ``sensed_velocity`` ``(S, 2)`` ``ṗ_j`` (zero for obstacles). These are the
      ``SensedEntry`` values a Rust law gets from ``LawView::for_each_sensed``.

    With ``law_kind="force"`` it returns the ``(N, 2)`` forces ``τ`` (wheel forces
    ``(F_R, F_L)`` or world forces), or a dict with ``"force"`` and, for the adaptive law
    (15)-(16) to run, ``"regressor"`` ``(N, 2, P)`` and ``"s"`` ``(N, 2)`` (without them ``θ̂``
    stays at ``θ̂(0)``), and optionally ``"nu_d"`` ``(N, 2)`` and ``"grad"`` ``(N, 2)`` (the
    potential's gradient, which the Lyapunov figure reads; NaN without). With
    ``law_kind="velocity"`` it returns desired velocities: ``(N, 2)`` ``ṗ_d`` (or
    ``{"velocity": ...}``) or ``{"speed": (N,), "turn_rate": (N,)}`` ``(u_d, ω_d)``, which the
    paper's dynamic adaptive layer (42)-(45) with (15)-(16) closes on every plant, through the
    scenario's ``[safety]`` filter when it has one, as for a Rust ``KinematicLaw`` (its
    filter starts at the law's first velocity: the law is called once at ``t = 0`` before the
    run). A force law on the kinematic plant, which applies no force, is refused
    (``ValueError``). An
    exception in the law stops the run and is raised again here; so is an answer of the wrong
    shape (``ValueError``). ``Result.law_calls`` counts the calls.

    The GIL is released during the run: several threads can run at once. Ctrl-C (SIGINT) on
    the main thread stops the run within about 50 ms of wall time and raises
    ``KeyboardInterrupt``; an unfinished recording is removed.

    A run that stops early (a state that became non-finite, a divergence) is returned, not
    raised: ``completed`` is False, ``error`` says why and the arrays hold every sample up to
    the stop, as the CLI's files do.
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"run: a Scenario from flotilla.load, not {type(scenario).__name__}")
    path = None
    if rerun is not None:
        path = os.fspath(rerun)
        parent = os.path.dirname(path)
        if parent:
            os.makedirs(parent, exist_ok=True)
    if law is not None and not callable(law):
        raise TypeError(f"run: law must be a callable, not {type(law).__name__}")
    out = _flotilla.run(scenario, plant, path, law, law_kind, neighbour_velocities, sensing_radius)
    if out["viewer_error"]:
        warnings.warn(out["viewer_error"], RuntimeWarning, stacklevel=2)
    return _result(scenario, out)


def _result(scenario: Scenario, out: Dict[str, Any]) -> Result:
    return Result(
        scenario=scenario,
        plant=out["plant"],
        t=out["t"],
        poses=out["poses"],
        velocities=out["velocities"],
        estimates=out["estimates"],
        forces=out["forces"],
        metrics=json.loads(out["metrics_json"]),
        status=out["status"],
        error=out["error"],
        law_calls=out["law_calls"],
    )


class Simulation:
    """A run driven step by step, for interactive and learning use: you give the commands of
    each step, as a law would return them, and get the views of the next one.

    ::

        sim = flotilla.Simulation(scenario, plant="physics")   # or "ideal" (RK4), "kinematic"
        views = sim.observe()              # the views a law gets (see flotilla.run), at sim.t
        while not sim.done:
            views = sim.step(my_policy(views))   # held over one step; the next views, or None
        r = sim.result()                   # a flotilla.Result, as flotilla.run returns

    One step is one step of the plant: ``dt_secs`` on the ideal plant with RK4, one accepted
    step of an error-controlled integrator (``dopri5``, ``dop853``: it chooses its own steps),
    one control period on physics, ``dt_secs`` on the kinematic plant. The
    commands are held over it (zero-order hold) and everything else is as in ``flotilla.run``
    with ``law=``: ``law_kind="force"`` takes forces (with ``"regressor"`` and ``"s"`` for the
    adaptive law), ``law_kind="velocity"`` desired velocities closed by the adaptive layer
    (42)-(45). An answer of the wrong shape raises ``ValueError`` and leaves the step untaken.
    With ``[physics] concurrent_control = true`` in the scenario the plant models one period of
    computation delay, as for every law: the commands given at a step act over the next one.
    The forces recorded at ``t = 0`` are the first step's commands, and a velocity law's
    filter starts at the first velocities given (``ξ(0) = ν_d(0)``), as ``flotilla.run`` starts
    it at the law's first answer.

    It is a thin wrapper of the Rust ``sim::Simulation``, on the calling thread (no thread of
    its own; a step holds the GIL): the same loop, schedule and checks as ``flotilla.run`` and
    the CLI. ``close()`` (or leaving a ``with`` block) ends it where it is, and ``result()``
    then has the samples up to there (``completed`` False, ``error`` says it was closed).
    Ctrl-C is Python's own between steps.
    """

    def __init__(
        self,
        scenario: Scenario,
        plant: str = "ideal",
        law_kind: str = "force",
        neighbour_velocities: bool = False,
        sensing_radius: float = 0.0,
    ) -> None:
        if not isinstance(scenario, Scenario):
            raise TypeError(f"Simulation: a Scenario from flotilla.load, not {type(scenario).__name__}")
        self.scenario = scenario
        self._native = _flotilla.Simulation(scenario, plant, law_kind, neighbour_velocities, sensing_radius)

    def observe(self) -> Optional[Dict[str, Any]]:
        """The views at the start of the next step (see ``flotilla.run``), or None once done."""
        return self._native.observe()

    def step(self, commands: Any) -> Optional[Dict[str, Any]]:
        """Holds ``commands`` over the next step, takes it, and returns the next views (None
        once the run is over)."""
        return self._native.step(commands)

    @property
    def t(self) -> float:
        """Simulated time at the start of the next step, s."""
        return self._native.t

    @property
    def steps(self) -> int:
        """Steps taken."""
        return self._native.steps

    @property
    def done(self) -> bool:
        """Whether the run is over (its end reached, or closed)."""
        return self._native.done

    def close(self) -> None:
        """Ends the run where it is; ``result()`` then holds its samples up to there."""
        self._native.close()

    def result(self) -> Result:
        """The run as ``flotilla.run`` returns it; closes the run first if it is not over."""
        if not self.done:
            self.close()
        return _result(self.scenario, self._native.result())

    def __enter__(self) -> "Simulation":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@dataclass(frozen=True, eq=False)
class StudyResult:
    """A study's tables, as ``flotilla study`` writes them: ``runs`` is ``runs.csv`` (one row
    per run and plant), ``summary`` is ``summary.csv`` (one row per grid point, plant and
    metric), both read by pandas from the files the study wrote into ``folder``."""

    runs: "pandas.DataFrame"
    summary: "pandas.DataFrame"
    #: The study's folder (``None`` when it went to a temporary folder, removed since).
    folder: Optional[str]
    #: Runs whose plant stopped or whose scenario was refused.
    failed: int


def study(
    source: Union[str, os.PathLike],
    jobs: int = 0,
    out: Optional[Union[str, os.PathLike]] = None,
    *,
    name: Optional[str] = None,
) -> StudyResult:
    """Runs a study (a study file, or its TOML text: a ``str`` with a newline, named ``name``,
    whose ``scenario = "..."`` is read relative to that name's folder, default the current
    one) as ``flotilla study FILE --out OUT --jobs JOBS`` does, and returns its tables as
    DataFrames (needs pandas).

    ``out`` keeps the study's folder (``runs.csv``, ``summary.csv``, ``study.json``, each run's
    files); without it the study runs in a temporary folder that is removed afterwards.
    ``jobs`` runs at once (0: one per core). The GIL is released while it runs. Ctrl-C on the
    main thread stops it within about 50 ms of wall time and raises ``KeyboardInterrupt``: the
    runs done are kept, the run under way is discarded, and a resume can finish the study.
    """
    import tempfile

    try:
        import pandas as pd
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("flotilla.study needs pandas: pip install pandas") from e
    is_text = isinstance(source, str) and "\n" in source
    text_name = os.path.abspath(name or "study.toml")

    def go(folder: str) -> StudyResult:
        _, _, failed, _ = _flotilla.study(
            source if is_text else os.fspath(source), is_text, text_name, folder, jobs
        )
        return StudyResult(
            runs=pd.read_csv(os.path.join(folder, "runs.csv")),
            summary=pd.read_csv(os.path.join(folder, "summary.csv")),
            folder=None if out is None else folder,
            failed=failed,
        )

    if out is not None:
        return go(os.fspath(out))
    with tempfile.TemporaryDirectory(prefix="flotilla-study-") as tmp:
        return go(os.path.join(tmp, "study"))


@dataclass(frozen=True, eq=False)
class Comparison:
    """A comparison of plants, as ``flotilla compare --plants`` writes it: ``summary`` is
    ``comparison.json`` as a dict (each plant's metrics, the largest deviation per robot),
    ``deviation`` is ``comparison.csv`` (the second plant against the first: one row per output
    time and robot) and ``others`` maps a third plant to its ``comparison_<plant>.csv``."""

    plants: Tuple[str, ...]
    summary: dict
    deviation: "pandas.DataFrame"
    others: dict
    #: The comparison's folder (``None`` when it went to a temporary folder, removed since).
    folder: Optional[str]

    @property
    def max_position_deviation_m(self) -> float:
        """The largest position deviation of the second plant from the first, m."""
        return self.summary["max_position_deviation_m"]


def compare(
    scenario: Scenario,
    plants: Iterable[str] = ("ideal", "physics"),
    out: Optional[Union[str, os.PathLike]] = None,
) -> Comparison:
    """Runs ``scenario`` on two or three ``plants`` (the reference first) and compares every
    plant with the first, as ``flotilla compare --plants ideal,physics[,kinematic]`` does; the
    tables are the CLI's files, read by pandas (needed).

    ``out`` keeps the files (``comparison.json``, ``comparison.csv``,
    ``comparison_<plant>.csv``); without it they go to a temporary folder, removed afterwards.
    Fewer than two plants, a plant twice or an unknown one raise ``ValueError`` with the CLI's
    message. The GIL is released while the plants run; Ctrl-C on the main thread stops the
    run under way within about 50 ms of wall time and raises ``KeyboardInterrupt`` (no file is
    written).
    """
    import tempfile

    try:
        import pandas as pd
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("flotilla.compare needs pandas: pip install pandas") from e
    if isinstance(plants, str):
        plants = plants.split(",")
    plants = tuple(str(p).strip() for p in plants)

    def go(folder: str) -> Comparison:
        files = _flotilla.compare(scenario, list(plants), folder)
        with open(files[0], encoding="utf-8") as f:
            summary = json.load(f)
        others = {
            os.path.basename(p)[len("comparison_") : -len(".csv")]: pd.read_csv(p) for p in files[2:]
        }
        return Comparison(
            plants=plants,
            summary=summary,
            deviation=pd.read_csv(files[1]),
            others=others,
            folder=None if out is None else folder,
        )

    if out is not None:
        return go(os.fspath(out))
    with tempfile.TemporaryDirectory(prefix="flotilla-compare-") as tmp:
        return go(tmp)


def has_rerun() -> bool:
    """Whether this build can write Rerun recordings (``run(..., rerun=)``)."""
    return _flotilla.has_rerun()


def recording_contents(path: Union[str, os.PathLike]) -> Dict[str, Tuple[int, int]]:
    """What a Rerun recording (``.rrd``, from ``run(..., rerun=)`` or ``flotilla run
    --rerun-save``) holds, without a viewer: ``{entity path: (rows on a timeline, static
    rows)}``, e.g. ``"/world/robots/0/shape"`` or ``"/plots/tracking_error/0"``. Raises
    ``OSError`` for a file that is missing or not a recording, and ``RuntimeError`` in a build
    without Rerun (``has_rerun()`` is False)."""
    if not _flotilla.has_rerun():
        raise RuntimeError("recording_contents: this flotilla was built without Rerun support")
    return dict(_flotilla.recording_contents(os.fspath(path)))
