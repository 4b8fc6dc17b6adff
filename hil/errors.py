"""One exception tree for the loop's machinery; the CLI turns each into one line and an exit
code."""

from __future__ import annotations

from dataclasses import dataclass


class HilError(Exception):
    """Base of every error hilbench raises on purpose."""


@dataclass
class Problem:
    """One thing wrong with a user's file: where, what was found, what was expected."""

    file: str
    key: str
    value: object
    expected: str

    def __str__(self) -> str:
        shown = repr(self.value) if self.value is not None else "missing"
        if len(shown) > 300:  # a 100,000-character value is named, not printed
            shown = f"{shown[:200]}... ({len(shown)} characters)"
        return f"{self.file}: {self.key} = {shown}: expected {self.expected}"


class ConfigError(HilError):
    """A scenario, binding or other user file is wrong; holds every problem found at once."""

    def __init__(self, problems: list[Problem]) -> None:
        self.problems = list(problems)
        super().__init__("\n".join(str(p) for p in self.problems))

    def __reduce__(self) -> tuple:
        """Pickled with its problems (a supervised run's worker sends it to the parent)."""
        return (type(self), (self.problems,))


class FmuError(HilError):
    """An FMU call failed or the FMU cannot be loaded; names the FMU and the call."""


class FmuBuildError(HilError):
    """A built-in plant's FMU could not be built; names the plant folder or file and the cause."""


class LinkError(HilError):
    """A transport could not be opened or used."""


class LinkTimeout(LinkError):
    """The peer did not answer within the wall-clock timeout."""


class ControllerError(HilError):
    """The controller process could not be started, or died."""
