"""Type stubs of the native module (python/src/lib.rs). Use the ``flotilla`` package."""

from os import PathLike
from typing import Any, Callable, Mapping, Optional, Sequence, Tuple

__version__: str

class Scenario:
    """A validated scenario (immutable). Made by ``flotilla.load``."""

    @property
    def name(self) -> str: ...
    @property
    def source(self) -> str: ...
    @property
    def kind(self) -> str:
        """``"unicycle"`` or ``"point_mass"``."""
    @property
    def robots(self) -> int: ...
    @property
    def parameters(self) -> int:
        """Estimated parameters per robot: 3 (unicycles) or 1 (point masses)."""
    @property
    def leader_robots(self) -> list[int]: ...
    @property
    def duration_secs(self) -> float: ...
    @property
    def dt_secs(self) -> float: ...
    @property
    def physics_dt_secs(self) -> float: ...
    @property
    def output_every_secs(self) -> float: ...
    @property
    def samples(self) -> int:
        """Output samples of a run, ``t = 0`` included."""
    def with_overrides(self, overrides: Mapping[str, Any] | Sequence[Tuple[str, Any]]) -> Scenario: ...

def load_file(path: str | PathLike[str], overrides: Sequence[Tuple[str, Any]]) -> Scenario: ...
def load_text(text: str, name: str, overrides: Sequence[Tuple[str, Any]]) -> Scenario: ...
def run(
    scenario: Scenario,
    plant: str = "ideal",
    rerun: Optional[str] = None,
    law: Optional[Callable[[dict[str, Any]], Any]] = None,
    law_kind: str = "force",
    neighbour_velocities: bool = False,
) -> dict[str, Any]: ...
def has_rerun() -> bool: ...
def study(
    source: str, is_text: bool, name: str, out: str, jobs: int = 0
) -> tuple[int, int, int, list[str]]: ...
def compare(scenario: Scenario, plants: list[str], out: str) -> list[str]: ...
