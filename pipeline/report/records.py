"""The events as typed records: `Event` (one contact) and `Events` (a log's, with its events.json document).

What `ftcollide.locate`, `ftcollide.evaluate` and `RunResult.events` give a
notebook: frozen records with units in their names, and ``to_frame()`` for
pandas. The document itself stays the contract (``schemas/events.schema.json``).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, overload

from ..stages.events import EventRecord, EventsDocument, flat_rows

if TYPE_CHECKING:
    import pandas as pd

Vector3 = tuple[float, float, float]


def _vector(v: Sequence[float] | None) -> Vector3 | None:
    return None if v is None else (float(v[0]), float(v[1]), float(v[2]))


@dataclass(frozen=True)
class Event:
    """One detected contact (docs/reference.md, "Formats"): when, how hard, where, how sure.

    Times in s in the log's own time base; ``force`` and ``moment`` (N, N·m)
    the wrench it was located from, and ``point`` and ``normal`` the contact,
    in the base frame B at the peak; ``point`` None when no point could be
    given (``reason`` says why). The truth fields are None until evaluated.
    ``record`` is the event's entry of events.json, with every field.
    """

    id: str
    t_onset: float
    t_peak: float
    t_end: float
    peak_force_n: float
    force_n: Vector3
    moment_nm: Vector3
    link: str | None
    case: str
    point_m: Vector3 | None
    normal: Vector3 | None
    line_miss_m: float | None
    uncertainty_m: float | None
    reason: str | None
    t_alarm: float | None
    truth_id: str | int | None
    distance_error_m: float | None
    on_true_link: bool | None
    record: EventRecord = dataclasses.field(repr=False, compare=False)

    @classmethod
    def from_record(cls, e: EventRecord) -> Event:
        force, moment = _vector(e["force"]), _vector(e["moment"])
        assert force is not None and moment is not None  # every event has its wrench
        return cls(e["id"], e["t_onset"], e["t_peak"], e["t_end"], e["peak_force"], force, moment, e["link"],
                   e["case"], _vector(e["point"]), _vector(e["normal"]), e["line_miss"], e["uncertainty_m"],
                   e["reason"], e.get("t_alarm"), e.get("truth_id"), e.get("distance_error"), e.get("on_true_link"),
                   e)


class Events(Sequence[Event]):
    """The events of one log, as typed records, with the events.json document they come from.

    A sequence: ``len(events)``, ``events[0]``, ``for e in events``. ``summary``
    is summary.json's content; ``to_frame()`` the table of events.csv as a
    pandas DataFrame.
    """

    def __init__(self, document: EventsDocument) -> None:
        self.document = document
        self._events = tuple(Event.from_record(e) for e in document["events"])

    @overload
    def __getitem__(self, index: int) -> Event: ...

    @overload
    def __getitem__(self, index: slice) -> Sequence[Event]: ...

    def __getitem__(self, index: int | slice) -> Event | Sequence[Event]:
        return self._events[index]

    def __len__(self) -> int:
        return len(self._events)

    def __iter__(self) -> Iterator[Event]:
        return iter(self._events)

    def __repr__(self) -> str:
        located = sum(e.point_m is not None for e in self._events)
        return f"<Events: {len(self)} events, {located} located, from {self.document['source']['input']}>"

    @property
    def summary(self) -> dict[str, Any]:
        """summary.json: counts, and once evaluated, matches and errors (docs/reference.md)."""
        return self.document["summary"]

    def to_frame(self) -> pd.DataFrame:
        """One row per event, the columns of events.csv (vectors as ``point_x`` …; None as NaN)."""
        import pandas as pd

        header, rows = flat_rows(self.document)
        return pd.DataFrame(rows, columns=header)

    def to_json(self) -> str:
        """The events.json document, as `collide locate` writes it."""
        return json.dumps(self.document, indent=2, allow_nan=False) + "\n"
