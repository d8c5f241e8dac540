"""The exceptions `collide` raises.

Every error a user can cause (bad file, unknown link, wrong units) is a
`CollideError`. Its message is one line naming the file, the place in it and
what was expected; `cli/` prints it and exits with status 2. Anything else
escaping the library is a bug.
"""

from __future__ import annotations

from pathlib import Path


class CollideError(Exception):
    """Base class of every error caused by input rather than by a bug."""


class InputError(CollideError):
    """A log, table or option that does not satisfy the data contract.

    Args:
        source: the file (or option) at fault.
        place: where in it: a row, column, record or field ("" when whole).
        expected: what should have been there, phrased for the user.
    """

    def __init__(self, source: str | Path, place: str, expected: str) -> None:
        self.source = str(source)
        self.place = place
        self.expected = expected
        where = f"{self.source}: {place}: " if place else f"{self.source}: "
        super().__init__(where + expected)


class ModelError(InputError):
    """A robot model file (URDF or model TOML/JSON) that cannot be used."""


class UnknownLinkError(CollideError):
    """A link or joint name the model does not have."""

    def __init__(self, name: str, known: list[str] | tuple[str, ...], what: str = "link") -> None:
        self.name = name
        shown = ", ".join(known[:12]) + (" …" if len(known) > 12 else "")
        super().__init__(f"unknown {what} '{name}': the model has {shown}")
