"""Which column of a log holds what: the canonical names, the names real loggers write, and the user's own.

Each role (``t``; ``q1…qN``, ``dq…``, ``ddq…`` in the model's joint order;
``fx fy fz mx my mz``) is found, in this order:

1. a column the user names for it (``ReadOptions.columns``: ``{"t": "stamp"}``);
2. its canonical name (``t``, ``q1`` or ``q_<joint>``, ``fx``): a canonical log
   reads as it always has, whatever other columns it carries;
3. an alias, compared case-insensitively with separators (``. - / space``)
   read as ``_`` and a unit suffix (``[N]``, ``_s``, ``(rad)``) left off:
   ``time``, ``timestamp``, ``header.stamp``; ``joint_1``, ``j1``, ``joint1_pos``,
   the joint's own name (``shoulder_joint``, ``shoulder_joint_position``);
   ``joint_1_vel``, ``qd1``; ``Fx``, ``force.x``, ``wrench.force.x``; ``Tx``,
   ``torque_x``, ``wrench.torque.x``. Two columns that fit one role are an
   error naming both.

`ColumnMap.renamed` lists the roles found by alias or by the user, for the
run to say once and record.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass

from ..base.contract import WRENCH_COLUMNS
from ..base.errors import InputError, option
from ..robot.model import RobotModel

_SEPARATORS = re.compile(r"[\s./:\-\[\]()]+")
_UNIT = re.compile(r"_(s|sec|secs|seconds|ms|us|ns|n|nm|n_m|newton|rad|rad_s|rad_s2|rad_s_2|deg|degrees|mm|m)$")

TIME_ALIASES = ("t", "time", "timestamp", "time_stamp", "stamp", "header_stamp", "ros_time", "times")


def normalized(name: str) -> str:
    """A column name as aliases are compared: lower case, separators as ``_``, none at the ends."""
    return _SEPARATORS.sub("_", name.strip().lower()).strip("_")


def _forms(name: str) -> set[str]:
    """The name normalized, with and without a unit suffix (``fx_n`` is also ``fx``)."""
    n = normalized(name)
    return {n, _UNIT.sub("", n)}


# per kind: prefixes before a joint's number (q1, joint_1), suffixes after a joint (joint_1_pos, elbow_vel),
# words before a joint's name (position_elbow)
_JOINT_WORDS = {
    "q": (("q", "joint", "j", "pos", "position"), ("pos", "position"), ("q", "pos", "position")),
    "dq": (("dq", "qd", "vel", "velocity"), ("vel", "velocity"), ("dq", "qd", "vel", "velocity")),
    "ddq": (("ddq", "qdd", "acc", "acceleration"), ("acc", "acceleration"), ("ddq", "qdd", "acc", "acceleration")),
}


def _joint_aliases(k: int, joint: str, kind: str) -> set[str]:
    """Aliases of joint ``k`` (1-based) named ``joint`` for ``kind`` ``q``, ``dq`` or ``ddq``."""
    j = normalized(joint)
    prefixes, suffixes, words = _JOINT_WORDS[kind]
    out = {f"{p}{k}" for p in prefixes} | {f"{p}_{k}" for p in prefixes}
    out |= {f"{base}_{s}" for base in (f"joint{k}", f"joint_{k}", f"j{k}", f"j_{k}", j) for s in suffixes}
    out |= {f"{w}_{j}" for w in words}
    if kind == "q":
        out.add(j)  # a column named after the joint itself holds its position
    return out


def _wrench_aliases(axis: str) -> set[str]:
    """Aliases of ``fx`` … ``mz``."""
    kind, a = axis[0], axis[1]
    words: tuple[str, ...] = ("f", "force", "wrench_force") if kind == "f" else \
        ("m", "t", "tau", "torque", "moment", "wrench_torque", "wrench_moment")
    return {f"{w}{a}" for w in words} | {f"{w}_{a}" for w in words}


@dataclass(frozen=True)
class ColumnMap:
    """Which file columns hold what (resolved once from the header).

    ``renamed``: ``(role, column)`` for the roles found by alias or named by the user.
    """

    t: str
    q: tuple[str, ...]
    dq: tuple[str, ...] | None
    ddq: tuple[str, ...] | None
    wrench: tuple[str, ...]
    beyond: tuple[str, ...] = ()  # joint columns numbered past the model's joints (q7 for six): said, not read
    renamed: tuple[tuple[str, str], ...] = ()

    @property
    def all(self) -> list[str]:
        cols = [self.t, *self.q, *self.wrench]
        cols += list(self.dq or ()) + list(self.ddq or ())
        return cols

    def note(self) -> str | None:
        """One line saying which columns were read for which roles, when any was not canonical."""
        if not self.renamed:
            return None
        return "columns read as " + ", ".join(f"{role} = {column}" for role, column in self.renamed)


def _shown(names: list[str]) -> str:
    return ", ".join(names[:12]) + (" …" if len(names) > 12 else "")


def find_time_column(names: list[str], given: Mapping[str, str] | None = None) -> str | None:
    """The time column of a header without a model: the one named for ``t``, ``t`` itself, or its one alias."""
    if given and "t" in given:
        return given["t"] if given["t"] in names else None
    if "t" in names:
        return "t"
    fits = [n for n in names if _forms(n) & set(TIME_ALIASES)]
    return fits[0] if len(fits) == 1 else None


def resolve_columns(names: list[str], model: RobotModel, source: str,
                    given: Mapping[str, str] | None = None, part: str = "log",
                    from_file: frozenset[str] = frozenset()) -> ColumnMap:
    """Map the header of a log onto the model's joints and the wrench (see the module docstring).

    Args:
        names: the header, as the file has it.
        given: columns the user names for roles (``{"t": "stamp", "q1": "shoulder"}``).
        part: ``log`` (joints and wrench), ``joints`` (the joint file of a pair: no wrench) or
            ``wrench`` (the wrench file of a pair: no joints).
        from_file: the roles of ``given`` the model file's ``[columns]`` table names (the messages say so).

    Raises:
        InputError: a role without a column, a named column the file lacks, a role two columns fit,
            or one column read for two roles.
    """
    present = set(names)
    n = model.n_coordinates
    given = dict(given or {})
    roles = ["t", *(f"{p}{k + 1}" for p in ("q", "dq", "ddq") for k in range(n)), *WRENCH_COLUMNS]
    unknown = [r for r in given if r not in roles]
    if unknown:
        raise InputError(source, option("read.columns"), f"roles among t, q1…q{n}, dq1…, ddq1…, fx…mz, got "
                         f"{', '.join(unknown)}")
    for role, column in given.items():
        if column not in present:
            by = "the model file's [columns] table" if role in from_file else option("read.columns")
            raise InputError(source, "header", f"a column {column!r} (named for {role} by {by}); found "
                             f"{_shown(names)}")
    by_form: dict[str, list[str]] = {}
    for name in names:
        for form in _forms(name):
            by_form.setdefault(form, []).append(name)
    renamed: list[tuple[str, str]] = []

    def find(role: str, canonical: tuple[str, ...], aliases: set[str]) -> str | None:
        if role in given:
            renamed.append((role, given[role]))
            return given[role]
        for c in canonical:
            if c in present:
                return c
        fits = sorted({c for a in aliases for c in by_form.get(a, [])}, key=names.index)
        if len(fits) > 1:
            raise InputError(source, "header", f"one column for {role}, found {len(fits)} that fit: "
                             f"{', '.join(fits)}; name the one to read with {option('read.columns', {role: fits[0]})}")
        if fits:
            renamed.append((role, fits[0]))
            return fits[0]
        return None

    t = find("t", ("t",), set(TIME_ALIASES))
    if t is None and {"event_id", "t_start", "t_end"} <= present:
        raise InputError(source, "header", "a log (t, q1…, fx…mz); this is a ground-truth table (event_id, t_start, "
                         f"t_end, …): give it as the truth, {option('truth')}")
    if t is None:
        raise InputError(source, "header", f"a column 't' (time, s) or one named like it (time, timestamp, "
                         f"header.stamp); found {_shown(names)}: name it with {option('read.columns', {'t': 'NAME'})}")

    def group(kind: str, required: bool) -> tuple[str, ...] | None:
        found = [find(f"{kind}{k + 1}", (f"{kind}{k + 1}", f"{kind}_{j}"), _joint_aliases(k + 1, j, kind))
                 for k, j in enumerate(model.coordinate_names)]
        if all(c is not None for c in found):
            return tuple(c for c in found if c is not None)
        if any(c is not None for c in found) and (required or kind != "q"):
            missing = [f"{kind}{k + 1}" for k, c in enumerate(found) if c is None]
            raise InputError(source, "header", f"a column for every joint's {kind} (the model has {n} joints: "
                             f"{kind}1…{kind}{n} or {kind}_{model.coordinate_names[0]}…); none for "
                             f"{', '.join(missing)}")
        if required:
            raise InputError(source, "header", f"joint columns q1…q{n} or q_{model.coordinate_names[0]}… (or "
                             f"joint_1…, the joints' names); found {_shown(names)}")
        return None

    q = group("q", True) if part != "wrench" else ()
    assert q is not None  # required: group() has raised without them
    wrench = [find(c, (c,), _wrench_aliases(c)) for c in WRENCH_COLUMNS] if part != "joints" else []
    missing = [c for c, w in zip(WRENCH_COLUMNS, wrench, strict=False) if w is None]
    if missing:
        raise MissingColumns(source, "header", f"wrench columns fx fy fz mx my mz (or Fx…Tz, force.x…torque.z); "
                             f"missing {', '.join(missing)}", tuple(missing))
    dq = group("dq", False) if part != "wrench" else None
    ddq = group("ddq", False) if dq is not None else None
    if dq is None and part != "wrench" and group("ddq", False) is not None:
        raise InputError(source, "header", "dq columns alongside the ddq columns")
    used: dict[str, str] = {}
    wrench_columns = tuple(w for w in wrench if w is not None)
    assigned = [("t", t), *zip(WRENCH_COLUMNS, wrench_columns, strict=False)]
    for kind, columns in (("q", q), ("dq", dq), ("ddq", ddq)):
        assigned += [(f"{kind}{k + 1}", c) for k, c in enumerate(columns or ())]
    for role, column in assigned:
        if column in used:
            raise InputError(source, "header", f"one column per role; {column} is read for both {used[column]} and "
                             f"{role}: name the columns with {option('read.columns')}")
        used[column] = role
    beyond = tuple(c for c in names if re.fullmatch(r"d{0,2}q([0-9]+)", c) and int(c.lstrip("dq")) > n)
    return ColumnMap(t, q, dq, ddq, wrench_columns, beyond, tuple(renamed))


class MissingColumns(InputError):
    """A table without the columns of some roles (``roles``): a log without its wrench, say."""

    def __init__(self, source: str, place: str, expected: str, roles: tuple[str, ...]) -> None:
        super().__init__(source, place, expected)
        self.roles = roles


def beyond_note(columns: ColumnMap, model: RobotModel) -> str | None:
    """The warning for joint columns numbered past the model's joints (a log of another robot?), or None."""
    if not columns.beyond:
        return None
    return (f"the log has joint columns beyond the model's {model.n_coordinates} joints "
            f"({', '.join(columns.beyond[:6])}{' …' if len(columns.beyond) > 6 else ''}): they are not read; "
            "if the log is of another robot, give its model")
