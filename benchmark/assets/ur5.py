"""The UR5 + Inspire RH56 hand of the UR5 tasks: the arm from its published DH parameters, the hand
ManiSkill ships mounted on the flange, written as one URDF into ``assets/ur5_inspire/``.

Arm (Universal Robots' published UR5 kinematics, standard DH, metres and radians)::

    joint     d          a          alpha
    1      0.089159   0          pi/2
    2      0         -0.425      0
    3      0         -0.39225    0
    4      0.10915    0          pi/2
    5      0.09465    0         -pi/2
    6      0.0823     0          0

URDF joint ``k`` (``shoulder_pan``, ``shoulder_lift``, ``elbow``, ``wrist_1``, ``wrist_2``,
``wrist_3``) sits at ``Tx(a[k-1]) Rx(alpha[k-1]) Tz(d[k])`` in its parent link and turns about its
own ``z`` — the same product as the DH chain, since ``Rz`` and ``Tz`` commute — so the ``flange``
link is DH frame 6 exactly (``tests/test_tasks_ur5.py`` checks this at several configurations).
Joint limits ±2π (±360°, UR's datasheet), speed 3.15 rad/s; masses are those of the official
``ur_description`` (4.0, 3.7, 8.393, 2.275, 1.219, 1.219, 0.1879 kg).

Collision geometry (no ``<material>`` and no primitive visuals, so no Vulkan is needed; the
agent adds the cylinders as visuals when the scene can render):
cylinders for the joint housings (Ø 120 mm on the shoulder and elbow, Ø 90 mm on the wrists, the
sizes of the real robot's size-3 and size-1 joints) and the two tubes (Ø 90 mm upper arm, Ø 76 mm
forearm) placed where the real links are — the upper arm 135.85 mm along the shoulder axis, the
forearm 16.05 mm (the offsets DH folds into ``d4``).

Hand: ``RH56DFX-2LR`` right hand from ManiSkill (``inspire_hand_right.urdf``, its meshes as visual
and collision), bolted to the flange with its wrist joints made fixed (the lab's RH56 has no
wrist). Its meshes are CC BY-NC-SA and stay in the installed ManiSkill: the URDF names them as
``package://inspire_hand/...``, resolved by :func:`resolved_urdf` at load time. A ``tcp`` link sits
in front of the palm where the held object is grasped (:data:`TCP_IN_HAND`).

Regenerate with ``python -m benchmark.assets.ur5`` (``--check`` compares with the committed file).
"""

from __future__ import annotations

import hashlib
import os
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from benchmark.assets.files import assets_root

__all__ = [
    "ARM_JOINTS",
    "DH",
    "HAND_ACTIVE_JOINTS",
    "ROBOT_DIR",
    "TCP_IN_HAND",
    "dh_forward_kinematics",
    "resolved_urdf",
    "urdf_path",
    "urdf_text",
]

ROBOT_DIR = "ur5_inspire"
URDF_NAME = "ur5_inspire_right.urdf"
PACKAGE = "package://inspire_hand/"

# (d, a, alpha) per joint: Universal Robots' published UR5 parameters.
DH: tuple[tuple[float, float, float], ...] = (
    (0.089159, 0.0, np.pi / 2),
    (0.0, -0.425, 0.0),
    (0.0, -0.39225, 0.0),
    (0.10915, 0.0, np.pi / 2),
    (0.09465, 0.0, -np.pi / 2),
    (0.0823, 0.0, 0.0),
)
ARM_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
              "wrist_2_joint", "wrist_3_joint")
_LINKS = ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
          "wrist_3_link")
_MASSES = (3.7, 8.393, 2.275, 1.219, 1.219, 0.1879)
_EFFORT = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)

# The hand's six actuated joints in the order of the real hand's registers (little, ring, middle,
# index, thumb bend, thumb rotation) — the order of the observation's ``hand (6)``.
HAND_ACTIVE_JOINTS = (
    "right_hand_pinky_MCP_joint", "right_hand_ring_MCP_joint", "right_hand_middle_MCP_joint",
    "right_hand_index_MCP_joint", "right_hand_thumb_CMC_pitch_joint",
    "right_hand_thumb_CMC_yaw_joint")
# The TCP in the hand's wrist-base frame (= the flange frame): 40 mm in front of the palm
# (palm normal +y), 190 mm out along the fingers (+z), between the thumb and the fingers.
TCP_IN_HAND = (0.0, 0.04, 0.19)


def dh_forward_kinematics(q) -> np.ndarray:
    """4×4 pose of DH frame 6 (the flange) in the base for joint angles ``q`` (6,), standard DH."""
    T = np.eye(4)
    for (d, a, alpha), theta in zip(DH, np.asarray(q, dtype=np.float64)):
        ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
        T = T @ np.array([[ct, -st * ca, st * sa, a * ct],
                          [st, ct * ca, -ct * sa, a * st],
                          [0.0, sa, ca, d],
                          [0.0, 0.0, 0.0, 1.0]])
    return T


def _f(x: float) -> str:
    return f"{x:.12g}" if abs(x) > 1e-12 else "0"


def _vec(v) -> str:
    return " ".join(_f(float(x)) for x in v)


# Per link: (cylinders as (centre xyz, axis "x"|"y"|"z", radius, length)), centre of mass.
_ROT = {"x": (0.0, np.pi / 2, 0.0), "y": (np.pi / 2, 0.0, 0.0), "z": (0.0, 0.0, 0.0)}
_S, _F = 0.13585, 0.13585 - 0.1197  # upper-arm and forearm offsets along the joint axes
_GEOMETRY: dict[str, list[tuple[tuple[float, float, float], str, float, float]]] = {
    "base_link": [((0.0, 0.0, 0.035), "z", 0.075, 0.07)],
    "shoulder_link": [((0.0, 0.0, 0.0), "z", 0.06, 0.13)],
    "upper_arm_link": [((0.0, 0.0, _S), "z", 0.06, 0.13), ((-0.2125, 0.0, _S), "x", 0.045, 0.31),
                       ((-0.425, 0.0, _S - 0.065), "z", 0.055, 0.13)],
    "forearm_link": [((-0.196, 0.0, _F), "x", 0.038, 0.30),
                     ((-0.39225, 0.0, (_F + 0.10915) / 2 + 0.02), "z", 0.045, 0.13)],
    "wrist_1_link": [((0.0, 0.0, 0.0), "z", 0.045, 0.09)],
    "wrist_2_link": [((0.0, 0.0, 0.0), "z", 0.045, 0.09)],
    "wrist_3_link": [((0.0, 0.0, -0.025), "z", 0.04, 0.05)],
}


def _link(name: str, mass: float) -> list[str]:
    cyl = _GEOMETRY.get(name, [])
    com = np.mean([c for c, *_ in cyl], axis=0) if cyl else np.zeros(3)
    # inertia of a 10 cm solid sphere of the link's mass: only shapes the passive joints' response
    i = 0.4 * mass * 0.05**2
    out = [f'  <link name="{name}">',
           "    <inertial>",
           f'      <origin xyz="{_vec(com)}" rpy="0 0 0"/>',
           f'      <mass value="{_f(mass)}"/>',
           f'      <inertia ixx="{_f(i)}" ixy="0" ixz="0" iyy="{_f(i)}" iyz="0" izz="{_f(i)}"/>',
           "    </inertial>"]
    for centre, axis, radius, length in cyl:
        # collision only: SAPIEN gives a primitive visual a default render material, which needs
        # a Vulkan device; HoldingUR5 adds the same cylinders as visuals when the scene renders
        out += ["    <collision>",
                f'      <origin xyz="{_vec(centre)}" rpy="{_vec(_ROT[axis])}"/>',
                f'      <geometry><cylinder radius="{_f(radius)}" length="{_f(length)}"/>'
                "</geometry>",
                "    </collision>"]
    out.append("  </link>")
    return out


def _arm() -> list[str]:
    lines = _link("base_link", 4.0)
    parent = "base_link"
    prev_a, prev_alpha = 0.0, 0.0
    for k, ((d, a, alpha), joint, link) in enumerate(zip(DH, ARM_JOINTS, _LINKS)):
        lines += _link(link, _MASSES[k])
        # Tx(a') Rx(alpha') Tz(d) = translation (a', 0, 0) + Rx(alpha') (0, 0, d), then Rx(alpha')
        xyz = _rotx(prev_alpha) @ np.array([0.0, 0.0, d]) + np.array([prev_a, 0.0, 0.0])
        lines += [f'  <joint name="{joint}" type="revolute">',
                  f'    <origin xyz="{_vec(xyz)}" rpy="{_vec((prev_alpha, 0, 0))}"/>',
                  f'    <parent link="{parent}"/>', f'    <child link="{link}"/>',
                  '    <axis xyz="0 0 1"/>',
                  f'    <limit lower="{_f(-2 * np.pi)}" upper="{_f(2 * np.pi)}" '
                  f'effort="{_f(_EFFORT[k])}" velocity="3.15"/>',
                  '    <dynamics damping="0" friction="0"/>',
                  "  </joint>"]
        parent, prev_a, prev_alpha = link, a, alpha
    lines += ['  <link name="flange"/>',
              '  <joint name="flange_joint" type="fixed">',
              f'    <origin xyz="{_vec((prev_a, 0, 0))}" rpy="{_vec((prev_alpha, 0, 0))}"/>',
              f'    <parent link="{parent}"/>', '    <child link="flange"/>', "  </joint>"]
    return lines


def _rotx(alpha: float) -> np.ndarray:
    c, s = np.cos(alpha), np.sin(alpha)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def hand_source() -> Path:
    """ManiSkill's RH56DFX-2LR right-hand URDF (in the installed package)."""
    import importlib.util

    spec = importlib.util.find_spec("mani_skill")
    if spec is None or spec.origin is None:
        raise RuntimeError("mani_skill is not installed: the Inspire hand comes from its assets")
    return (Path(spec.origin).parent / "assets" / "robots" / "inspire_hand" / "RH56DFX-2LR"
            / "urdf" / "inspire_hand_right.urdf")


def _hand() -> list[str]:
    root = ET.parse(hand_source()).getroot()
    lines = []
    for element in root:
        if element.tag == "joint" and element.get("name") in (
                "right_hand_wrist_pitch_joint", "right_hand_wrist_yaw_joint"):
            element.set("type", "fixed")
            for tag in ("axis", "limit"):
                for child in element.findall(tag):
                    element.remove(child)
        for mesh in element.iter("mesh"):
            name = mesh.get("filename").replace("../", "")
            mesh.set("filename", PACKAGE + "RH56DFX-2LR/" + name)
        for material in element.findall(".//material"):
            element.remove(material)
        ET.indent(element, space="  ", level=1)
        lines.append("  " + ET.tostring(element, encoding="unicode").rstrip())
    lines += ['  <joint name="hand_mount" type="fixed">',
              '    <origin xyz="0 0 0" rpy="0 0 0"/>',
              '    <parent link="flange"/>', '    <child link="right_hand_wrist_base_link"/>',
              "  </joint>",
              '  <link name="tcp"/>',
              '  <joint name="tcp_joint" type="fixed">',
              f'    <origin xyz="{_vec(TCP_IN_HAND)}" rpy="0 0 0"/>',
              '    <parent link="right_hand_wrist_base_link"/>', '    <child link="tcp"/>',
              "  </joint>"]
    return lines


def urdf_text() -> str:
    """The URDF, as generated (deterministic)."""
    lines = ['<?xml version="1.0"?>',
             "<!-- UR5 (published DH kinematics) + Inspire RH56DFX-2LR right hand; generated by "
             "`python -m benchmark.assets.ur5`. Units metres, kg, radians. Hand meshes: "
             "package://inspire_hand/ = mani_skill/assets/robots/inspire_hand/ (CC BY-NC-SA). -->",
             '<robot name="ur5_inspire_right">']
    lines += _arm() + _hand()
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def urdf_path(root: Path | None = None) -> Path:
    return (Path(root) if root is not None else assets_root()) / ROBOT_DIR / URDF_NAME


def resolved_urdf(root: Path | None = None) -> Path:
    """The committed URDF with ``package://inspire_hand/`` pointing at the installed ManiSkill's
    hand folder, written once into a cache folder (SAPIEN resolves mesh paths from the file)."""
    source = urdf_path(root)
    text = source.read_text(encoding="utf-8")
    hand_dir = hand_source().parents[2]
    text = text.replace(PACKAGE, str(hand_dir) + "/")
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "autoserl"
    cache.mkdir(parents=True, exist_ok=True)
    out = cache / f"ur5_inspire_right_{digest}.urdf"
    if not out.is_file():
        tmp = out.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(out)
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    path = urdf_path()
    text = urdf_text()
    if "--check" in argv:
        ok = path.is_file() and path.read_text(encoding="utf-8") == text
        print(f"{path}: {'up to date' if ok else 'STALE (run python -m benchmark.assets.ur5)'}")
        return 0 if ok else 1
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8", newline="\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
