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


class OptionError(InputError):
    """An option whose value is outside what it may be.

    Args:
        field: the option as the library names it, ``group.field`` of the option objects
            (``detection.k_on``, ``read.angles``) or a function's parameter (``sensor_pose``).
        expected: what it should have been, and what it got.

    The message names the option as `option` does; the command line shows its
    flag instead (``--k-on``).
    """

    def __init__(self, field: str, expected: str) -> None:
        self.field = field
        super().__init__(option(field), "", expected)


def option(field: str, value: object = None) -> str:
    """How a message names an option: ```field``` or ```field=value```, in backquotes.

    The library speaks of its option fields; the command line rewrites each such
    name into its flag (``--angles deg``) in one place, so neither side states the other's names.
    """
    return f"`{field}`" if value is None else f"`{field}={value!r}`"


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
        if path.is_symlink():
            raise InputError(path, "", f"{what}; this is a symbolic link that loops or leads nowhere")
        raise InputError(path, "", f"{what}; there is no file by that name (not found)")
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


def check_number(field: str, value: object, low: float | None = None, high: float | None = None, *,
                 above: bool = False, integer: bool = False, what: str = "") -> None:
    """``value`` is a finite number (an integer when asked) within ``[low, high]`` (``(low, …`` when
    ``above``), or an `OptionError` naming the option ``field`` and what it got, in plain numbers."""
    import math

    kind = "a whole number" if integer else "a number"
    bound = ""
    if low is not None:
        bound = f" above {low:g}" if above else f" of at least {low:g}"
    if high is not None:
        bound += f"{' and' if bound else ''} at most {high:g}"
    expected = f"{kind}{bound}{f' ({what})' if what else ''}"
    try:
        v = float(value)  # type: ignore[arg-type]  # anything float() takes; the rest is the error below
    except (TypeError, ValueError):
        raise OptionError(field, f"{expected}, got {value!r}") from None
    shown = f"{v:g}" if math.isfinite(v) else str(v)
    if not math.isfinite(v) or (integer and v != int(v)):
        raise OptionError(field, f"{expected}, got {shown}")
    if low is not None and (v <= low if above else v < low):
        raise OptionError(field, f"{expected}, got {shown}")
    if high is not None and v > high:
        raise OptionError(field, f"{expected}, got {shown}")
