"""Parametric meshes of the UR5 tasks' objects (hanging and drawer opening), made with trimesh.

Units are metres. Frames (each asset's own; the task places it):

* **hook** (fixture): origin where the bar leaves the wall plate, on the bar's top face; ``-x``
  points from the wall toward the robot, along the bar; ``+z`` up. The wall plate fills
  ``0 <= x <= wall_thickness``; the bar (square ``bar_width``) runs along ``-bar_length <= x <= 0``
  under ``z = 0``; at its free end it curves up (a quarter circle) into the **tip**, which rises
  ``tip_height`` above the bar's top. The hook's curved region, the J between the tip and the
  wall, holds a hung object: its **seat** is the bar's top from where the curve begins
  (``seat_x[0]``) to the wall; the tip keeps a seated object from sliding off.
* **Held objects** (``tape``, ``spoon``, ``hanger``, ``hook_tool``): origin at the grasp point
  (the TCP), axes as in the world at the nominal grasp: the object is a flat body in the ``y–z``
  plane, thin along ``x`` (the hole's / curve's axis, which the hook's bar threads). The
  **aperture** (the hole, or the hanger curve's inside) is the box ``aperture_center`` ±
  ``aperture_size / 2`` (y, z); its **top rim** at ``aperture_center[2] + aperture_size[1] / 2``
  is what rests on the seat.
* **cabinet** (fixture): origin at the centre of its open top face, ``+z`` up; the drawer slides
  out along ``+z``. **drawer** (moving part): origin at the centre of its front plate's outer face
  (flush with the cabinet's top when closed); the **handle** is a bar along ``x`` on two posts.

Held objects are unions of boxes (their exact convex parts); fixtures are decomposed by CoACD.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from benchmark.assets.shapes import Shape, _box, _union

__all__ = [
    "CabinetParams",
    "DrawerParams",
    "HangerParams",
    "HookParams",
    "HookToolParams",
    "PlateParams",
    "cabinet_shape",
    "drawer_shape",
    "hanger_shape",
    "hook_shape",
    "hook_tool_shape",
    "plate_shape",
]


def _rod(p0, p1, width: float, depth: float) -> trimesh.Trimesh:
    """A box from ``p0`` to ``p1`` (points in the y–z plane at x = 0) of cross-section
    ``depth`` (x) × ``width`` (in-plane)."""
    p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
    d = p1 - p0
    length = float(np.linalg.norm(d))
    mesh = trimesh.creation.box(extents=[depth, width, length])
    angle = float(np.arctan2(-d[0], d[1]))  # rotate +z onto d about +x
    mesh.apply_transform(trimesh.transformations.rotation_matrix(angle, [1.0, 0.0, 0.0]))
    mesh.apply_translation([0.0, *(0.5 * (p0 + p1))])
    return mesh


# --- the hook -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class HookParams:
    """A wall hook: a plate, a square bar along -x and an upturned curved tip."""

    bar_width: float = 0.008
    bar_length: float = 0.06
    tip_radius: float = 0.010  # centreline radius of the curve from the bar into the tip
    tip_height: float = 0.012  # tip top above the bar's top face
    wall_size: tuple[float, float, float] = (0.010, 0.08, 0.09)  # x, y, z
    wall_top: float = 0.025  # wall plate's top above the bar's top face
    curve_segments: int = 6
    density: float = 2700.0


def hook_shape(p: HookParams) -> Shape:
    w, L, R = p.bar_width, p.bar_length, p.tip_radius
    wx, wy, wz = p.wall_size
    parts = [_box((wx, wy, wz), (wx / 2, 0.0, p.wall_top - wz / 2))]
    # straight bar from the wall to where the curve starts
    straight = L - R - w / 2
    parts.append(_box((straight + 0.001, w, w), (-(straight - 0.001) / 2, 0.0, -w / 2)))
    # quarter circle in the x-z plane, centre (x_c, z_c): from the bar's end turning upward
    x_c, z_c = -(L - w / 2) + R, -w / 2 + R
    angles = np.linspace(-np.pi / 2, -np.pi, p.curve_segments + 1)
    pts = [(x_c + R * np.cos(a), z_c + R * np.sin(a)) for a in angles]
    for (x0, z0), (x1, z1) in zip(pts[:-1], pts[1:]):
        seg = float(np.hypot(x1 - x0, z1 - z0)) + 0.6 * w * np.tan(np.pi / 4 / p.curve_segments)
        box = trimesh.creation.box(extents=[seg + 0.0015, w, w])
        tilt = float(np.arctan2(z1 - z0, x1 - x0))
        box.apply_transform(trimesh.transformations.rotation_matrix(-tilt, [0.0, 1.0, 0.0]))
        box.apply_translation([(x0 + x1) / 2, 0.0, (z0 + z1) / 2])
        parts.append(box)
    x_tip = x_c - R
    top = p.tip_height
    parts.append(_box((w, w, top - z_c), (x_tip, 0.0, (top + z_c) / 2)))
    mesh = _union(parts)
    seat = [x_c, 0.0]  # the flat top between the curve (a fillet of radius R - w/2) and the wall
    geometry = {
        "kind": "hook",
        "bar_width": w,
        "bar_top": 0.0,
        "tip_x": x_tip,  # tip centreline
        "tip_inner_x": x_tip + w / 2,
        "tip_front_x": x_tip - w / 2,
        "tip_top": top,
        "seat_x": seat,  # [from where the curve begins, to the wall]
        "wall_x": 0.0,
        # regions the objects need free (what the build checks CoACD leaves open): above the seat
        # and under the bar, where a threaded plate's material goes
        "free_boxes": [
            {"center": [(seat[0] + seat[1]) / 2, 0.0, 0.0105],
             "size": [seat[1] - seat[0] - 0.003, 0.03, 0.02]},
            {"center": [-L / 2, 0.0, -w - 0.016], "size": [L - 0.002, 0.03, 0.03]},
        ],
    }
    return Shape(mesh, None, geometry)


# --- the held objects -----------------------------------------------------------------------------


@dataclass(frozen=True)
class PlateParams:
    """A flat held object with a rectangular hole: the correction-tape dispenser or the spoon.

    ``size`` (x thickness, y width, z height) spans ``z`` from ``top - size[2]`` to ``top``; the
    hole (``hole_size``, y × z) has its top rim ``hole_top`` below the grasp point. ``head``: an
    optional wider block at the top (the spoon's bowl, the tape's wheel housing), (y, z).
    """

    size: tuple[float, float, float] = (0.016, 0.05, 0.13)
    top: float = 0.025
    hole_size: tuple[float, float] = (0.016, 0.030)
    hole_top: float = -0.070
    hole_y: float = 0.0
    head: tuple[float, float] | None = None
    density: float = 1100.0


def plate_shape(p: PlateParams) -> Shape:
    t, wy, h = p.size
    bottom = p.top - h
    hy, hz = p.hole_size
    h_top, h_bot = p.hole_top, p.hole_top - hz
    y0, y1 = p.hole_y - hy / 2, p.hole_y + hy / 2
    parts = [
        _box((t, wy, p.top - h_top), (0.0, 0.0, (p.top + h_top) / 2)),  # above the hole
        _box((t, wy, h_bot - bottom), (0.0, 0.0, (h_bot + bottom) / 2)),  # below it
        _box((t, y0 + wy / 2, hz), (0.0, (-wy / 2 + y0) / 2, (h_top + h_bot) / 2)),  # beside it
        _box((t, wy / 2 - y1, hz), (0.0, (y1 + wy / 2) / 2, (h_top + h_bot) / 2)),
    ]
    if p.head is not None:
        head_y, head_z = p.head
        parts.append(_box((t, head_y, head_z), (0.0, 0.0, p.top - head_z / 2)))
    geometry = {
        "kind": "apertured",
        "aperture_center": [0.0, p.hole_y, (h_top + h_bot) / 2],
        "aperture_size": [hy, hz],
        "aperture_axis": [1.0, 0.0, 0.0],
        "thickness": t,
        "extent": [[-t / 2, -wy / 2, bottom], [t / 2, wy / 2, p.top]],
    }
    return Shape(_union(parts), parts, geometry)


@dataclass(frozen=True)
class HangerParams:
    """A clothes hanger in the y–z plane: a curved hook (an open circle) on top of a shank, two
    sloping shoulders and a bottom bar; held at the right shoulder, ``grasp_y`` out."""

    rod: float = 0.005  # square rod section
    curve_radius: float = 0.0155  # centreline radius of the hook's curve
    curve_from: float = -90.0  # degrees, where the curve leaves the shank (bottom)
    curve_to: float = 200.0  # degrees, the curve's free end (past the top, on the far side)
    curve_segments: int = 12
    shank: float = 0.03
    shoulder: tuple[float, float] = (0.11, 0.06)  # y, drop
    grasp_y: float = 0.085
    density: float = 900.0


def hanger_shape(p: HangerParams) -> Shape:
    r, R = p.rod, p.curve_radius
    # the grasp point (origin) sits on the right shoulder, grasp_y out from the shank
    sy, drop = p.shoulder
    apex = np.array([0.0, 0.0])  # shank bottom = shoulders' apex, in (y, z) before the shift
    z_grasp = -drop * p.grasp_y / sy
    shift = np.array([-p.grasp_y, -z_grasp])  # moves the grasp point to the origin
    centre = apex + [0.0, p.shank + R] + shift
    parts = [_rod(apex + shift, apex + [0.0, p.shank] + shift, r, r)]
    angles = np.deg2rad(np.linspace(p.curve_from, p.curve_to, p.curve_segments + 1))
    pts = [centre + R * np.array([np.cos(a), np.sin(a)]) for a in angles]
    step = float(np.linalg.norm(pts[1] - pts[0]))
    for a0, a1 in zip(pts[:-1], pts[1:]):
        d = (a1 - a0) / np.linalg.norm(a1 - a0)
        ext = 0.5 * r * np.tan(np.pi / p.curve_segments) + 0.0005
        parts.append(_rod(a0 - d * ext, a1 + d * ext, r, r))
    for side in (1.0, -1.0):
        parts.append(_rod(apex + shift, apex + [side * sy, -drop] + shift, r, r))
    parts.append(_rod(apex + [-sy, -drop] + shift, apex + [sy, -drop] + shift, r, r))
    mesh = _union(parts)
    # The aperture from the faceted curve itself: the first surface hit from the circle's centre
    # up, down and sideways (the chords sit inside the nominal R - rod/2 circle).
    reach = {d: _ray_distance(mesh, centre, d) for d in ("up", "down", "left", "right")}
    half_y = min(reach["left"], reach["right"])
    lo, hi = float(centre[1]) - reach["down"], float(centre[1]) + reach["up"]
    geometry = {
        "kind": "apertured",
        "aperture_center": [0.0, float(centre[0]), round(0.5 * (lo + hi), 7)],
        "aperture_size": [round(2 * half_y, 7), round(hi - lo, 7)],
        "aperture_axis": [1.0, 0.0, 0.0],
        "thickness": r,
        "curve_step": step,
        "extent": [[-r / 2, float(-sy + shift[0]) - r, float(-drop + shift[1]) - r],
                   [r / 2, float(sy + shift[0]) + r, float(centre[1] + R) + r]],
    }
    return Shape(mesh, parts, geometry)


def _ray_distance(mesh: trimesh.Trimesh, centre: np.ndarray, direction: str) -> float:
    """Distance (m) from ``centre`` (y, z at x = 0) to ``mesh`` along one in-plane direction."""
    d = {"up": (0.0, 0.0, 1.0), "down": (0.0, 0.0, -1.0), "left": (0.0, -1.0, 0.0),
         "right": (0.0, 1.0, 0.0)}[direction]
    hits, _, _ = mesh.ray.intersects_location([[0.0, *centre]], [d])
    if len(hits) == 0:
        return float("inf")
    return float(np.min(np.linalg.norm(hits - [0.0, *centre], axis=1)))


@dataclass(frozen=True)
class HookToolParams:
    """The hand-held hook of the drawer task: a vertical shaft, a foot along -y at its bottom and
    a small upturned lip at the foot's end (what catches the handle)."""

    shaft: tuple[float, float, float] = (0.012, 0.012, 0.14)  # x, y, z; from z = top down
    top: float = 0.02
    foot: tuple[float, float] = (0.035, 0.008)  # length along -y, height
    lip: float = 0.004  # lip height above the foot
    density: float = 2700.0


def hook_tool_shape(p: HookToolParams) -> Shape:
    sx, sy, sz = p.shaft
    bottom = p.top - sz
    fl, fh = p.foot
    parts = [
        _box((sx, sy, sz), (0.0, 0.0, p.top - sz / 2)),
        _box((sx, fl, fh), (0.0, -fl / 2 + sy / 2, bottom + fh / 2)),
        _box((sx, 0.006, fh + p.lip), (0.0, -fl + sy / 2 + 0.003, bottom + (fh + p.lip) / 2)),
    ]
    geometry = {
        "kind": "hook_tool",
        "foot_top": bottom + fh,
        "foot_bottom": bottom,
        "foot_end_y": -fl + sy / 2,
        "lip_inner_y": -fl + sy / 2 + 0.006,
        "lip_top": bottom + fh + p.lip,
        "shaft_half_y": sy / 2,
    }
    return Shape(_union(parts), parts, geometry)


# --- the cabinet and its drawer ----------------------------------------------------------------


@dataclass(frozen=True)
class CabinetParams:
    """An open-topped carcass the drawer slides up out of."""

    outer: tuple[float, float, float] = (0.22, 0.22, 0.14)
    wall: float = 0.012
    density: float = 600.0


def cabinet_shape(p: CabinetParams) -> Shape:
    ox, oy, oz = p.outer
    t = p.wall
    parts = [
        _box((ox, oy, t), (0.0, 0.0, -oz + t / 2)),
        _box((t, oy, oz), (ox / 2 - t / 2, 0.0, -oz / 2)),
        _box((t, oy, oz), (-ox / 2 + t / 2, 0.0, -oz / 2)),
        _box((ox, t, oz), (0.0, oy / 2 - t / 2, -oz / 2)),
        _box((ox, t, oz), (0.0, -oy / 2 + t / 2, -oz / 2)),
    ]
    inner = [ox - 2 * t, oy - 2 * t, oz - t]
    geometry = {
        "kind": "cabinet",
        "outer": list(p.outer),
        "inner": inner,
        "free_boxes": [{"center": [0.0, 0.0, -inner[2] / 2],
                        "size": [inner[0] - 0.006, inner[1] - 0.006, inner[2] - 0.004]}],
    }
    return Shape(_union(parts), None, geometry)


@dataclass(frozen=True)
class DrawerParams:
    """The drawer: a front plate with a bar handle on two posts, and the box body behind it. The
    bar's square section stands on an edge, so a hook caught under its side slides off."""

    front: tuple[float, float, float] = (0.19, 0.19, 0.012)
    body_depth: float = 0.10
    density: float = 150.0  # kg/m³: a light drawer, 0.5 kg
    handle_length: float = 0.10
    handle_bar: float = 0.010
    handle_gap: float = 0.022  # clear height under the bar
    post: float = 0.012


def drawer_shape(p: DrawerParams) -> Shape:
    fx, fy, fz = p.front
    b, g, L = p.handle_bar, p.handle_gap, p.handle_length
    h = b * np.sqrt(2.0)  # the bar stands on an edge (a square section turned 45°): a ridge below
    bar = trimesh.creation.box(extents=[L + 2 * p.post, b, b])
    bar.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 4, [1.0, 0.0, 0.0]))
    bar.apply_translation([0.0, 0.0, g + h / 2])
    parts = [
        _box((fx, fy, fz), (0.0, 0.0, -fz / 2)),
        _box((fx - 0.02, fy - 0.02, p.body_depth), (0.0, 0.0, -fz - p.body_depth / 2)),
        bar,
    ]
    for side in (1.0, -1.0):
        parts.append(_box((p.post, b, g + h / 2 + 0.001), (side * (L / 2 + p.post / 2), 0.0,
                                                           (g + h / 2 - 0.001) / 2)))
    geometry = {
        "kind": "drawer",
        "handle_bottom": g,  # the ridge
        "handle_top": g + h,
        "handle_half_y": h / 2,
        "handle_half_length": L / 2,
        "travel": p.body_depth - 0.01,
    }
    return Shape(_union(parts), parts, geometry)
