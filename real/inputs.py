"""Non-blocking operator input: success / abort key presses for the reward.

The env polls an input source once per step and never waits on it: SERL's ``input()`` prompts in
the middle of a run froze the robot loop. Every source has ``poll() -> "success" | "abort" | None``
and ``clear()`` (the env drops stale presses at each reset). A :class:`~real.interfaces.Teleop`
device is also a source (its buttons).
"""

from __future__ import annotations

import os
import queue
import select
import sys
import threading
from typing import Protocol, runtime_checkable

__all__ = ["EVENTS", "KeySource", "QueueKeySource", "TerminalKeySource"]

EVENTS = ("success", "abort")


@runtime_checkable
class KeySource(Protocol):
    def poll(self) -> str | None: ...

    def clear(self) -> None: ...


class QueueKeySource:
    """Events pushed by code (tests, a GUI, a remote button): ``press("success")``."""

    def __init__(self) -> None:
        self._q: queue.SimpleQueue[str] = queue.SimpleQueue()

    def press(self, event: str) -> None:
        if event not in EVENTS:
            raise ValueError(f"event must be one of {EVENTS}, got {event!r}")
        self._q.put(event)

    def poll(self) -> str | None:
        try:
            return self._q.get_nowait()
        except queue.Empty:
            return None

    def clear(self) -> None:
        while self.poll() is not None:
            pass

    def close(self) -> None:
        pass


class TerminalKeySource:
    """Single key presses on the controlling terminal, read by a background thread.

    The terminal is put in cbreak mode (no Enter needed, no echo) while the source is open and
    restored on :meth:`close` (also at interpreter exit through the context manager). Default
    keys: ``s`` success, ``a`` abort.
    """

    def __init__(self, keys: dict[str, str] | None = None, stream=None):
        self.keys = dict(keys or {"s": "success", "a": "abort"})
        for key, event in self.keys.items():
            if len(key) != 1 or event not in EVENTS:
                raise ValueError(f"key map entries must be one character → {EVENTS}, "
                                 f"got {key!r} → {event!r}")
        self._stream = stream if stream is not None else sys.stdin
        self._events = QueueKeySource()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._saved = None

    def open(self) -> "TerminalKeySource":
        import termios
        import tty

        fd = self._stream.fileno()
        if not os.isatty(fd):
            raise RuntimeError(
                "TerminalKeySource needs an interactive terminal on stdin; use a teleop device's "
                "buttons or a success predicate (reward.mode) when running unattended")
        self._saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)
        self._thread = threading.Thread(target=self._run, args=(fd,), daemon=True,
                                        name="terminal-keys")
        self._thread.start()
        return self

    def _run(self, fd: int) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.05)
            if not ready:
                continue
            ch = os.read(fd, 1).decode(errors="ignore").lower()
            if ch in self.keys:
                self._events.press(self.keys[ch])

    def poll(self) -> str | None:
        return self._events.poll()

    def clear(self) -> None:
        self._events.clear()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._saved is not None:
            import termios

            termios.tcsetattr(self._stream.fileno(), termios.TCSADRAIN, self._saved)
            self._saved = None

    def __enter__(self) -> "TerminalKeySource":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()
