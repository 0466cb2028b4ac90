"""The one error type for bad user input: file, field, what is wrong."""
from __future__ import annotations

from pathlib import Path


class InputError(Exception):
    """Bad input that must end the run before anything starts (exit code 2).

    Rendered as exactly one line: ``FILE: FIELD: PROBLEM``.
    """

    def __init__(self, file: str | Path, field: str, problem: str):
        self.file = _printable(str(file))
        self.field = _printable(field)
        self.problem = _printable(" ".join(str(problem).split()))
        super().__init__(self.line())

    def line(self) -> str:
        return f"{self.file}: {self.field}: {self.problem}"


def _printable(text: str) -> str:
    """Bytes from a corrupt file (control characters, undecodable surrogates) as escapes: one printable line."""
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text)
