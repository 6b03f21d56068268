"""An engine-neutral description of a task's geometry: what the planner's collision world is
built from.

A simulated task exports one (``benchmark`` tasks), a lab writes one by hand for a real cell
(fixture poses measured on the bench, mesh paths of the parts), and any physics backend can build
the same static scene from it. Nothing here depends on a simulator.

Frames and units (metres, quaternions xyzw as everywhere in AutoSERL):

* every **fixture**'s ``pose`` is its frame in the **robot base frame**; its convex parts are
  given in that fixture frame;
* the **held object** and the **end effector** are rigidly attached to the TCP: their ``pose`` is
  their own frame expressed in the **TCP frame** (for the held object that is the grasp transform
  ``T_tcp←object``) and their parts are given in their own frame. With the identity pose the
  vertices are simply TCP-frame coordinates.

Each convex part is either an ``(V, 3)`` vertex array (its convex hull is the part) or a mesh file
(``.obj``, ``.stl``, ``.ply``…, read with trimesh). A mesh file holding several bodies gives one
part per body; a body that is not convex is refused, since its hull would fill the very holes the
task is about — decompose it first (CoACD, see ``assets/``).

The JSON form (``SceneDescription.to_json`` / ``from_json``)::

    {
      "format": "autoserl-scene", "version": 1,
      "fixtures": [
        {"name": "socket", "pose": [0.5, 0.0, 0.0, 0, 0, 0, 1],
         "mesh_files": ["socket/part_00.obj", "socket/part_01.obj"], "mesh_scale": 1.0}
      ],
      "held_object": {"name": "plug", "pose": [0, 0, 0.03, 0, 0, 0, 1],
                      "parts": [[[-0.005, -0.01, -0.01], [0.005, -0.01, -0.01], ...]]},
      "end_effector": {"name": "gripper", "mesh_files": ["gripper_collision.stl"],
                       "mesh_scale": 0.001},
      "metadata": {"task": "plug_insertion"}
    }

Relative mesh paths are relative to the JSON file's folder; ``mesh_scale`` multiplies mesh
coordinates (0.001 for CAD files in millimetres) and leaves ``parts`` untouched.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from autoserl.pose import compose

__all__ = [
    "ConvexBody", "SceneDescription", "SceneError", "FORMAT_NAME", "FORMAT_VERSION", "box_part",
]

FORMAT_NAME = "autoserl-scene"
FORMAT_VERSION = 1
_QUAT_TOL = 1e-3
_MIN_EXTENT = 1e-5  # m: a part thinner than this in any direction has no volume
_CONVEX_TOL = 0.02  # a watertight part whose hull is >2 % bigger is not convex
_BODY_KEYS = {"name", "pose", "parts", "mesh_files", "mesh_scale"}
_SCENE_KEYS = {"format", "version", "fixtures", "held_object", "end_effector", "metadata"}


def box_part(size: Sequence[float], center: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """The 8 corners ``(8, 3)`` of an axis-aligned box: full edge lengths ``size`` (m) around
    ``center`` — a convex part for fixtures and tools built from boxes."""
    half = 0.5 * np.asarray(size, dtype=np.float64).reshape(3)
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
    return signs * half + np.asarray(center, dtype=np.float64).reshape(3)


class SceneError(ValueError):
    """An invalid scene description; the message names the field and what is wrong."""


def _as_pose(value: Any, where: str) -> np.ndarray:
    try:
        pose = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise SceneError(f"{where}: a pose must be 7 numbers (xyz m + quaternion xyzw), got "
                         f"{value!r}") from None
    if pose.shape != (7,) or not np.all(np.isfinite(pose)):
        raise SceneError(f"{where}: a pose must be 7 finite numbers (xyz m + quaternion xyzw), "
                         f"got {value!r}")
    norm = float(np.linalg.norm(pose[3:]))
    if abs(norm - 1.0) > _QUAT_TOL:
        raise SceneError(f"{where}: the quaternion {pose[3:].tolist()} has norm {norm:.6g}, not 1 "
                         f"(tolerance {_QUAT_TOL}); quaternions are xyzw")
    pose[3:] /= norm
    return pose


def _as_part(value: Any, where: str) -> np.ndarray:
    try:
        verts = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise SceneError(f"{where}: a convex part must be an array of xyz vertices") from None
    if verts.ndim != 2 or verts.shape[1] != 3:
        raise SceneError(f"{where}: a convex part must be a (V, 3) vertex array, got shape "
                         f"{verts.shape}")
    if len(verts) < 4 or not np.all(np.isfinite(verts)):
        raise SceneError(f"{where}: a convex part needs at least 4 finite vertices, got "
                         f"{len(verts)}")
    centred = verts - verts.mean(axis=0)
    thinnest = np.linalg.svd(centred, compute_uv=False)[-1] / np.sqrt(len(verts))
    if thinnest < _MIN_EXTENT:
        raise SceneError(f"{where}: the convex part is flat (no volume); give a solid's vertices")
    return verts


def _load_mesh_parts(path: Path, scale: float, where: str) -> list[np.ndarray]:
    """The convex parts in one mesh file, scaled to metres."""
    import trimesh  # local: only scenes with mesh files need it

    if not path.is_file():
        raise SceneError(f"{where}: mesh file not found: {path}")
    try:
        loaded = trimesh.load(str(path), process=False)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise SceneError(f"{where}: cannot read mesh file {path}: {exc}") from None
    if isinstance(loaded, trimesh.Scene):
        meshes = [m for m in loaded.dump(concatenate=False) if isinstance(m, trimesh.Trimesh)]
    elif isinstance(loaded, trimesh.Trimesh):
        meshes = [loaded]
    else:
        meshes = []
    bodies: list[trimesh.Trimesh] = []
    for mesh in meshes:
        mesh = mesh.copy()
        mesh.merge_vertices()
        bodies.extend(mesh.split(only_watertight=False) if mesh.body_count > 1 else [mesh])
    if not bodies:
        raise SceneError(f"{where}: mesh file {path} holds no triangle mesh")
    parts = []
    for i, body in enumerate(bodies):
        label = f"{where} ({path.name}, body {i})"
        if body.is_watertight and body.volume > 0:
            hull_volume = body.convex_hull.volume
            if hull_volume > body.volume * (1.0 + _CONVEX_TOL):
                raise SceneError(
                    f"{label}: the body is not convex (its hull is "
                    f"{100 * (hull_volume / body.volume - 1):.0f}% bigger); decompose it into "
                    "convex parts (CoACD) and list each part")
        parts.append(_as_part(np.asarray(body.vertices) * scale, label))
    return parts


@dataclass(eq=False)
class ConvexBody:
    """A rigid body made of convex parts.

    Args:
        name: a label for messages and the collision world.
        pose: ``(7,)`` the body's frame in its parent frame — the robot base frame for fixtures,
            the TCP frame for the held object and the end effector (see the module docstring).
        parts: convex parts as ``(V, 3)`` vertex arrays (m) in the body frame; each part is the
            convex hull of its vertices.
        mesh_files: mesh files of further convex parts in the body frame (one part per body in a
            file); relative paths are relative to the current folder (``from_json`` makes them
            absolute, relative to the JSON file).
        mesh_scale: multiplies mesh-file coordinates into metres (``parts`` are not scaled).

    Raises:
        SceneError: on a bad pose, a non-unit quaternion, a malformed or flat part, a bad scale.
            Mesh files are only read by :meth:`convex_parts` (``from_json`` reads them on load).
    """

    name: str
    pose: np.ndarray = field(default_factory=lambda: np.array([0, 0, 0, 0, 0, 0, 1.0]))
    parts: Sequence[np.ndarray] = ()
    mesh_files: Sequence[str | os.PathLike] = ()
    mesh_scale: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise SceneError(f"a body needs a non-empty name, got {self.name!r}")
        where = f"body {self.name!r}"
        self.pose = _as_pose(self.pose, f"{where}.pose")
        if isinstance(self.parts, np.ndarray) and self.parts.ndim == 2:
            raise SceneError(f"{where}.parts must be a list of (V, 3) arrays, not one array")
        self.parts = tuple(_as_part(p, f"{where}.parts[{i}]") for i, p in enumerate(self.parts))
        if isinstance(self.mesh_files, (str, os.PathLike)):
            raise SceneError(f"{where}.mesh_files must be a list of paths, not one path")
        self.mesh_files = tuple(Path(f) for f in self.mesh_files)
        scale = self.mesh_scale
        if not (isinstance(scale, (int, float)) and np.isfinite(scale) and scale > 0):
            raise SceneError(f"{where}.mesh_scale must be a positive number, got {scale!r}")
        self.mesh_scale = float(scale)
        if not self.parts and not self.mesh_files:
            raise SceneError(f"{where} has no convex parts: give parts and/or mesh_files")
        self._cache: list[np.ndarray] | None = None

    def convex_parts(self) -> list[np.ndarray]:
        """Every convex part as a ``(V, 3)`` vertex array in the body frame, metres (mesh files
        read, split into bodies and scaled; cached)."""
        if self._cache is None:
            parts = list(self.parts)
            for i, path in enumerate(self.mesh_files):
                parts += _load_mesh_parts(path, self.mesh_scale,
                                          f"body {self.name!r}.mesh_files[{i}]")
            self._cache = parts
        return list(self._cache)

    def parts_in_parent(self) -> list[np.ndarray]:
        """The convex parts transformed by ``pose`` into the parent frame (base or TCP)."""
        out = []
        for verts in self.convex_parts():
            poses = np.zeros((len(verts), 7))
            poses[:, :3] = verts
            poses[:, 6] = 1.0
            out.append(compose(self.pose, poses)[:, :3])
        return out

    def to_dict(self, base_dir: Path | None = None) -> dict:
        files = []
        for path in self.mesh_files:
            path = Path(path)
            if base_dir is not None and path.is_absolute():
                try:
                    path = path.relative_to(base_dir)
                except ValueError:
                    pass
            files.append(path.as_posix())
        out: dict[str, Any] = {"name": self.name, "pose": self.pose.tolist()}
        if self.parts:
            out["parts"] = [np.asarray(p).tolist() for p in self.parts]
        if files:
            out["mesh_files"] = files
            out["mesh_scale"] = self.mesh_scale
        return out

    @classmethod
    def from_dict(cls, data: Any, where: str, base_dir: Path | None = None) -> "ConvexBody":
        if not isinstance(data, Mapping):
            raise SceneError(f"{where}: expected an object with name, pose, parts/mesh_files")
        unknown = set(data) - _BODY_KEYS
        if unknown:
            raise SceneError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: "
                             f"{sorted(_BODY_KEYS)}")
        if "name" not in data:
            raise SceneError(f"{where}: missing 'name'")
        files = data.get("mesh_files", [])
        if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
            raise SceneError(f"{where}.mesh_files must be a list of path strings")
        if base_dir is not None:
            files = [str(f if Path(f).is_absolute() else (base_dir / f).resolve()) for f in files]
        parts = data.get("parts", [])
        if not isinstance(parts, list):
            raise SceneError(f"{where}.parts must be a list of vertex lists")
        try:
            body = cls(name=data["name"], pose=data.get("pose", [0, 0, 0, 0, 0, 0, 1]),
                       parts=parts, mesh_files=files, mesh_scale=data.get("mesh_scale", 1.0))
            body.convex_parts()  # read the files now: a missing file fails at load time
        except SceneError as exc:
            raise SceneError(f"{where}: {exc}") from None
        return body


@dataclass(eq=False)
class SceneDescription:
    """The static geometry a planner needs: fixtures, held object, end effector.

    Args:
        fixtures: static bodies, each ``pose`` in the robot base frame (names must be unique).
        held_object: the object in the hand, ``pose`` = the grasp transform ``T_tcp←object``
            (its frame in the **TCP frame**); ``None`` when the hand is empty.
        end_effector: the gripper's or hand's collision geometry, ``pose`` in the **TCP frame**;
            ``None`` to check the held object alone.
        metadata: free-form JSON-serialisable information (task name, success region, source of
            the fixture poses, ...).

    At least one of ``held_object`` and ``end_effector`` must be given: the planner moves them.
    """

    fixtures: Sequence[ConvexBody]
    held_object: ConvexBody | None = None
    end_effector: ConvexBody | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.fixtures = tuple(self.fixtures)
        for i, body in enumerate(self.fixtures):
            if not isinstance(body, ConvexBody):
                raise SceneError(f"fixtures[{i}] must be a ConvexBody, got {type(body).__name__}")
        names = [f.name for f in self.fixtures]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise SceneError(f"fixture names must be unique; repeated: {dupes}")
        for label, body in (("held_object", self.held_object),
                            ("end_effector", self.end_effector)):
            if body is not None and not isinstance(body, ConvexBody):
                raise SceneError(f"{label} must be a ConvexBody or None")
        if self.held_object is None and self.end_effector is None:
            raise SceneError("a scene needs a held_object and/or an end_effector: the tool the "
                             "planner moves")
        try:
            json.dumps(self.metadata)
        except (TypeError, ValueError) as exc:
            raise SceneError(f"metadata must be JSON-serialisable: {exc}") from None

    def tool_parts(self) -> list[np.ndarray]:
        """Convex parts of the held object and the end effector, in the TCP frame (m)."""
        parts: list[np.ndarray] = []
        for body in (self.held_object, self.end_effector):
            if body is not None:
                parts += body.parts_in_parent()
        return parts

    # --- JSON ---------------------------------------------------------------------------------

    def to_dict(self, base_dir: Path | None = None) -> dict:
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "fixtures": [f.to_dict(base_dir) for f in self.fixtures],
            "held_object": None if self.held_object is None else self.held_object.to_dict(base_dir),
            "end_effector": (None if self.end_effector is None
                             else self.end_effector.to_dict(base_dir)),
            "metadata": self.metadata,
        }

    @classmethod
    def from_dict(cls, data: Any, base_dir: Path | None = None) -> "SceneDescription":
        """Build and validate from the JSON form; ``base_dir`` resolves relative mesh paths."""
        if not isinstance(data, Mapping):
            raise SceneError("a scene description must be a JSON object")
        if data.get("format") != FORMAT_NAME:
            raise SceneError(f"not an AutoSERL scene: 'format' is {data.get('format')!r}, "
                             f"expected {FORMAT_NAME!r}")
        if data.get("version") != FORMAT_VERSION:
            raise SceneError(f"scene format version {data.get('version')!r} is not supported "
                             f"(this AutoSERL reads version {FORMAT_VERSION})")
        unknown = set(data) - _SCENE_KEYS
        if unknown:
            raise SceneError(f"unknown key(s) {sorted(unknown)}; allowed: {sorted(_SCENE_KEYS)}")
        fixtures = data.get("fixtures", [])
        if not isinstance(fixtures, list):
            raise SceneError("'fixtures' must be a list")
        metadata = data.get("metadata") or {}
        if not isinstance(metadata, Mapping):
            raise SceneError("'metadata' must be an object")

        def body(key: str) -> ConvexBody | None:
            value = data.get(key)
            return None if value is None else ConvexBody.from_dict(value, key, base_dir)

        return cls(
            fixtures=[ConvexBody.from_dict(f, f"fixtures[{i}]", base_dir)
                      for i, f in enumerate(fixtures)],
            held_object=body("held_object"),
            end_effector=body("end_effector"),
            metadata=dict(metadata),
        )

    def to_json(self, path: str | os.PathLike) -> Path:
        """Write the scene; mesh paths under the file's folder are written relative to it."""
        path = Path(path)
        base = path.resolve().parent
        text = json.dumps(self.to_dict(base), indent=1)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(text + "\n")
        os.replace(tmp, path)
        return path

    @classmethod
    def from_json(cls, path: str | os.PathLike) -> "SceneDescription":
        """Read and validate a scene file; every mesh file is read here, so a missing or
        unreadable one fails now with its path in the message."""
        path = Path(path)
        if not path.is_file():
            raise SceneError(f"scene file not found: {path}")
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise SceneError(f"{path}: not valid JSON ({exc})") from None
        try:
            return cls.from_dict(data, base_dir=path.resolve().parent)
        except SceneError as exc:
            raise SceneError(f"{path}: {exc}") from None
