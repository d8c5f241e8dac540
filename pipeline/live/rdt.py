"""ATI's Raw Data Transfer (RDT) over UDP: what a Net F/T, an Ethernet Axia, a Schunk FTN-Axia or an OnRobot
HEX speaks on port 49152 (ATI Net F/T manual 9620-05, "UDP interface using RDT"; Ethernet Axia manual §12).

A client sends an 8-byte request, big-endian ``uint16 0x1234, uint16 command, uint32 sample_count``
(0: endless); the sensor answers with records of 36 bytes, big-endian ``uint32 rdt_sequence, uint32
ft_sequence, uint32 status, int32 Fx Fy Fz Tx Ty Tz`` in counts, one a datagram in real-time mode and
several in buffered mode. ``rdt_sequence`` counts the records sent (a gap is a loss); ``ft_sequence``
counts the sensor's internal samples and is its clock; a non-zero ``status`` is a warning (a monitor
condition, ``0x80010000``) or a fault. Counts become newtons and newton-metres by the counts per force and
per torque unit of the sensor's configuration page (``netftapi2.xml``: ``cfgcpf``, ``cfgcpt``, with the
units ``scfgfu``, ``scfgtu``), read over HTTP, or stated in the model file.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass

import numpy as np

from ..base.errors import InputError

PORT = 49152
MAGIC = 0x1234
STOP, START_REALTIME, START_BUFFERED, BIAS = 0x0000, 0x0002, 0x0003, 0x0042
REQUEST = struct.Struct(">HHI")
RECORD_BYTES = 36
RECORD = np.dtype([("rdt_sequence", ">u4"), ("ft_sequence", ">u4"), ("status", ">u4"), ("counts", ">i4", (6,))])
MONITOR_WARNING = 0x80010000  # a monitor condition (a threshold the sensor watches): said, the data still good
FT_RATE_HZ = 7000.0  # a Net F/T's internal rate, what ``ft_sequence`` counts in unless stated

FORCE_UNITS = {"N": 1.0, "lbf": 4.4482216152605, "klbf": 4448.2216152605, "kN": 1000.0, "kgf": 9.80665, "g": 9.80665e-3}
TORQUE_UNITS = {"N-m": 1.0, "Nm": 1.0, "N-mm": 1e-3, "Nmm": 1e-3, "lbf-in": 0.1129848290276167,
                "lbf-ft": 1.3558179483314004, "kgf-cm": 0.0980665, "kN-m": 1000.0, "g-cm": 9.80665e-5}


def request(command: int, count: int = 0) -> bytes:
    """The 8-byte request for ``command`` (`START_REALTIME`, ...), ``count`` records (0: endless)."""
    return REQUEST.pack(MAGIC, command, count)


def parse_request(data: bytes) -> tuple[int, int] | None:
    """``(command, count)`` of a request, or None when ``data`` is not one (wrong length or header)."""
    if len(data) != REQUEST.size:
        return None
    magic, command, count = REQUEST.unpack(data)
    return (command, count) if magic == MAGIC else None


def encode(rdt_sequence: np.ndarray, ft_sequence: np.ndarray, status: np.ndarray, counts: np.ndarray) -> bytes:
    """Records as one datagram (several in buffered mode): the sequences and status (k,), counts (k, 6)."""
    out = np.empty(len(rdt_sequence), dtype=RECORD)
    out["rdt_sequence"], out["ft_sequence"], out["status"] = rdt_sequence, ft_sequence, status
    out["counts"] = counts
    return out.tobytes()


class MalformedDatagram(ValueError):
    """A datagram that is not a whole number of RDT records."""


def decode(datagram: bytes) -> np.ndarray:
    """The records of a datagram (structured array of `RECORD`).

    Raises:
        MalformedDatagram: empty, or not a multiple of 36 bytes.
    """
    if not datagram or len(datagram) % RECORD_BYTES:
        raise MalformedDatagram(f"{len(datagram)} bytes, not a whole number of {RECORD_BYTES}-byte RDT records")
    return np.frombuffer(datagram, dtype=RECORD)


def status_text(status: int) -> str:
    """What a record's status word says, in words."""
    if status == 0:
        return "healthy"
    if status == MONITOR_WARNING:
        return f"0x{status:08X}: a monitor condition (a warning; the data are good)"
    return f"0x{status:08X}: a sensor fault (the manual's status word; the data may be wrong)"


@dataclass(frozen=True)
class Calibration:
    """Counts per force unit and per torque unit, and the units: how RDT counts become N and N·m."""

    counts_per_force: float
    counts_per_torque: float
    force_unit: str = "N"
    torque_unit: str = "N-m"
    source: str = "stated"

    def __post_init__(self) -> None:
        for name in ("counts_per_force", "counts_per_torque"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise InputError(self.source, name.replace("_", " "), f"a positive number of counts, got {value!r}")
        if self.force_unit not in FORCE_UNITS:
            raise InputError(self.source, "force unit", f"one of {', '.join(FORCE_UNITS)}, got {self.force_unit!r}")
        if self.torque_unit not in TORQUE_UNITS:
            raise InputError(self.source, "torque unit",
                             f"one of {', '.join(TORQUE_UNITS)}, got {self.torque_unit!r}")

    @property
    def scale(self) -> np.ndarray:
        """(6,): N (N·m) per count on each axis."""
        f = FORCE_UNITS[self.force_unit] / self.counts_per_force
        m = TORQUE_UNITS[self.torque_unit] / self.counts_per_torque
        return np.array([f, f, f, m, m, m])

    def to_si(self, counts: np.ndarray) -> np.ndarray:
        """(k, 6) counts → (k, 6) N and N·m."""
        return np.asarray(counts, dtype=float) * self.scale

    def to_counts(self, wrench: np.ndarray) -> np.ndarray:
        """(k, 6) N and N·m → (k, 6) counts (rounded, clipped to int32)."""
        c = np.round(np.asarray(wrench, dtype=float) / self.scale)
        return np.clip(c, -(2 ** 31), 2 ** 31 - 1).astype(np.int64)


def _field(text: str, tag: str) -> str | None:
    found = re.search(rf"<{tag}>\s*([^<]*?)\s*</{tag}>", text)
    return None if found is None else found.group(1)


def parse_netft_xml(text: str, source: str) -> Calibration:
    """The calibration on a sensor's configuration page (``netftapi2.xml``).

    Raises:
        InputError: a field missing or not a number.
    """
    values = {}
    for tag in ("cfgcpf", "cfgcpt"):
        raw = _field(text, tag)
        if raw is None:
            raise InputError(source, f"<{tag}>", "the counts per unit of the sensor's calibration (netftapi2.xml)")
        try:
            values[tag] = float(raw)
        except ValueError:
            raise InputError(source, f"<{tag}>", f"a number, got {raw!r}") from None
    return Calibration(values["cfgcpf"], values["cfgcpt"], _field(text, "scfgfu") or "N",
                       _field(text, "scfgtu") or "N-m", source)


def netft_xml(calibration: Calibration, product: str = "collide replay", rdt_rate_hz: float = 1000.0) -> bytes:
    """A configuration page as a sensor serves it, with the fields clients read."""
    return ("<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<netft>"
            f"<prodname>{product}</prodname><setserial>REPLAY</setserial>"
            f"<comrdtrate>{rdt_rate_hz:g}</comrdtrate><cfgcalsel>0</cfgcalsel>"
            f"<cfgcpf>{calibration.counts_per_force:.17g}</cfgcpf><cfgcpt>{calibration.counts_per_torque:.17g}</cfgcpt>"
            f"<scfgfu>{calibration.force_unit}</scfgfu><scfgtu>{calibration.torque_unit}</scfgtu></netft>\n"
            ).encode()


def fetch_calibration(url: str, timeout_s: float = 2.0) -> Calibration:
    """The calibration read from a sensor's configuration page over HTTP.

    Raises:
        InputError: the page could not be read, or lacks the fields.
    """
    import urllib.error
    import urllib.request

    try:
        with urllib.request.urlopen(url, timeout=timeout_s) as reply:  # noqa: S310 - a sensor's page, http
            text = reply.read().decode("utf-8", errors="replace")
    except (urllib.error.URLError, OSError, ValueError) as error:
        reason = getattr(error, "reason", error)
        raise InputError(url, "", f"the sensor's configuration page (netftapi2.xml) over HTTP; it could not be "
                         f"read ({reason}); give the counts per N and per N·m with --counts CPF,CPT or in the model "
                         "file's [sensor] counts = [CPF, CPT] instead") from None
    return parse_netft_xml(text, url)


class Sequence:
    """A stream's ``rdt_sequence`` followed: each record is new, repeated (dropped), late (reordered; dropped:
    its place has passed) or after a gap (``lost`` counts the records missing, a late one counted back)."""

    def __init__(self) -> None:
        self.last: int | None = None
        self.lost = self.repeated = self.reordered = 0

    def accept(self, seq: int) -> bool:
        """Whether the record numbered ``seq`` is new and in order (wrapping at 2³²)."""
        if self.last is None:
            self.last = seq
            return True
        step = (seq - self.last) % (1 << 32)
        if step == 0:
            self.repeated += 1
            return False
        if step >= 1 << 31:  # behind the last: it comes late
            self.reordered += 1
            self.lost = max(self.lost - 1, 0)
            return False
        self.lost += step - 1
        self.last = seq
        return True
