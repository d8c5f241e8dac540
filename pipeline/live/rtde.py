"""Universal Robots' Real-Time Data Exchange (RTDE), protocol version 2, over TCP port 30004 (Universal
Robots, "Real-Time Data Exchange (RTDE) Guide").

Every package is ``uint16 size`` (header included), ``uint8 type``, then its payload, big-endian. A client
asks for protocol version 2 (``V``), reads the controller's version (``v``), sets up an output recipe
(``O``: a double frequency and variable names, answered by a recipe id and the names' types, ``NOT_FOUND``
for an unknown one) and input recipes (``I``: answered likewise, ``IN_USE`` for a register another client
writes), then starts (``S``). The controller then sends data packages (``U``: the recipe id and the
recipe's fields in order) at the recipe's frequency, up to 500 Hz on e-Series (125 Hz on CB3); a client
writes an input recipe's fields with a data package of its own. The controller's ``timestamp`` (s since it
started) is the joints' clock.
"""

from __future__ import annotations

import socket
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass

PORT = 30004
PROTOCOL_VERSION = 2
REQUEST_PROTOCOL_VERSION, GET_URCONTROL_VERSION, TEXT_MESSAGE = ord("V"), ord("v"), ord("M")
DATA_PACKAGE, SETUP_OUTPUTS, SETUP_INPUTS = ord("U"), ord("O"), ord("I")
START, PAUSE = ord("S"), ord("P")
HEADER = struct.Struct(">HB")

TYPES = {"BOOL": "?", "UINT8": "B", "UINT32": "I", "UINT64": "Q", "INT32": "i", "DOUBLE": "d",
         "VECTOR3D": "3d", "VECTOR6D": "6d", "VECTOR6INT32": "6i", "VECTOR6UINT32": "6I"}

# what a controller serves, by name (a replay serves these; anything else is NOT_FOUND)
OUTPUTS = {"timestamp": "DOUBLE", "actual_q": "VECTOR6D", "actual_qd": "VECTOR6D", "target_q": "VECTOR6D",
           "target_qd": "VECTOR6D", "target_qdd": "VECTOR6D", "target_current": "VECTOR6D",
           "target_moment": "VECTOR6D", "actual_current": "VECTOR6D", "joint_control_output": "VECTOR6D",
           "actual_TCP_pose": "VECTOR6D", "actual_TCP_speed": "VECTOR6D", "actual_TCP_force": "VECTOR6D",
           "target_TCP_pose": "VECTOR6D", "target_TCP_speed": "VECTOR6D", "actual_digital_input_bits": "UINT64",
           "joint_temperatures": "VECTOR6D", "actual_execution_time": "DOUBLE", "robot_mode": "INT32",
           "joint_mode": "VECTOR6INT32", "safety_mode": "INT32", "safety_status": "INT32",
           "actual_tool_accelerometer": "VECTOR3D", "speed_scaling": "DOUBLE", "target_speed_fraction": "DOUBLE",
           "actual_momentum": "DOUBLE", "actual_main_voltage": "DOUBLE", "actual_robot_voltage": "DOUBLE",
           "actual_robot_current": "DOUBLE", "actual_joint_voltage": "VECTOR6D",
           "actual_digital_output_bits": "UINT64", "runtime_state": "UINT32", "robot_status_bits": "UINT32",
           "safety_status_bits": "UINT32", "standard_analog_input0": "DOUBLE", "standard_analog_input1": "DOUBLE",
           "standard_analog_output0": "DOUBLE", "standard_analog_output1": "DOUBLE",
           "output_bit_registers0_to_31": "UINT32", "output_bit_registers32_to_63": "UINT32",
           "ft_raw_wrench": "VECTOR6D", "payload": "DOUBLE", "payload_cog": "VECTOR3D",
           "tool_output_voltage": "INT32", "tool_output_current": "DOUBLE", "tool_temperature": "DOUBLE",
           "tool_mode": "UINT8", "tool_analog_input0": "DOUBLE", "tool_analog_input1": "DOUBLE",
           "tool_analog_input_types": "UINT8", "analog_io_types": "UINT8", "io_current": "DOUBLE",
           "euromap67_input_bits": "UINT32", "euromap67_output_bits": "UINT32"}
OUTPUTS |= {f"output_int_register_{k}": "INT32" for k in range(48)}
OUTPUTS |= {f"output_double_register_{k}": "DOUBLE" for k in range(48)}
OUTPUTS |= {f"output_bit_register_{k}": "BOOL" for k in range(64, 128)}
OUTPUTS |= {f"input_bit_register_{k}": "BOOL" for k in range(64, 128)}
OUTPUTS |= {f"input_int_register_{k}": "INT32" for k in range(48)}
OUTPUTS |= {f"input_double_register_{k}": "DOUBLE" for k in range(48)}
INPUTS = {f"input_bit_register_{k}": "BOOL" for k in range(64, 128)}
INPUTS |= {f"input_int_register_{k}": "INT32" for k in range(24, 48)}
INPUTS |= {f"input_double_register_{k}": "DOUBLE" for k in range(24, 48)}
INPUTS |= {"speed_slider_mask": "UINT32", "speed_slider_fraction": "DOUBLE",
           "standard_digital_output_mask": "UINT8", "standard_digital_output": "UINT8",
           "configurable_digital_output_mask": "UINT8", "configurable_digital_output": "UINT8",
           "tool_digital_output_mask": "UINT8", "tool_digital_output": "UINT8",
           "standard_analog_output_mask": "UINT8", "standard_analog_output_type": "UINT8",
           "standard_analog_output_0": "DOUBLE", "standard_analog_output_1": "DOUBLE"}
REGISTERS = range(64, 128)  # the input bit registers a client may set (the lower ones are the fieldbus')


class RtdeError(ConnectionError):
    """The other side broke the protocol or closed the connection."""


def package(kind: int, payload: bytes = b"") -> bytes:
    """One package: its header and ``payload``."""
    return HEADER.pack(HEADER.size + len(payload), kind) + payload


def fields_format(types: Sequence[str]) -> struct.Struct:
    """The big-endian layout of a recipe's fields (after its id byte)."""
    return struct.Struct(">" + "".join(TYPES[t] for t in types))


def text_message(text: str, source: str = "collide", level: int = 1) -> bytes:
    """A text package (version 2): the message, its source and a warning level (0 exception … 3 info)."""
    m, s = text.encode()[:255], source.encode()[:255]
    return package(TEXT_MESSAGE, bytes([len(m)]) + m + bytes([len(s)]) + s + bytes([level]))


SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # (Linux; not in every Python's socket module)


def kernel_stamps(sock: socket.socket) -> bool:
    """Ask the kernel to stamp what the socket receives (`received_ns`); False where it cannot. Linux turns
    the stamps on a moment later when no other socket had them (deferred work in its network core): what
    arrives before then is stamped at the read, as the reader's own clock would stamp it."""
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


def received_ns(ancillary: list, realtime_ahead: int | None = None) -> int | None:
    """The kernel's receive stamp in a ``recvmsg`` answer's ancillary data, on ``CLOCK_MONOTONIC`` (ns), or
    None. The kernel stamps on ``CLOCK_REALTIME``: put on the monotonic clock by ``realtime_ahead``, the two
    clocks' difference (read now when not given; a reader of many datagrams reads it once for them all, and
    a step of the real-time clock in between moves those stamps)."""
    for level, kind, value in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(value) >= 16:
            sec, nsec = struct.unpack("qq", value[:16])
            if realtime_ahead is None:
                realtime_ahead = time.time_ns() - time.monotonic_ns()
            return sec * 1_000_000_000 + nsec - realtime_ahead
    return None


def recv_exact(sock: socket.socket, size: int, stamped: bool = False) -> tuple[bytes, int | None]:
    """``size`` bytes from a stream socket (RtdeError when it closes first), and with ``stamped`` the
    kernel's receive stamp of their first bytes (`received_ns`)."""
    chunks, got, stamp = [], 0, None
    while got < size:
        if stamped:
            chunk, ancillary, _, _ = sock.recvmsg(size - got, 64)
            if stamp is None:
                stamp = received_ns(ancillary)
        else:
            chunk = sock.recv(size - got)
        if not chunk:
            raise RtdeError("the connection closed")
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks), stamp


def read_package(sock: socket.socket) -> tuple[int, bytes]:
    """``(type, payload)`` of the next package."""
    kind, body, _ = read_stamped(sock, False)
    return kind, body


def read_stamped(sock: socket.socket, stamped: bool) -> tuple[int, bytes, int | None]:
    """``(type, payload, stamp)`` of the next package: with ``stamped``, the kernel's receive stamp of its
    header (`received_ns`), else None."""
    head, stamp = recv_exact(sock, HEADER.size, stamped)
    size, kind = HEADER.unpack(head)
    if size < HEADER.size:
        raise RtdeError(f"a package header giving {size} bytes")
    return kind, recv_exact(sock, size - HEADER.size)[0], stamp


@dataclass(frozen=True)
class Recipe:
    """A recipe as set up: its id, names and types, and its fields' layout."""

    id: int
    names: tuple[str, ...]
    types: tuple[str, ...]

    @property
    def layout(self) -> struct.Struct:
        return fields_format(self.types)


class RtdeClient:
    """A client of a controller's RTDE interface (blocking, one connection).

    ``connect`` negotiates version 2, reads the controller's version, sets up an output recipe (and input
    recipes for the registers to set) and starts; `receive` then returns each data package's fields.

    Raises:
        RtdeError: the controller refused the version, a variable (``NOT_FOUND``, ``IN_USE``) or the start.
        OSError: no connection.
    """

    def __init__(self, host: str, port: int = PORT, timeout_s: float = 2.0) -> None:
        self.host, self.port, self.timeout_s = host, port, timeout_s
        self.sock: socket.socket | None = None
        self.version: tuple[int, int, int, int] | None = None
        self.output: Recipe | None = None
        self.inputs: dict[str, Recipe] = {}
        self.messages: list[str] = []  # the controller's text messages, as received
        self.stamped = False  # the kernel stamps the packages received (`received_ns`)
        self.received_ns: int | None = None  # the last data package's receive stamp (CLOCK_MONOTONIC), or None

    def connect(self, outputs: Sequence[str], frequency_hz: float, inputs: Sequence[str] = ()) -> None:
        sock = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock = sock
        reply = self._ask(REQUEST_PROTOCOL_VERSION, struct.pack(">H", PROTOCOL_VERSION))
        if not reply or not reply[0]:
            raise RtdeError(f"the controller refused RTDE protocol version {PROTOCOL_VERSION}")
        self.version = struct.unpack(">IIII", self._ask(GET_URCONTROL_VERSION)[:16])
        reply = self._ask(SETUP_OUTPUTS, struct.pack(">d", frequency_hz) + ",".join(outputs).encode())
        self.output = self._recipe(reply, outputs, "output")
        for name in inputs:
            self.inputs[name] = self._recipe(self._ask(SETUP_INPUTS, name.encode()), [name], "input")
        reply = self._ask(START)
        if not reply or not reply[0]:
            raise RtdeError("the controller refused to start the RTDE stream")
        sock.settimeout(None)
        self.stamped = kernel_stamps(sock)

    def _ask(self, kind: int, payload: bytes = b"") -> bytes:
        assert self.sock is not None
        self.sock.sendall(package(kind, payload))
        while True:
            got, body = read_package(self.sock)
            if got == kind:
                return body
            if got == TEXT_MESSAGE:
                self.messages.append(_text(body))
                continue
            raise RtdeError(f"a package of type {chr(got)!r} in answer to {chr(kind)!r}")

    @staticmethod
    def _recipe(reply: bytes, names: Sequence[str], what: str) -> Recipe:
        types = tuple(reply[1:].decode(errors="replace").split(","))
        refused = [f"{n} ({t})" for n, t in zip(names, types, strict=False) if t not in TYPES]
        if refused or len(types) != len(names):
            raise RtdeError(f"the controller refused the {what} recipe: {', '.join(refused) or reply[1:]!r}")
        return Recipe(reply[0], tuple(names), types)

    def receive(self) -> tuple | None:
        """The next data package's fields (in recipe order; vectors as tuples), None for another package
        (a text message, kept in ``messages``)."""
        assert self.sock is not None and self.output is not None
        kind, body, self.received_ns = read_stamped(self.sock, self.stamped)
        if kind == TEXT_MESSAGE:
            self.messages.append(_text(body))
            return None
        if kind != DATA_PACKAGE or not body or body[0] != self.output.id:
            return None
        layout = self.output.layout
        if len(body) - 1 != layout.size:
            raise RtdeError(f"a data package of {len(body) - 1} bytes for a recipe of {layout.size}")
        flat = layout.unpack(body[1:])
        out, k = [], 0
        for t in self.output.types:
            width = int(TYPES[t][0]) if TYPES[t][0].isdigit() else 1
            out.append(flat[k] if width == 1 else tuple(flat[k:k + width]))
            k += width
        return tuple(out)

    def send_input(self, name: str, value) -> None:
        """Write an input recipe's one field (a register)."""
        assert self.sock is not None
        recipe = self.inputs[name]
        self.sock.sendall(package(DATA_PACKAGE, bytes([recipe.id]) + recipe.layout.pack(value)))

    def close(self) -> None:
        if self.sock is not None:
            try:
                self.sock.sendall(package(PAUSE))
            except OSError:
                pass
            self.sock.close()
            self.sock = None


def _text(body: bytes) -> str:
    """A text package's message (version 2: length-prefixed message, source, level)."""
    if not body:
        return ""
    n = body[0]
    return body[1:1 + n].decode(errors="replace")
