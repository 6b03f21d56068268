"""Inspire RH56 dexterous hand: the serial protocol (RS-485) and the Modbus TCP register map.

Serial (115200 8N1). Every frame is ``header id len cmd addrL addrH data… sum``:

* requests start ``EB 90``, replies ``90 EB``;
* ``len`` counts ``cmd addrL addrH data…`` (the data length + 3);
* ``cmd`` is ``0x12`` to write registers, ``0x11`` to read them; a read request's single data byte
  is the number of bytes to read;
* ``sum`` is the sum of the bytes from ``id`` to the last data byte, ``& 0xFF``;
* a write is acknowledged by a reply whose data is one byte, ``0x01``; a read by the bytes read.

Registers (one value per actuator, six actuators, 0–1000, 1000 = open): the angle, force and speed
groups are six little-endian int16 (12 bytes; reads may be negative, ``-1`` written means "leave
this actuator"); error, status and temperature are six single bytes; clear-error is one byte.

Modbus TCP (the Ethernet models) exposes the same addresses as holding registers: an int16
group is six consecutive registers, a byte group three registers holding two actuators each
(low byte first), clear-error one register. This follows the vendor's Modbus examples; verify it
on a new hand model with ``python -m real.inspire`` before trusting it.

A reply that fails its checksum, its echo of the request or its length raises
:class:`~real.interfaces.ProtocolError` and its data is discarded: nothing is ever derived from a
corrupt frame. A missing reply raises :class:`~real.interfaces.DriverTimeout`.
"""

from __future__ import annotations

import abc
import threading
import time
from dataclasses import dataclass
from typing import Iterable, NamedTuple, Sequence

import numpy as np

from real.interfaces import (
    ConnectionLost,
    DriverTimeout,
    Hand,
    NotConnected,
    ProtocolError,
)

__all__ = [
    "ANGLE_ACT",
    "ANGLE_SET",
    "CLEAR_ERROR",
    "ERROR",
    "FORCE_ACT",
    "FORCE_SET",
    "REGISTERS",
    "SPEED_SET",
    "STATUS",
    "TEMPERATURE",
    "Frame",
    "FrameParser",
    "InspireHand",
    "InspireModbusConfig",
    "InspireModbusHand",
    "InspireSerialConfig",
    "InspireSerialHand",
    "Register",
    "checksum",
    "decode_frame",
    "encode_read",
    "encode_reply",
    "encode_write",
    "pack_values",
    "unpack_values",
]

REQUEST_HEADER = b"\xeb\x90"
REPLY_HEADER = b"\x90\xeb"
CMD_READ = 0x11
CMD_WRITE = 0x12
WRITE_OK = 0x01
N_ACTUATORS = 6
VALUE_MAX = 1000


class Register(NamedTuple):
    """A register group: its name, address, ``"int16"`` or ``"byte"`` cells, and how many."""

    name: str
    address: int
    kind: str
    count: int = N_ACTUATORS

    @property
    def n_bytes(self) -> int:
        return self.count * (2 if self.kind == "int16" else 1)

    @property
    def n_modbus_registers(self) -> int:
        return self.count if self.kind == "int16" else (self.count + 1) // 2


ANGLE_SET = Register("angle_set", 1486, "int16")
FORCE_SET = Register("force_set", 1498, "int16")
SPEED_SET = Register("speed_set", 1522, "int16")
ANGLE_ACT = Register("angle_act", 1546, "int16")
FORCE_ACT = Register("force_act", 1582, "int16")
ERROR = Register("error", 1606, "byte")
STATUS = Register("status", 1612, "byte")
TEMPERATURE = Register("temperature", 1618, "byte")
CLEAR_ERROR = Register("clear_error", 1004, "byte", count=1)
REGISTERS = (ANGLE_SET, FORCE_SET, SPEED_SET, ANGLE_ACT, FORCE_ACT, ERROR, STATUS, TEMPERATURE,
             CLEAR_ERROR)


# --- frames ------------------------------------------------------------------------------------


def checksum(body: bytes | Iterable[int]) -> int:
    """Sum of the bytes from ``id`` on (header excluded, checksum excluded), ``& 0xFF``."""
    return sum(bytes(body)) & 0xFF


def _frame(header: bytes, hand_id: int, cmd: int, address: int, data: bytes) -> bytes:
    if not 0 <= hand_id <= 0xFF:
        raise ValueError(f"hand id must be 0…255, got {hand_id}")
    if not 0 <= address <= 0xFFFF:
        raise ValueError(f"register address must be 0…65535, got {address}")
    if len(data) + 3 > 0xFF:
        raise ValueError(f"frame data too long: {len(data)} bytes")
    body = bytes([hand_id, len(data) + 3, cmd, address & 0xFF, (address >> 8) & 0xFF]) + data
    return header + body + bytes([checksum(body)])


def encode_write(hand_id: int, address: int, data: bytes) -> bytes:
    """Request: write ``data`` at ``address``."""
    if not data:
        raise ValueError("a write needs at least one data byte")
    return _frame(REQUEST_HEADER, hand_id, CMD_WRITE, address, bytes(data))


def encode_read(hand_id: int, address: int, n_bytes: int) -> bytes:
    """Request: read ``n_bytes`` starting at ``address``."""
    if not 1 <= n_bytes <= 0xFF - 3:
        raise ValueError(f"a read covers 1…252 bytes, got {n_bytes}")
    return _frame(REQUEST_HEADER, hand_id, CMD_READ, address, bytes([n_bytes]))


def encode_reply(hand_id: int, cmd: int, address: int, data: bytes) -> bytes:
    """Reply frame (what the hand sends; used by the fake hand and the tests)."""
    return _frame(REPLY_HEADER, hand_id, cmd, address, bytes(data))


@dataclass(frozen=True)
class Frame:
    hand_id: int
    cmd: int
    address: int
    data: bytes


def decode_frame(raw: bytes, header: bytes = REPLY_HEADER) -> Frame:
    """Parse one complete frame, verifying header, length and checksum."""
    raw = bytes(raw)
    if raw[:2] != header:
        raise ProtocolError(
            f"Inspire frame must start with {header.hex(' ')}, got {raw[:2].hex(' ')}")
    if len(raw) < 8:
        raise ProtocolError(f"Inspire frame too short ({len(raw)} bytes): {raw.hex(' ')}")
    length = raw[3]
    if length < 3 or len(raw) != length + 5:
        raise ProtocolError(
            f"Inspire frame length byte says {length} (frame of {length + 5} bytes) but "
            f"{len(raw)} bytes arrived: {raw.hex(' ')}")
    body, got = raw[2:-1], raw[-1]
    want = checksum(body)
    if got != want:
        raise ProtocolError(
            f"Inspire frame checksum mismatch: computed 0x{want:02x}, frame carries 0x{got:02x} "
            f"(frame {raw.hex(' ')}); the frame was discarded")
    return Frame(hand_id=body[0], cmd=body[2], address=body[3] | (body[4] << 8), data=body[5:])


class FrameParser:
    """Incremental parser for a byte stream: resynchronizes on the header after garbage.

    ``feed`` returns complete frames in order, each a :class:`Frame` or the
    :class:`ProtocolError` that rejected it.
    """

    def __init__(self, header: bytes = REQUEST_HEADER):
        self.header = header
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[Frame | ProtocolError]:
        self._buf += data
        out: list[Frame | ProtocolError] = []
        while True:
            start = self._buf.find(self.header)
            if start < 0:
                # Keep a trailing first header byte: the second may come in the next chunk.
                keep = 1 if self._buf[-1:] == self.header[:1] else 0
                del self._buf[: len(self._buf) - keep]
                return out
            del self._buf[:start]
            if len(self._buf) < 4:
                return out
            total = self._buf[3] + 5
            if len(self._buf) < total:
                return out
            raw = bytes(self._buf[:total])
            try:
                out.append(decode_frame(raw, self.header))
                del self._buf[:total]
            except ProtocolError as exc:
                out.append(exc)
                del self._buf[:2]  # skip this header; resync on the next one


def pack_values(register: Register, values: Sequence[int]) -> bytes:
    if register.kind == "int16":
        return b"".join(int(v).to_bytes(2, "little", signed=True) for v in values)
    return bytes(int(v) & 0xFF for v in values)


def unpack_values(register: Register, data: bytes) -> np.ndarray:
    if len(data) != register.n_bytes:
        raise ProtocolError(
            f"Inspire {register.name}: expected {register.n_bytes} data bytes, got {len(data)}")
    if register.kind == "int16":
        return np.frombuffer(bytes(data), dtype="<i2").astype(np.int64)
    return np.frombuffer(bytes(data), dtype=np.uint8).astype(np.int64)


def _actuator_values(values, what: str, allow_keep: bool = True) -> list[int]:
    """Validate six commanded values in 0…1000 (``-1`` = leave that actuator as it is)."""
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.shape != (N_ACTUATORS,):
        raise ValueError(f"Inspire {what} needs {N_ACTUATORS} values, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"Inspire {what} values must be finite, got {arr.tolist()}")
    ints = np.rint(arr).astype(np.int64)
    keep = ints == -1 if allow_keep else np.zeros(N_ACTUATORS, bool)
    bad = ~keep & ((ints < 0) | (ints > VALUE_MAX))
    if bad.any():
        raise ValueError(
            f"Inspire {what} values must lie in 0…{VALUE_MAX} (1000 = open; -1 leaves an actuator "
            f"unchanged), got {arr.tolist()}")
    return ints.tolist()


# --- the hand, independent of the link ---------------------------------------------------------


class InspireHand(Hand):
    """The RH56 register semantics over an abstract link (serial or Modbus)."""

    name = "Inspire hand"

    @abc.abstractmethod
    def read_register(self, register: Register) -> np.ndarray:
        """Values of a register group (validated; never from a corrupt frame)."""

    @abc.abstractmethod
    def write_register(self, register: Register, values: Sequence[int]) -> None:
        """Write a register group and wait for the hand's acknowledgement."""

    def set_angles(self, angles) -> None:
        self.write_register(ANGLE_SET, _actuator_values(angles, "angle"))

    def angles(self) -> np.ndarray:
        return self.read_register(ANGLE_ACT)

    def angle_targets(self) -> np.ndarray:
        return self.read_register(ANGLE_SET)

    def set_forces(self, forces) -> None:
        self.write_register(FORCE_SET, _actuator_values(forces, "force"))

    def forces(self) -> np.ndarray:
        return self.read_register(FORCE_ACT)

    def set_speeds(self, speeds) -> None:
        self.write_register(SPEED_SET, _actuator_values(speeds, "speed"))

    def speeds(self) -> np.ndarray:
        return self.read_register(SPEED_SET)

    def errors(self) -> np.ndarray:
        return self.read_register(ERROR)

    def status(self) -> np.ndarray:
        return self.read_register(STATUS)

    def temperatures(self) -> np.ndarray:
        return self.read_register(TEMPERATURE)

    def clear_errors(self) -> None:
        self.write_register(CLEAR_ERROR, [1])


# --- RS-485 serial -----------------------------------------------------------------------------


@dataclass(frozen=True)
class InspireSerialConfig:
    """Serial link settings. ``timeout`` bounds each reply (s)."""

    port: str
    hand_id: int = 1
    baudrate: int = 115200
    timeout: float = 0.1

    def __post_init__(self) -> None:
        if not isinstance(self.port, str) or not self.port:
            raise ValueError(f"Inspire serial port must be a device path, got {self.port!r}")
        if not 0 <= int(self.hand_id) <= 254:
            raise ValueError(f"Inspire hand_id must be 0…254, got {self.hand_id}")
        if not self.timeout > 0:
            raise ValueError(f"Inspire serial timeout must be > 0 s, got {self.timeout}")


class InspireSerialHand(InspireHand):
    """The hand over RS-485 with ``pyserial``; one transaction at a time (thread-safe)."""

    def __init__(self, config: InspireSerialConfig):
        self.config = config
        self._serial = None
        self._lock = threading.Lock()

    @property
    def is_connected(self) -> bool:
        return self._serial is not None and self._serial.is_open

    def connect(self) -> None:
        if self.is_connected:
            return
        import serial  # pyserial, a main dependency

        try:
            self._serial = serial.Serial(
                self.config.port, baudrate=self.config.baudrate, bytesize=serial.EIGHTBITS,
                parity=serial.PARITY_NONE, stopbits=serial.STOPBITS_ONE,
                timeout=self.config.timeout, write_timeout=self.config.timeout)
        except (serial.SerialException, OSError) as exc:
            raise ConnectionLost(
                f"cannot open the Inspire hand's serial port {self.config.port!r}: {exc}") from exc

    def disconnect(self) -> None:
        if self._serial is not None:
            try:
                self._serial.close()
            finally:
                self._serial = None

    # --- one request, one reply ----------------------------------------------------------------

    def _transact(self, request: bytes, what: str) -> Frame:
        if self._serial is None:
            raise NotConnected(f"{self.name} on {self.config.port} is not connected")
        import serial

        with self._lock:
            ser = self._serial
            try:
                ser.reset_input_buffer()  # a stale byte must not pose as the reply's start
                ser.write(request)
                ser.flush()
                raw = self._read_reply(ser, what)
            except DriverTimeout:
                raise
            except serial.SerialTimeoutException as exc:
                raise DriverTimeout(f"{self.name}: writing {what} timed out: {exc}") from exc
            except (serial.SerialException, OSError) as exc:
                raise ConnectionLost(
                    f"{self.name}: serial link {self.config.port} failed during {what}: {exc}"
                ) from exc
            try:
                frame = decode_frame(raw, REPLY_HEADER)
            except ProtocolError as exc:
                ser.reset_input_buffer()
                raise ProtocolError(f"{self.name}: corrupt reply to {what}: {exc}") from None
        sent = decode_frame(request, REQUEST_HEADER)
        if (frame.hand_id, frame.cmd, frame.address) != (sent.hand_id, sent.cmd, sent.address):
            raise ProtocolError(
                f"{self.name}: reply to {what} does not echo the request (id/cmd/address "
                f"{frame.hand_id}/0x{frame.cmd:02x}/{frame.address} instead of "
                f"{sent.hand_id}/0x{sent.cmd:02x}/{sent.address}); discarded")
        return frame

    def _read_reply(self, ser, what: str) -> bytes:
        deadline = time.monotonic() + self.config.timeout
        window = b""
        while window != REPLY_HEADER:  # skip anything before the reply header
            if time.monotonic() > deadline:
                raise self._timeout(what)
            b = ser.read(1)
            if not b:
                raise self._timeout(what)
            window = (window + b)[-2:]
        head = ser.read(2)
        if len(head) < 2:
            raise self._timeout(what)
        rest = ser.read(head[1] + 1)
        if len(rest) < head[1] + 1:
            raise self._timeout(what, partial=True)
        return REPLY_HEADER + head + rest

    def _timeout(self, what: str, partial: bool = False) -> DriverTimeout:
        return DriverTimeout(
            f"{self.name} id {self.config.hand_id} on {self.config.port}: "
            f"{'incomplete' if partial else 'no'} reply to {what} within {self.config.timeout} s "
            f"(check power, RS-485 wiring, baud rate {self.config.baudrate} and the hand id)")

    def read_register(self, register: Register) -> np.ndarray:
        what = f"read {register.name} ({register.address})"
        frame = self._transact(
            encode_read(self.config.hand_id, register.address, register.n_bytes), what)
        if frame.cmd != CMD_READ:
            raise ProtocolError(f"{self.name}: reply to {what} has command 0x{frame.cmd:02x}")
        return unpack_values(register, frame.data)

    def write_register(self, register: Register, values: Sequence[int]) -> None:
        what = f"write {register.name} ({register.address})"
        frame = self._transact(
            encode_write(self.config.hand_id, register.address, pack_values(register, values)),
            what)
        if frame.data != bytes([WRITE_OK]):
            raise ProtocolError(
                f"{self.name}: the hand refused {what} (acknowledgement {frame.data.hex(' ')})")


# --- Modbus TCP --------------------------------------------------------------------------------


@dataclass(frozen=True)
class InspireModbusConfig:
    """Modbus TCP settings of an Ethernet hand (the vendor's default port is 6000)."""

    ip: str
    port: int = 6000
    device_id: int = 1
    timeout: float = 0.2

    def __post_init__(self) -> None:
        if not isinstance(self.ip, str) or not self.ip:
            raise ValueError(f"Inspire Modbus ip must be an address, got {self.ip!r}")
        if not 0 < int(self.port) < 65536:
            raise ValueError(f"Inspire Modbus port must be 1…65535, got {self.port}")
        if not self.timeout > 0:
            raise ValueError(f"Inspire Modbus timeout must be > 0 s, got {self.timeout}")


class InspireModbusHand(InspireHand):
    """The hand over Modbus TCP with ``pymodbus``."""

    def __init__(self, config: InspireModbusConfig):
        self.config = config
        self._client = None
        self._lock = threading.Lock()

    @property
    def is_connected(self) -> bool:
        return self._client is not None and bool(self._client.connected)

    def connect(self) -> None:
        if self.is_connected:
            return
        from pymodbus.client import ModbusTcpClient

        client = ModbusTcpClient(self.config.ip, port=self.config.port,
                                 timeout=self.config.timeout, retries=0)
        if not client.connect():
            client.close()
            raise ConnectionLost(
                f"cannot reach the Inspire hand at {self.config.ip}:{self.config.port} "
                f"(Modbus TCP): check the cable, the IP address and the port")
        self._client = client

    def disconnect(self) -> None:
        if self._client is not None:
            try:
                self._client.close()
            finally:
                self._client = None

    def _call(self, what: str, fn, *args, **kwargs):
        if self._client is None:
            raise NotConnected(f"{self.name} at {self.config.ip} is not connected")
        from pymodbus.exceptions import ConnectionException, ModbusIOException

        with self._lock:
            try:
                response = fn(*args, device_id=self.config.device_id, **kwargs)
            except ModbusIOException as exc:
                raise DriverTimeout(
                    f"{self.name} at {self.config.ip}:{self.config.port}: no answer to {what} "
                    f"within {self.config.timeout} s: {exc}") from exc
            except (ConnectionException, OSError) as exc:
                raise ConnectionLost(
                    f"{self.name} at {self.config.ip}:{self.config.port}: connection lost "
                    f"during {what}: {exc}") from exc
        if response.isError():
            raise ProtocolError(f"{self.name}: {what} refused by the hand: {response}")
        return response

    def read_register(self, register: Register) -> np.ndarray:
        what = f"read {register.name} ({register.address})"
        response = self._call(what, self._client.read_holding_registers, register.address,
                              count=register.n_modbus_registers)
        regs = list(response.registers)
        if len(regs) != register.n_modbus_registers:
            raise ProtocolError(f"{self.name}: {what} returned {len(regs)} registers")
        if register.kind == "int16":
            return np.array([r - 0x10000 if r >= 0x8000 else r for r in regs], dtype=np.int64)
        cells = [b for r in regs for b in (r & 0xFF, (r >> 8) & 0xFF)]
        return np.array(cells[: register.count], dtype=np.int64)

    def write_register(self, register: Register, values: Sequence[int]) -> None:
        what = f"write {register.name} ({register.address})"
        values = [int(v) for v in values]
        if register.kind == "int16":
            regs = [v & 0xFFFF for v in values]
        else:
            padded = values + [0] * (len(values) % 2)  # two byte cells per register, low first
            regs = [(padded[i] & 0xFF) | ((padded[i + 1] & 0xFF) << 8)
                    for i in range(0, len(padded), 2)]
        if len(regs) == 1:
            self._call(what, self._client.write_register, register.address, regs[0])
        else:
            self._call(what, self._client.write_registers, register.address, regs)


def _main(argv: list[str] | None = None) -> int:  # pragma: no cover - a bench check on hardware
    """``python -m real.inspire serial /dev/ttyUSB0`` or ``… modbus 192.168.11.210``: read
    angles, forces, errors, status and temperatures once, moving nothing."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m real.inspire", description=_main.__doc__)
    p.add_argument("link", choices=["serial", "modbus"])
    p.add_argument("where", help="serial port or IP address")
    p.add_argument("--id", type=int, default=1)
    args = p.parse_args(argv)
    hand: InspireHand = (InspireSerialHand(InspireSerialConfig(args.where, hand_id=args.id))
                         if args.link == "serial"
                         else InspireModbusHand(InspireModbusConfig(args.where, device_id=args.id)))
    with hand:
        for reg in (ANGLE_SET, ANGLE_ACT, FORCE_ACT, SPEED_SET, ERROR, STATUS, TEMPERATURE):
            print(f"{reg.name:<12} {hand.read_register(reg).tolist()}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(_main())
