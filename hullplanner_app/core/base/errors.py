"""Errors that reach the operator as one plain sentence."""

from __future__ import annotations

import os


class InputError(Exception):
    """Bad input: a file that cannot be used, or a parameter out of range.

    The message is one sentence that names the file (when there is one) and the
    problem; the CLI prints it and exits 2, the GUI shows it in a message box.
    """

    def __init__(self, problem: str, path: str | os.PathLike | None = None):
        self.path = None if path is None else os.fspath(path)
        self.problem = problem.rstrip(".")
        super().__init__(self.sentence())

    def sentence(self) -> str:
        if self.path is None:
            return self.problem[:1].upper() + self.problem[1:] + "."
        return f"{self.path}: {self.problem}."


class Cancelled(Exception):
    """The operator cancelled a long computation (meshing, alignment, planning)."""
