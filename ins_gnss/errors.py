"""The exception type for bad user input, InputError (the CLI turns it into one line and exit
status 2), and its kind for files that contradict each other, PlausibilityError with the Finding
it carries (plausibility.py and plausibility_gnss.py make them)."""
from __future__ import annotations

from dataclasses import dataclass


class InputError(ValueError):
    """Bad input: the message names the file, row or key and what is wrong with it."""


@dataclass(frozen=True)
class Finding:
    """What the files show (`problem`) and the likely cause; `path` is the file blamed.
    Decisive findings stop a run before it starts; the others only help name a cause, and
    those with `note` are worth a note line even when the run passes (its start is wrong)."""
    path: str
    problem: str
    cause: str
    decisive: bool = True
    note: bool = False

    def message(self) -> str:
        return f"{self.path}: {self.problem}; likely cause: {self.cause}"


class PlausibilityError(InputError):
    """Files that contradict each other (a run that must not pass as a solution)."""

    def __init__(self, finding: Finding, escape="--force navigates anyway"):
        super().__init__(f"{finding.message()} ({escape})")
        self.finding = finding
