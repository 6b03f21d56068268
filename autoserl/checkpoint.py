"""Training checkpoints: one directory, swapped in atomically, so a killed run loses nothing.

Layout of ``RUN/checkpoint/``: ``state.pt`` (agent, optimizers, counters, intervention state, random
generators), ``demo_buffer.npz`` and ``replay_buffer.npz``. A new checkpoint is written to a
temporary sibling directory and only then renamed into place; a crash at any moment leaves either
the old or the new checkpoint complete (``checkpoint.old`` covers the instant between the two
renames).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import torch

from autoserl.atomic import fsync_dir
from autoserl.learner.buffers import DemoBuffer, ReplayBuffer

STATE_FILE = "state.pt"
DEMO_BUFFER_FILE = "demo_buffer.npz"
REPLAY_BUFFER_FILE = "replay_buffer.npz"
CHECKPOINT_FORMAT = 1
_READ_ATTEMPTS = 5  # a checkpoint swapped in while it is read is read again, this many times


def save_checkpoint(run_dir: str | os.PathLike, state: dict[str, Any], demo_buffer: DemoBuffer,
                    replay_buffer: ReplayBuffer) -> Path:
    """Write ``state`` and both buffers as ``run_dir/checkpoint`` atomically; returns its path."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    final, old = run_dir / "checkpoint", run_dir / "checkpoint.old"
    tmp = Path(tempfile.mkdtemp(prefix="checkpoint.tmp-", dir=run_dir))
    try:
        with open(tmp / STATE_FILE, "wb") as fh:
            torch.save({"format": CHECKPOINT_FORMAT, **state}, fh)
            fh.flush()
            os.fsync(fh.fileno())
        demo_buffer.save(tmp / DEMO_BUFFER_FILE)
        replay_buffer.save(tmp / REPLAY_BUFFER_FILE)
        fsync_dir(tmp)
        if final.exists():
            if old.exists():
                shutil.rmtree(old)
            os.replace(final, old)
        os.replace(tmp, final)
        fsync_dir(run_dir)
        if old.exists():
            shutil.rmtree(old)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def find_checkpoint(run_dir: str | os.PathLike) -> Path | None:
    """The complete checkpoint in ``run_dir`` (``checkpoint``, else ``checkpoint.old``), if any."""
    run_dir = Path(run_dir)
    for name in ("checkpoint", "checkpoint.old"):
        path = run_dir / name
        if (path / STATE_FILE).is_file():
            return path
    return None


def load_checkpoint(path: str | os.PathLike, device: str | torch.device = "cpu"
                    ) -> tuple[dict[str, Any], DemoBuffer, ReplayBuffer]:
    """Read a checkpoint directory (or a run directory holding one).

    The run may still be training: if it swaps in a new checkpoint while this reads its three
    files, the read starts over, so the state and the buffers always come from one checkpoint."""
    path = Path(path)
    for _ in range(_READ_ATTEMPTS):
        directory = path if (path / STATE_FILE).is_file() else find_checkpoint(path)
        if directory is None:
            raise ValueError(f"no checkpoint in {path} (expected {path}/checkpoint/{STATE_FILE})")
        try:
            identity = directory.stat().st_ino
        except FileNotFoundError:  # renamed between finding it and reading it
            continue
        try:
            loaded = _read_checkpoint(directory, device)
        except (OSError, ValueError):
            if _swapped(directory, identity):
                continue
            raise
        if not _swapped(directory, identity):
            return loaded
    raise ValueError(f"{path}: its checkpoint was replaced {_READ_ATTEMPTS} times while it was "
                     f"being read; try again")


def _swapped(directory: Path, identity: int) -> bool:
    """Whether ``directory`` is no longer the directory (inode) that was being read."""
    try:
        return directory.stat().st_ino != identity
    except FileNotFoundError:
        return True


def _read_checkpoint(path: Path, device: str | torch.device
                     ) -> tuple[dict[str, Any], DemoBuffer, ReplayBuffer]:
    try:
        state = torch.load(path / STATE_FILE, map_location=device, weights_only=False)
    except Exception as exc:  # torch raises many types for a damaged file
        raise ValueError(f"{path / STATE_FILE} is not a readable checkpoint: {exc}") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path / STATE_FILE}: unsupported checkpoint format "
                         f"{state.get('format') if isinstance(state, dict) else None!r}")
    demo_buffer = DemoBuffer.load(path / DEMO_BUFFER_FILE, device=device)
    replay_buffer = ReplayBuffer.load(path / REPLAY_BUFFER_FILE, device=device)
    return state, demo_buffer, replay_buffer
