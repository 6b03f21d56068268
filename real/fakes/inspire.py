"""A fake Inspire RH56 hand that speaks the real protocols, for tests and bench checks.

* :class:`InspireHandModel` — the hand's register memory and behaviour (angles follow their
  targets, clear-error clears errors), shared by both links, with a log of every command.
* :class:`FakeInspireSerialHand` — the model behind a pseudo-terminal (``os.openpty()``): the
  driver under test opens :attr:`port` with pyserial and its real framing code runs unchanged.
  Requests that fail their checksum are logged and ignored (no reply, no motion), like the hand.
* :class:`FakeInspireModbusServer` — the model behind a pymodbus TCP server on ``127.0.0.1``.

Fault injection: ``corrupt_next_reply()``, ``drop_next_reply()``, ``corrupt_next_request()``,
``reply_delay``, ``model.inject_error(actuator, code)``.
"""

from __future__ import annotations

import asyncio
import os
import select
import socket
import threading
import tty
from dataclasses import dataclass, field

from real.inspire import (
    ANGLE_ACT,
    ANGLE_SET,
    CLEAR_ERROR,
    CMD_READ,
    CMD_WRITE,
    ERROR,
    FORCE_ACT,
    FORCE_SET,
    REGISTERS,
    REQUEST_HEADER,
    SPEED_SET,
    STATUS,
    TEMPERATURE,
    WRITE_OK,
    Frame,
    FrameParser,
    Register,
    encode_reply,
    pack_values,
    unpack_values,
)
from real.interfaces import ProtocolError

__all__ = ["FakeInspireModbusServer", "FakeInspireSerialHand", "InspireHandModel", "LoggedCommand"]

_MEMORY = 4096
_WRITABLE = (ANGLE_SET, FORCE_SET, SPEED_SET, CLEAR_ERROR)


@dataclass(frozen=True)
class LoggedCommand:
    """A request the fake accepted (``link`` is ``"serial"`` or ``"modbus"``)."""

    link: str
    cmd: str  # "read" | "write"
    register: str
    address: int
    values: tuple[int, ...]


@dataclass
class InspireHandModel:
    """Byte-addressed register memory of one hand, with the behaviour the driver relies on."""

    log: list[LoggedCommand] = field(default_factory=list)
    rejected: list[str] = field(default_factory=list)
    angle_writes: int = 0

    def __post_init__(self) -> None:
        self.memory = bytearray(_MEMORY)
        self.lock = threading.RLock()
        self._put(ANGLE_SET, [1000] * 6)
        self._put(ANGLE_ACT, [1000] * 6)
        self._put(FORCE_SET, [500] * 6)
        self._put(SPEED_SET, [1000] * 6)
        self._put(TEMPERATURE, [30] * 6)

    # --- raw memory ----------------------------------------------------------------------------

    def _put(self, register: Register, values) -> None:
        data = pack_values(register, values)
        self.memory[register.address: register.address + len(data)] = data

    def get(self, register: Register):
        with self.lock:
            raw = bytes(self.memory[register.address: register.address + register.n_bytes])
        return unpack_values(register, raw).tolist()

    def read_bytes(self, address: int, n: int) -> bytes | None:
        if address < 0 or address + n > _MEMORY:
            return None
        with self.lock:
            return bytes(self.memory[address: address + n])

    @staticmethod
    def register_at(address: int) -> Register | None:
        for reg in REGISTERS:
            if reg.address <= address < reg.address + reg.n_bytes:
                return reg
        return None

    # --- behaviour -----------------------------------------------------------------------------

    def write_bytes(self, address: int, data: bytes, link: str) -> bool:
        """Apply a write; ``False`` (refused, nothing changes) outside the writable groups."""
        reg = self.register_at(address)
        if reg not in _WRITABLE or address != reg.address or len(data) > reg.n_bytes:
            self.rejected.append(f"{link}: write of {len(data)} bytes at {address} refused")
            return False
        with self.lock:
            if reg is CLEAR_ERROR:
                written = [data[0]]
                if data[0] == 1:
                    self._put(ERROR, [0] * 6)
                    self._put(STATUS, [0] * 6)
            else:
                before = self.get(reg)
                n_given = len(data) // 2
                new = unpack_values(reg, bytes(data).ljust(reg.n_bytes, b"\0")).tolist()
                written = new[:n_given]
                values = [b if i >= n_given or v == -1 else v
                          for i, (v, b) in enumerate(zip(new, before))]
                self._put(reg, values)
                if reg is ANGLE_SET:
                    self.angle_writes += 1
                    self._put(ANGLE_ACT, values)  # the fake fingers reach their target at once
            self.log.append(LoggedCommand(link, "write", reg.name, address, tuple(written)))
        return True

    def record_read(self, link: str, address: int, values) -> None:
        reg = self.register_at(address)
        self.log.append(LoggedCommand(link, "read", reg.name if reg else "?", address,
                                      tuple(int(v) for v in values)))

    def inject_error(self, actuator: int, code: int) -> None:
        with self.lock:
            errors = self.get(ERROR)
            errors[actuator] = code
            self._put(ERROR, errors)
            status = self.get(STATUS)
            status[actuator] = 5  # "error" in the fake; the real codes are model specific
            self._put(STATUS, status)

    def set_forces_measured(self, forces) -> None:
        with self.lock:
            self._put(FORCE_ACT, forces)

    # --- the Modbus view: int16 groups are 6 registers, byte groups 3 (low byte first) ---------

    def _modbus_cells(self, address: int, count: int) -> list[tuple[Register, int]] | None:
        cells = []
        for a in range(address, address + count):
            for reg in REGISTERS:
                if reg.address <= a < reg.address + reg.n_modbus_registers:
                    cells.append((reg, a - reg.address))
                    break
            else:
                return None
        return cells

    def modbus_read(self, address: int, count: int) -> list[int] | None:
        cells = self._modbus_cells(address, count)
        if cells is None:
            return None
        out = []
        with self.lock:
            for reg, i in cells:
                if reg.kind == "int16":
                    out.append(self.get(reg)[i] & 0xFFFF)
                else:
                    raw = self.memory[reg.address + 2 * i: reg.address + 2 * i + 2]
                    out.append(raw[0] | (raw[1] << 8) if reg.count > 1 else raw[0])
        self.record_read("modbus", address, out)
        return out

    def modbus_write(self, address: int, values: list[int]) -> bool:
        reg = self.register_at(address)
        if reg is None or address != reg.address or len(values) > reg.n_modbus_registers:
            self.rejected.append(f"modbus: write of {len(values)} registers at {address} refused")
            return False
        if reg.kind == "int16":
            data = b"".join(int(v & 0xFFFF).to_bytes(2, "little") for v in values)
        else:
            data = b"".join(int(v & 0xFFFF).to_bytes(2, "little") for v in values)[: reg.n_bytes]
        return self.write_bytes(address, data, "modbus")


# --- serial over a pseudo-terminal ---------------------------------------------------------------


class FakeInspireSerialHand:
    """The model answering the serial protocol on a pseudo-terminal; use as a context manager."""

    def __init__(self, model: InspireHandModel | None = None, hand_id: int = 1):
        self.model = model or InspireHandModel()
        self.hand_id = hand_id
        self.reply_delay = 0.0
        self._corrupt_reply = 0
        self._drop_reply = 0
        self._corrupt_request = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._master = self._slave = -1
        self.port = ""

    def corrupt_next_reply(self, n: int = 1) -> None:
        """Flip the checksum byte of the next ``n`` replies."""
        self._corrupt_reply += n

    def drop_next_reply(self, n: int = 1) -> None:
        self._drop_reply += n

    def corrupt_next_request(self, n: int = 1) -> None:
        """Flip a bit of the next ``n`` requests as they arrive (line noise)."""
        self._corrupt_request += n

    def start(self) -> "FakeInspireSerialHand":
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line discipline, before any byte moves
        self.port = os.ttyname(self._slave)
        self._thread = threading.Thread(target=self._serve, name="fake-inspire-serial",
                                        daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1

    def __enter__(self) -> "FakeInspireSerialHand":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def _serve(self) -> None:
        parser = FrameParser(REQUEST_HEADER)
        while not self._stop.is_set():
            ready, _, _ = select.select([self._master], [], [], 0.02)
            if not ready:
                continue
            try:
                data = os.read(self._master, 1024)
            except OSError:
                return
            if self._corrupt_request and data:
                self._corrupt_request -= 1
                data = data[:-1] + bytes([data[-1] ^ 0x01])
            for item in parser.feed(data):
                if isinstance(item, ProtocolError):
                    self.model.rejected.append(f"serial: {item}")
                    continue
                reply = self._handle(item)
                if reply is not None:
                    self._send(reply)

    def _handle(self, frame: Frame) -> bytes | None:
        if frame.hand_id != self.hand_id:
            return None
        if frame.cmd == CMD_READ and len(frame.data) == 1:
            data = self.model.read_bytes(frame.address, frame.data[0])
            if data is None:
                return None
            reg = self.model.register_at(frame.address)
            if reg is not None and reg.address == frame.address and len(data) == reg.n_bytes:
                self.model.record_read("serial", frame.address, unpack_values(reg, data))
            else:
                self.model.record_read("serial", frame.address, data)
            return encode_reply(self.hand_id, CMD_READ, frame.address, data)
        if frame.cmd == CMD_WRITE and frame.data:
            ok = self.model.write_bytes(frame.address, frame.data, "serial")
            return encode_reply(self.hand_id, CMD_WRITE, frame.address,
                                bytes([WRITE_OK if ok else 0x00]))
        self.model.rejected.append(f"serial: unknown command 0x{frame.cmd:02x}")
        return None

    def _send(self, reply: bytes) -> None:
        if self._drop_reply:
            self._drop_reply -= 1
            return
        if self._corrupt_reply:
            self._corrupt_reply -= 1
            reply = reply[:-1] + bytes([reply[-1] ^ 0xFF])
        if self.reply_delay:
            self._stop.wait(self.reply_delay)
        os.write(self._master, reply)


# --- Modbus TCP on 127.0.0.1 ---------------------------------------------------------------------


class FakeInspireModbusServer:
    """The model behind a pymodbus TCP server on loopback; :attr:`port` is chosen free."""

    def __init__(self, model: InspireHandModel | None = None, device_id: int = 1,
                 host: str = "127.0.0.1", port: int = 0):
        if host not in ("127.0.0.1", "localhost", "::1"):
            raise ValueError("the fake Modbus hand listens on loopback only")
        self.model = model or InspireHandModel()
        self.device_id = device_id
        self.host = host
        self.port = port or _free_port(host)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    async def _action(self, function_code, start_address, address, count, registers,
                      set_values):
        from pymodbus.constants import ExcCodes

        if set_values is None:  # read: serve the model's current values
            values = self.model.modbus_read(address, count)
            if values is None:
                return ExcCodes.ILLEGAL_ADDRESS
            registers[address - start_address: address - start_address + count] = values
            return None
        values = [int(v) for v in (set_values if isinstance(set_values, list) else [set_values])]
        if not self.model.modbus_write(address, values):
            return ExcCodes.ILLEGAL_ADDRESS
        return None

    async def _main(self) -> None:
        from pymodbus.server import ModbusTcpServer
        from pymodbus.simulator import DataType, SimData, SimDevice

        device = SimDevice(
            id=self.device_id,
            simdata=[SimData(address=1000, count=700, values=0, datatype=DataType.REGISTERS)],
            action=self._action)
        self._server = ModbusTcpServer(device, address=(self.host, self.port))
        await self._server.serve_forever(background=True)
        self._ready.set()

    def _run(self) -> None:
        self._loop = asyncio.new_event_loop()
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._main())
            self._loop.run_forever()
        except BaseException as exc:  # surfaced by start()
            self._error = exc
            self._ready.set()
        finally:
            self._loop.close()

    def start(self) -> "FakeInspireModbusServer":
        self._thread = threading.Thread(target=self._run, name="fake-inspire-modbus", daemon=True)
        self._thread.start()
        if not self._ready.wait(5.0):
            raise RuntimeError("the fake Modbus server did not start within 5 s")
        if self._error is not None:
            raise RuntimeError(f"the fake Modbus server failed to start: {self._error}")
        return self

    def close(self) -> None:
        if self._loop is not None and self._loop.is_running():
            async def _shutdown():
                if self._server is not None:
                    await self._server.shutdown()
                asyncio.get_running_loop().stop()

            asyncio.run_coroutine_threadsafe(_shutdown(), self._loop)
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def __enter__(self) -> "FakeInspireModbusServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


def _free_port(host: str) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]
