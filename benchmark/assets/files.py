"""Where the assets live and how their files are written and read, byte for byte reproducibly."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ASSETS_ENV",
    "MANIFEST",
    "SOURCE_MESH",
    "assets_root",
    "part_filename",
    "read_obj",
    "round_vertices",
    "sha256_file",
    "urdf_filename",
    "write_json",
    "write_obj",
]

ASSETS_ENV = "AUTOSERL_ASSETS_DIR"
MANIFEST = "manifest.json"
SOURCE_MESH = "source.obj"
FORMAT_VERSION = 1

# Vertices are stored in metres with 7 decimals (0.1 µm): far below any clearance here, and it
# removes the float noise in the last bits that would otherwise make the bytes (and hashes)
# depend on the machine.
_DECIMALS = 7


def assets_root() -> Path:
    """``$AUTOSERL_ASSETS_DIR`` if set, else the repository's ``assets/`` folder."""
    env = os.environ.get(ASSETS_ENV)
    if env:
        return Path(env).expanduser().resolve()
    return Path(__file__).resolve().parents[2] / "assets"


def part_filename(index: int) -> str:
    return f"part_{index:03d}.obj"


def urdf_filename(name: str) -> str:
    return f"{name}.urdf"


def round_vertices(vertices: np.ndarray) -> np.ndarray:
    """The vertices exactly as they will be read back from the file (``+ 0.0`` turns -0 into 0)."""
    return np.round(np.asarray(vertices, dtype=np.float64), _DECIMALS) + 0.0


def write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray, comment: str) -> None:
    v = round_vertices(vertices)
    f = np.asarray(faces, dtype=np.int64)
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"{path.name}: face indices out of range")
    lines = [f"# {comment}", "# units: metres"]
    lines += [f"v {x:.{_DECIMALS}f} {y:.{_DECIMALS}f} {z:.{_DECIMALS}f}" for x, y, z in v]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8", newline="\n")


def read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (V, 3) float64, faces (F, 3) int64)`` of a triangle OBJ written by write_obj."""
    vertices: list[list[float]] = []
    faces: list[list[int]] = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("v "):
            vertices.append([float(t) for t in line.split()[1:4]])
        elif line.startswith("f "):
            faces.append([int(t.split("/")[0]) - 1 for t in line.split()[1:4]])
    return (
        np.asarray(vertices, dtype=np.float64).reshape(-1, 3),
        np.asarray(faces, dtype=np.int64).reshape(-1, 3),
    )


def sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write_json(path: Path, data: Any) -> None:
    """Indented JSON with lists of numbers (vectors, poses) kept on one line."""
    path.write_text(_dumps(data, 0) + "\n", encoding="utf-8", newline="\n")


def _dumps(value: Any, level: int) -> str:
    pad, inner = "  " * level, "  " * (level + 1)
    if isinstance(value, dict):
        if not value:
            return "{}"
        items = [f"{inner}{json.dumps(k)}: {_dumps(v, level + 1)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(value, (list, tuple)):
        if all(not isinstance(v, (dict, list, tuple)) for v in value):
            return json.dumps(list(value))
        items = [f"{inner}{_dumps(v, level + 1)}" for v in value]
        return "[\n" + ",\n".join(items) + "\n" + pad + "]"
    return json.dumps(value)
