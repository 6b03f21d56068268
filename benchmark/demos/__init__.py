"""The shipped demonstrations (one per task), their scripted experts and recover-point detection.

``data/<task>.npz`` is a :class:`autoserl.demo.Demonstration` recorded by
``autoserl-bench demo record TASK`` (:mod:`benchmark.demos.record`).
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["DATA_DIR", "demo_path"]

DATA_DIR = Path(__file__).resolve().parent / "data"


def demo_path(task: str) -> Path:
    """Where the shipped demo of ``task`` lives (it may not exist yet)."""
    return DATA_DIR / f"{task}.npz"
