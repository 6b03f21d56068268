"""Parametric meshes of the insertion tasks' objects, made with trimesh.

Units are metres. Every asset has its own frame, the same convention for all of them:

* **Held objects** (``plug``, ``usb_plug``): origin at the centre of the body's bottom face, the
  face the prongs / the metal shell stick out of; ``+z`` points from the tips into the body; the
  prongs / shell extend along ``-z`` to ``z = -insert_length``. The body occupies
  ``0 <= z <= body_size[2]``.
* **Fixtures** (``socket``, ``usb_port``): origin at the centre of the entry face (the face with the
  openings); ``+z`` is that face's outward normal; the material occupies ``-thickness <= z <= 0``.
  The held object moves along ``-z`` while it goes in.

With these frames the fully inserted held object sits at the identity pose in its fixture's frame:
the body's bottom face rests flush on the entry face and the tips are ``insert_length`` deep.

Each generator returns a :class:`Shape`: the source mesh (the visual and the input to CoACD), the
exact convex parts where the object is a union of boxes (held objects), and the key geometry as
plain JSON-ready data (see :mod:`benchmark.assets.library` for its typed form).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh

__all__ = [
    "PlugParams",
    "Shape",
    "SocketParams",
    "UsbPlugParams",
    "UsbPortParams",
    "plug_shape",
    "socket_shape",
    "usb_plug_shape",
    "usb_port_shape",
]

# How far a cutting box reaches past the material, so booleans never meet coplanar faces.
_CUT_MARGIN = 0.002


@dataclass(frozen=True)
class PlugParams:
    """A two-prong plug: a box body with two flat parallel prongs (NEMA-like spacing).

    ``prong_size`` is (thickness along x, width along y, length along z); the prongs' centres sit
    at ``x = ±prong_spacing / 2``.
    """

    body_size: tuple[float, float, float] = (0.024, 0.016, 0.020)
    prong_size: tuple[float, float, float] = (0.0010, 0.0040, 0.0100)
    prong_spacing: float = 0.0127
    density: float = 1200.0  # kg/m³, a filled plastic; used for the URDF's inertial

    def __post_init__(self) -> None:
        _positive("body_size", self.body_size)
        _positive("prong_size", self.prong_size)
        if self.prong_spacing <= self.prong_size[0]:
            raise ValueError("prong_spacing must exceed the prong thickness (prongs would merge)")
        if self.prong_spacing + self.prong_size[0] > self.body_size[0]:
            raise ValueError("the prongs must lie under the body (prong_spacing too large)")


@dataclass(frozen=True)
class SocketParams:
    """A wall plate with two through slots that take :class:`PlugParams`' prongs.

    Each slot is the prong's cross-section plus ``clearance`` on every side.
    """

    plug: PlugParams = field(default_factory=PlugParams)
    clearance: float = 0.0005
    plate_size: tuple[float, float, float] = (0.040, 0.040, 0.012)
    density: float = 1200.0

    def __post_init__(self) -> None:
        _positive("plate_size", self.plate_size)
        if not 0 < self.clearance < 0.005:
            raise ValueError(f"clearance must be in (0, 5 mm), got {self.clearance!r} m")
        if self.plate_size[2] < self.plug.prong_size[2]:
            raise ValueError("the plate must be at least as thick as the prongs are long")
        slot_x, slot_y = self.slot_size
        if self.plug.prong_spacing + slot_x > self.plate_size[0] or slot_y > self.plate_size[1]:
            raise ValueError("the slots do not fit in the plate")

    @property
    def slot_size(self) -> tuple[float, float]:
        t, w, _ = self.plug.prong_size
        return (t + 2 * self.clearance, w + 2 * self.clearance)


@dataclass(frozen=True)
class UsbPlugParams:
    """A USB-A plug: an overmoulded body with the metal shell (modelled solid) below it."""

    body_size: tuple[float, float, float] = (0.016, 0.008, 0.022)
    shell_size: tuple[float, float, float] = (0.0120, 0.0045, 0.0120)
    density: float = 1500.0

    def __post_init__(self) -> None:
        _positive("body_size", self.body_size)
        _positive("shell_size", self.shell_size)
        if self.shell_size[0] > self.body_size[0] or self.shell_size[1] > self.body_size[1]:
            raise ValueError("the shell must not be wider than the body")


@dataclass(frozen=True)
class UsbPortParams:
    """A USB-A receptacle: a block with a blind rectangular opening for the plug's shell.

    The opening is the shell's cross-section plus ``clearance`` per side and ``opening_depth``
    deep (deeper than the shell is long, so the body seats on the entry face).
    """

    plug: UsbPlugParams = field(default_factory=UsbPlugParams)
    clearance: float = 0.0005
    block_size: tuple[float, float, float] = (0.030, 0.020, 0.020)
    opening_depth: float = 0.014
    density: float = 1200.0

    def __post_init__(self) -> None:
        _positive("block_size", self.block_size)
        if not 0 < self.clearance < 0.005:
            raise ValueError(f"clearance must be in (0, 5 mm), got {self.clearance!r} m")
        if not self.plug.shell_size[2] < self.opening_depth < self.block_size[2]:
            raise ValueError("opening_depth must exceed the shell length and stay inside the block")
        ox, oy = self.opening_size
        if ox >= self.block_size[0] or oy >= self.block_size[1]:
            raise ValueError("the opening does not fit in the block")

    @property
    def opening_size(self) -> tuple[float, float]:
        sx, sy, _ = self.plug.shell_size
        return (sx + 2 * self.clearance, sy + 2 * self.clearance)


@dataclass
class Shape:
    """What a generator returns.

    ``parts`` holds the exact convex parts of a union-of-boxes object (held objects); it is
    ``None`` for fixtures, whose parts come from CoACD. ``geometry`` is JSON-ready (lists, floats,
    strings), in metres, in the asset's frame.
    """

    mesh: trimesh.Trimesh
    parts: list[trimesh.Trimesh] | None
    geometry: dict[str, Any]


def plug_shape(p: PlugParams) -> Shape:
    bx, by, bz = p.body_size
    t, w, length = p.prong_size
    body = _box(p.body_size, (0.0, 0.0, bz / 2))
    centres = [(-p.prong_spacing / 2, 0.0, -length / 2), (p.prong_spacing / 2, 0.0, -length / 2)]
    prongs = [_box(p.prong_size, c) for c in centres]
    geometry = {
        "role": "held",
        "insert_axis": [0.0, 0.0, -1.0],
        "tip_offset": [0.0, 0.0, -length],
        "insert_length": length,
        "body_size": list(p.body_size),
        "body_center": [0.0, 0.0, bz / 2],
        "inserts": [{"center": list(c), "size": list(p.prong_size)} for c in centres],
        "symmetry_z": 2,
    }
    return Shape(_union([body, *prongs]), [body, *prongs], geometry)


def socket_shape(p: SocketParams) -> Shape:
    px, py, pz = p.plate_size
    sx, sy = p.slot_size
    plate = _box(p.plate_size, (0.0, 0.0, -pz / 2))
    xs = (-p.plug.prong_spacing / 2, p.plug.prong_spacing / 2)
    cuts = [_box((sx, sy, pz + 2 * _CUT_MARGIN), (x, 0.0, -pz / 2)) for x in xs]
    mesh = _difference(plate, cuts)
    holes = [{"center": [x, 0.0, 0.0], "size": [sx, sy], "depth": pz, "through": True} for x in xs]
    geometry = _fixture_geometry(
        mate="plug",
        full_depth=p.plug.prong_size[2],
        clearance=p.clearance,
        outer_size=p.plate_size,
        holes=holes,
    )
    return Shape(mesh, None, geometry)


def usb_plug_shape(p: UsbPlugParams) -> Shape:
    bz = p.body_size[2]
    length = p.shell_size[2]
    body = _box(p.body_size, (0.0, 0.0, bz / 2))
    shell_centre = (0.0, 0.0, -length / 2)
    shell = _box(p.shell_size, shell_centre)
    geometry = {
        "role": "held",
        "insert_axis": [0.0, 0.0, -1.0],
        "tip_offset": [0.0, 0.0, -length],
        "insert_length": length,
        "body_size": list(p.body_size),
        "body_center": [0.0, 0.0, bz / 2],
        "inserts": [{"center": list(shell_centre), "size": list(p.shell_size)}],
        "symmetry_z": 2,
    }
    return Shape(_union([body, shell]), [body, shell], geometry)


def usb_port_shape(p: UsbPortParams) -> Shape:
    bx, by, bz = p.block_size
    ox, oy = p.opening_size
    block = _box(p.block_size, (0.0, 0.0, -bz / 2))
    cut_height = p.opening_depth + _CUT_MARGIN
    cut = _box((ox, oy, cut_height), (0.0, 0.0, _CUT_MARGIN - cut_height / 2))
    mesh = _difference(block, [cut])
    hole = {"center": [0.0, 0.0, 0.0], "size": [ox, oy], "depth": p.opening_depth, "through": False}
    geometry = _fixture_geometry(
        mate="usb_plug",
        full_depth=p.plug.shell_size[2],
        clearance=p.clearance,
        outer_size=p.block_size,
        holes=[hole],
    )
    return Shape(mesh, None, geometry)


# --- helpers -------------------------------------------------------------------------------------


def _fixture_geometry(
    *,
    mate: str,
    full_depth: float,
    clearance: float,
    outer_size: tuple[float, float, float],
    holes: list[dict[str, Any]],
) -> dict[str, Any]:
    """The geometry record of a fixture in the frame of the module docstring: the held object
    goes in along ``-z`` through the entry face at the origin and is home at the identity pose."""
    return {
        "role": "fixture",
        "mate": mate,
        "insert_axis": [0.0, 0.0, -1.0],
        "entry_point": [0.0, 0.0, 0.0],
        "inserted_pose": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        "full_depth": full_depth,
        "clearance": clearance,
        "outer_size": list(outer_size),
        "holes": holes,
    }


def _positive(name: str, values: tuple[float, ...]) -> None:
    if len(values) != 3 or not all(np.isfinite(v) and v > 0 for v in values):
        raise ValueError(f"{name} must be three positive lengths in metres, got {values!r}")


def _box(size: tuple[float, ...], centre: tuple[float, ...]) -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=np.asarray(size, dtype=np.float64))
    mesh.apply_translation(np.asarray(centre, dtype=np.float64))
    return mesh


def _union(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    return _checked(trimesh.boolean.union(meshes, engine="manifold"))


def _difference(base: trimesh.Trimesh, cuts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    return _checked(trimesh.boolean.difference([base, *cuts], engine="manifold"))


def _checked(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    if not mesh.is_watertight or mesh.volume <= 0:
        raise RuntimeError("mesh boolean produced a mesh that is not a closed solid")
    return mesh
