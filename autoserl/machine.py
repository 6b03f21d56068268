"""What a run ran on, recorded with it.

A simulated run at a fixed pacing (``async_learner`` off) is reproducible bit for bit, but only
on the same numerical path: torch and inductor pick their vector kernels by the CPU's
instruction set (AVX2, AVX-512), and kernels of another width sum in another order. Two runs of
one seed on an AVX2 and an AVX-512 CPU agree to ~1e-4 in the first learner losses and then take
different paths. ``machine.jsonl`` in the run directory (one line per start or resume) says
which path a run took, so a reproduction can be checked against it. It also names the code:
the git commit the ``autoserl`` package was imported from, where that is a git checkout.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import time
from importlib import metadata
from pathlib import Path
from typing import Any

MACHINE_LOG = "machine.jsonl"


def _cpu_model() -> str | None:
    """``model name`` of /proc/cpuinfo, with the family and model numbers (an "AMD EPYC" of
    another generation has another instruction set); the platform's processor elsewhere."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or None
    fields: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip():
            break  # the first processor is enough
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    name = fields.get("model name") or platform.processor() or None
    if name and "cpu family" in fields and "model" in fields:
        name += f" (family {fields['cpu family']}, model {fields['model']})"
    return name


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def _git(root: Path, *args: str) -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                              timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def source_commit() -> str | None:
    """The commit of the git checkout the ``autoserl`` package runs from, ``+dirty`` when a
    tracked file differs from it; ``None`` for an installed copy (a package inside some other
    repository's ignored folder, a virtual environment's, is not that repository's code)."""
    root = Path(__file__).resolve().parent.parent
    top = _git(root, "rev-parse", "--show-toplevel")
    if top is None or Path(top).resolve() != root:
        return None
    commit = _git(root, "rev-parse", "--short=12", "HEAD")
    if commit is None:
        return None
    changed = _git(root, "status", "--porcelain", "--untracked-files=no")
    return commit + ("+dirty" if changed else "")


def describe() -> dict[str, Any]:
    """The machine and the numerical libraries: CPU, torch's CPU kernel level, GPU, versions."""
    import torch

    return {
        "cpu": _cpu_model(),
        "cpus": os.cpu_count(),
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "cuda_device": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "sapien": _version("sapien"),
        "autoserl": _version("autoserl"),
        "code": source_commit(),
    }


def record(run_dir: Path | str, step: int) -> dict[str, Any]:
    """Append this machine's :func:`describe` to ``run_dir/machine.jsonl`` with the env step the
    run starts or resumes at; returns the entry."""
    entry = {"step": int(step), "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
             **describe()}
    with open(Path(run_dir) / MACHINE_LOG, "a") as f:
        f.write(json.dumps(entry) + "\n")
    return entry
