"""Errors in user files, carried as data so that the CLI prints them in one place."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a file: where (field path and line) and what."""

    field: str
    message: str
    line: int | None = None


@dataclass
class SpecError(Exception):
    """A user file is invalid; every problem found is listed."""

    path: str
    problems: list[Problem] = field(default_factory=list)

    def lines(self) -> list[str]:
        out = []
        for p in self.problems:
            where = f"{self.path}:{p.line}" if p.line else self.path
            out.append(f"{where}: {p.field}: {p.message}" if p.field else f"{where}: {p.message}")
        return out

    def __str__(self) -> str:
        return "\n".join(self.lines())


class FieldError(ValueError):
    """Raised by model validators to name the offending field path precisely."""

    def __init__(self, path: tuple, message: str):
        super().__init__(message)
        self.path = tuple(path)
        self.message = message
