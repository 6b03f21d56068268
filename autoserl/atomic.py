"""Writing files so that a crash at any instant leaves either the old file or the new one."""

from __future__ import annotations

import contextlib
import csv
import os
import tempfile
from pathlib import Path
from typing import IO, Iterable, Iterator, Sequence

import numpy as np


def fsync_dir(path: str | os.PathLike) -> None:
    """Make a rename inside ``path`` durable (best effort where the OS refuses)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def _replacing(path: Path, mode: str) -> Iterator[IO]:
    """A temporary file beside ``path``; fsynced and renamed onto it when the block succeeds."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)  # mkstemp's 0600 would hide shared files from other users
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


def atomic_savez(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> Path:
    """``np.savez`` to ``path`` through a temporary file in the same folder, fsynced and renamed
    into place. Returns ``path`` (with ``.npz`` appended if it lacks it)."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    with _replacing(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` the same way (a reader sees the old file or all the new)."""
    path = Path(path)
    with _replacing(path, "w") as fh:
        fh.write(text)
    return path


def atomic_write_csv(path: str | os.PathLike, fieldnames: Sequence[str],
                     rows: Iterable[dict]) -> Path:
    """Write ``rows`` under a ``fieldnames`` header to ``path`` the same way."""
    path = Path(path)
    with _replacing(path, "w") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(fieldnames))
        writer.writeheader()
        writer.writerows(rows)
    return path
