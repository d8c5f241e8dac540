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


def check_input_file(path: str | Path, what: str) -> Path:
    """The path of an existing, non-empty input file, or an `InputError` saying which is wrong.

    Args:
        what: what the file should be, e.g. "a ground-truth table".
    """
    path = Path(path)
    if not path.exists():
        raise InputError(path, "", f"an existing file ({what})")
    if path.is_dir():
        raise InputError(path, "", f"{what}, not a folder")
    if path.stat().st_size == 0:
        raise InputError(path, "", f"{what}; the file is empty")
    return path


def finite_vector(value, n: int, source: str | Path, place: str, error: type[InputError] = InputError):
    """``value`` as n finite floats (numpy array), or ``error`` naming the field and what it got."""
    import numpy as np

    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise error(source, place, f"{n} numbers") from None
    if arr.size != n or not np.all(np.isfinite(arr)):
        raise error(source, place, f"{n} finite numbers, got {value!r}")
    return arr
