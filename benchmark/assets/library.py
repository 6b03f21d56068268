"""Load the built assets and check that they are complete and current.

Units are metres (kg for mass) throughout; every array is expressed in the asset's own frame
(see :mod:`benchmark.assets.shapes` for the frames). Poses are ``(7,)`` arrays, xyz + quaternion
**xyzw** (DESIGN.md).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import trimesh

from autoserl.pose import compose, inverse
from benchmark.assets import files
from benchmark.assets.specs import ASSET_NAMES, TASK_ASSETS, spec

__all__ = [
    "Asset",
    "AssetError",
    "AssetProblem",
    "ConvexPart",
    "FixtureGeometry",
    "HeldGeometry",
    "Hole",
    "ShapeGeometry",
    "Insert",
    "check_assets",
    "inserted_pose",
    "insertion_state",
    "load_asset",
    "load_task_assets",
]

BUILD_COMMAND = "autoserl-bench assets build"


class AssetError(RuntimeError):
    """An asset is missing, stale or unreadable; the message names the file and the fix."""


def _ro(a: Any, dtype: Any = np.float64) -> np.ndarray:
    arr = np.array(a, dtype=dtype)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class ConvexPart:
    """One convex collision part: the convex hull of ``vertices``."""

    path: Path
    vertices: np.ndarray  # (V, 3) float64, metres, asset frame
    faces: np.ndarray  # (F, 3) int64 indices into vertices

    def trimesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices.copy(), self.faces.copy(), process=False)


@dataclass(frozen=True)
class Hole:
    """An opening of a fixture: ``size`` (x, y) centred at ``center`` on the entry face."""

    center: np.ndarray  # (3,) on the entry face (z = 0)
    size: np.ndarray  # (2,) x, y extent
    depth: float  # how deep the opening goes along the insertion axis
    through: bool  # True: open at the far side (a slot through the plate)


@dataclass(frozen=True)
class Insert:
    """A part of a held object that goes in (a prong, the USB shell): a box."""

    center: np.ndarray  # (3,)
    size: np.ndarray  # (3,) x, y, z extent


@dataclass(frozen=True)
class FixtureGeometry:
    mate: str  # name of the held asset that inserts here
    insert_axis: np.ndarray  # (3,) unit: direction the mate travels while inserting (-z)
    entry_point: np.ndarray  # (3,) centre of the entry face (the origin)
    inserted_pose: np.ndarray  # (7,) the mate's frame in this frame when fully inserted
    full_depth: float  # the mate's tip depth below the entry face when fully inserted
    clearance: float  # per side, between an insert and its opening
    outer_size: np.ndarray  # (3,) outer box; the material spans z in [-outer_size[2], 0]
    holes: tuple[Hole, ...]


@dataclass(frozen=True)
class HeldGeometry:
    insert_axis: np.ndarray  # (3,) unit, held frame: direction of travel when inserting (-z)
    tip_offset: np.ndarray  # (3,) centre of the tips (prong ends / shell end), held frame
    insert_length: float  # how far the inserts stick out of the body
    body_size: np.ndarray  # (3,) the body box, which the gripper holds
    body_center: np.ndarray  # (3,)
    inserts: tuple[Insert, ...]
    symmetry_z: int  # the shape maps onto itself under rotations of 360°/symmetry_z about z


@dataclass(frozen=True)
class ShapeGeometry:
    """Key geometry of the UR5 tasks' assets (:mod:`benchmark.assets.ur5_shapes`): a ``kind``
    (``hook``, ``apertured``, ``hook_tool``, ``cabinet``, ``drawer``) and its values by name."""

    kind: str
    values: dict[str, Any]

    def __getitem__(self, key: str) -> Any:
        return self.values[key]

    def array(self, key: str) -> np.ndarray:
        return _ro(self.values[key])


@dataclass(frozen=True)
class Asset:
    """A built asset, read from ``assets/<name>/``.

    ``parts`` are the collision geometry (exact boxes for held objects, CoACD hulls for fixtures);
    ``source_mesh`` is the full mesh, for visuals. The URDF has one link named ``name`` with the
    source mesh as visual and each part as a collision mesh, relative paths, no ``<material>``.
    ``mass``/``center_of_mass``/``inertia`` (about the centre of mass, asset axes) come from the
    source mesh and the spec's density; the URDF's ``<inertial>`` holds the same values.
    """

    name: str
    role: str  # "held" | "fixture"
    directory: Path
    urdf: Path
    source_mesh: Path
    parts: tuple[ConvexPart, ...]
    geometry: FixtureGeometry | HeldGeometry | ShapeGeometry
    params: dict[str, Any]
    mass: float
    center_of_mass: np.ndarray
    inertia: np.ndarray
    manifest: dict[str, Any]

    @property
    def part_paths(self) -> list[Path]:
        return [p.path for p in self.parts]

    @property
    def part_vertices(self) -> list[np.ndarray]:
        return [p.vertices for p in self.parts]

    def source_trimesh(self) -> trimesh.Trimesh:
        v, f = files.read_obj(self.source_mesh)
        return trimesh.Trimesh(v, f, process=False)


@dataclass(frozen=True)
class AssetProblem:
    name: str
    path: Path
    problem: str

    def __str__(self) -> str:
        return f"{self.path}: {self.problem}. Fix: {BUILD_COMMAND} {self.name}"


# --- checking -------------------------------------------------------------------------------------


def _check_one(name: str, root: Path) -> list[AssetProblem]:
    directory = root / name
    manifest_path = directory / files.MANIFEST
    if not manifest_path.is_file():
        return [AssetProblem(name, manifest_path, "missing (the asset was never built here)")]
    try:
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
        expected = dict(manifest["files"])
    except (ValueError, KeyError, TypeError) as exc:
        return [AssetProblem(name, manifest_path, f"unreadable manifest ({exc})")]
    problems = []
    s = spec(name)
    if manifest.get("format") != files.FORMAT_VERSION:
        problems.append(AssetProblem(name, manifest_path, "written in another manifest format"))
    if manifest.get("params") != s.params_dict():
        problems.append(
            AssetProblem(
                name,
                manifest_path,
                "stale: built with other mesh parameters than benchmark/assets/specs.py now gives",
            )
        )
    if manifest.get("decomposition") != s.decomposition_dict():
        problems.append(
            AssetProblem(
                name,
                manifest_path,
                "stale: built with other CoACD parameters than benchmark/assets/specs.py now gives",
            )
        )
    for filename, digest in expected.items():
        path = directory / filename
        if not path.is_file():
            problems.append(AssetProblem(name, path, "missing file listed in the manifest"))
            continue
        actual = files.sha256_file(path)
        if actual != digest:
            problems.append(
                AssetProblem(
                    name,
                    path,
                    f"stale or edited: sha256 {actual[:12]}… but the manifest says {digest[:12]}…",
                )
            )
    listed = set(expected) | {files.MANIFEST}
    for path in sorted(directory.glob("part_*.obj")):
        if path.name not in listed:
            problems.append(AssetProblem(name, path, "stray part not in the manifest"))
    return problems


def check_assets(
    names: Sequence[str] | None = None, root: Path | None = None
) -> list[AssetProblem]:
    """Every problem with the named assets (default: all); an empty list means all is current."""
    root = Path(root) if root is not None else files.assets_root()
    problems: list[AssetProblem] = []
    for name in names or ASSET_NAMES:
        problems += _check_one(name, root)
    return problems


# --- loading --------------------------------------------------------------------------------------


def _fixture_geometry(g: dict[str, Any]) -> FixtureGeometry:
    return FixtureGeometry(
        mate=g["mate"],
        insert_axis=_ro(g["insert_axis"]),
        entry_point=_ro(g["entry_point"]),
        inserted_pose=_ro(g["inserted_pose"]),
        full_depth=float(g["full_depth"]),
        clearance=float(g["clearance"]),
        outer_size=_ro(g["outer_size"]),
        holes=tuple(
            Hole(_ro(h["center"]), _ro(h["size"]), float(h["depth"]), bool(h["through"]))
            for h in g["holes"]
        ),
    )


def _held_geometry(g: dict[str, Any]) -> HeldGeometry:
    return HeldGeometry(
        insert_axis=_ro(g["insert_axis"]),
        tip_offset=_ro(g["tip_offset"]),
        insert_length=float(g["insert_length"]),
        body_size=_ro(g["body_size"]),
        body_center=_ro(g["body_center"]),
        inserts=tuple(Insert(_ro(i["center"]), _ro(i["size"])) for i in g["inserts"]),
        symmetry_z=int(g["symmetry_z"]),
    )


def load_asset(name: str, root: Path | None = None, verify: bool = True) -> Asset:
    """Read asset ``name`` (``plug``, ``socket``, ``usb_plug``, ``usb_port``).

    With ``verify`` (the default) the files are checked against the manifest first and an
    :class:`AssetError` names every missing or stale file and the command that fixes it.
    Results are cached per (name, root) once verified.
    """
    spec(name)  # unknown names: ValueError
    root = Path(root).resolve() if root is not None else files.assets_root()
    return _load(name, root, verify)


@lru_cache(maxsize=None)
def _load(name: str, root: Path, verify: bool) -> Asset:
    if verify:
        problems = check_assets([name], root)
        if problems:
            raise AssetError("\n".join(str(p) for p in problems))
    directory = root / name
    try:
        manifest = json.loads((directory / files.MANIFEST).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise AssetError(str(AssetProblem(name, directory / files.MANIFEST, "missing"))) from None
    parts = []
    for filename in manifest["parts"]:
        v, f = files.read_obj(directory / filename)
        parts.append(ConvexPart(directory / filename, _ro(v), _ro(f, np.int64)))
    g = manifest["geometry"]
    if "kind" in g:
        geometry: FixtureGeometry | HeldGeometry | ShapeGeometry = ShapeGeometry(g["kind"], g)
    elif manifest["role"] == "fixture":
        geometry = _fixture_geometry(g)
    else:
        geometry = _held_geometry(g)
    mp = manifest["mass_properties"]
    return Asset(
        name=name,
        role=manifest["role"],
        directory=directory,
        urdf=directory / manifest["urdf"],
        source_mesh=directory / manifest["source_mesh"],
        parts=tuple(parts),
        geometry=geometry,
        params=manifest["params"],
        mass=float(mp["mass"]),
        center_of_mass=_ro(mp["center_of_mass"]),
        inertia=_ro(mp["inertia"]),
        manifest=manifest,
    )


def load_task_assets(task: str, root: Path | None = None) -> tuple[Asset, Asset]:
    """``(held, fixture)`` of a task (:data:`benchmark.assets.specs.TASK_ASSETS`)."""
    try:
        held, fixture = TASK_ASSETS[task]
    except KeyError:
        raise ValueError(f"no assets for task {task!r}; known: {', '.join(TASK_ASSETS)}") from None
    return load_asset(held, root), load_asset(fixture, root)


# --- insertion geometry ---------------------------------------------------------------------------


def _fixture_geom(fixture: Asset) -> FixtureGeometry:
    if not isinstance(fixture.geometry, FixtureGeometry):
        raise ValueError(f"{fixture.name} is a held object, not a fixture")
    return fixture.geometry


def inserted_pose(fixture: Asset, fixture_pose: Sequence[float]) -> np.ndarray:
    """The mate's pose (its frame, in the parent frame of ``fixture_pose``) when fully inserted."""
    return compose(np.asarray(fixture_pose, dtype=np.float64), _fixture_geom(fixture).inserted_pose)


def insertion_state(
    fixture: Asset,
    fixture_pose: Sequence[float],
    held: Asset,
    held_pose: Sequence[float],
) -> tuple[float, float]:
    """``(depth, lateral)`` of the held object's tip relative to the fixture's opening, metres.

    ``depth`` is how far the tip centre (``held.geometry.tip_offset``) is past the entry face
    along the insertion axis: negative above the face, ``fixture.geometry.full_depth`` when fully
    inserted. ``lateral`` is the tip centre's distance from the insertion line (the axis through
    the fully inserted tip), 0 when centred. Both poses are in the same parent frame.
    """
    fg = _fixture_geom(fixture)
    if not isinstance(held.geometry, HeldGeometry):
        raise ValueError(f"{held.name} is a fixture, not a held object")
    tip_pose = np.concatenate([held.geometry.tip_offset, [0.0, 0.0, 0.0, 1.0]])
    tip_world = compose(np.asarray(held_pose, dtype=np.float64), tip_pose)
    tip = compose(inverse(np.asarray(fixture_pose, dtype=np.float64)), tip_world)[:3]
    goal = compose(fg.inserted_pose, tip_pose)[:3]
    axis = fg.insert_axis
    depth = float(np.dot(tip - fg.entry_point, axis))
    off = tip - goal
    lateral = float(np.linalg.norm(off - np.dot(off, axis) * axis))
    return depth, lateral
