"""The exception a refused scenario raises (built by the native module)."""

from __future__ import annotations

import os
from typing import Optional


class ScenarioError(ValueError):
    """A scenario that flotilla refuses: the same refusal, word for word, as the CLI's.

    ``str(e)`` is the message ``flotilla check`` prints after ``error:``. The parts:

    * ``file``: the scenario file (or the name given to its text);
    * ``field``: the field path (``robots[2].pose``, ``controller.k_f``), or ``None`` for a
      file that cannot be read or is not TOML;
    * ``line``, ``column``: 1-based place of the field in the file; ``None`` where the value is
      not in the file (a field set by ``overrides``) or the file could not be read;
    * ``reason``: why.
    """

    def __init__(
        self,
        message: str,
        file: Optional[os.PathLike[str] | str] = None,
        field: Optional[str] = None,
        line: Optional[int] = None,
        column: Optional[int] = None,
        reason: str = "",
    ) -> None:
        super().__init__(message)
        self.message = message
        self.file = None if file is None else os.fspath(file)
        self.field = field
        self.line = line
        self.column = column
        self.reason = reason

    def __reduce__(self):  # picklable, for multiprocessing
        return (
            type(self),
            (self.message, self.file, self.field, self.line, self.column, self.reason),
        )
