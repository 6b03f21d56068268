"""The task assets: committed files match their manifests, rebuilds are byte-identical, and the
convex parts let the fully inserted object in (and block it when it is off to the side)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from autoserl.pose import compose, quat_from_rotvec
from benchmark.assets import (
    ASSET_NAMES,
    SPECS,
    AssetError,
    build_asset,
    check_assets,
    inserted_pose,
    insertion_state,
    load_asset,
    load_task_assets,
    measure,
)
from benchmark.assets.files import assets_root
from benchmark.cli import main as cli_main

TASKS = ["plug_insertion", "usb_insertion"]
MM3 = 1e-9  # m³
NO_OVERLAP = 1e-3 * MM3  # what "no overlap" means: under 0.001 mm³ in total


def _shifted(pose: np.ndarray, offset) -> np.ndarray:
    """``pose`` moved by ``offset`` (metres, in the fixture frame)."""
    out = np.array(pose, dtype=np.float64)
    out[:3] += offset
    return out


def _overlap(task: str, offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    held, fixture = load_task_assets(task)
    pose = _shifted(fixture.geometry.inserted_pose, offset)
    return measure.overlap_volumes(fixture.part_vertices, held.part_vertices, pose)


# --- files and manifests ------------------------------------------------------------------------


def test_committed_assets_match_their_manifests():
    problems = check_assets()
    assert problems == [], "\n".join(map(str, problems))


@pytest.mark.parametrize("name", ASSET_NAMES)
def test_rebuild_from_scratch_gives_identical_hashes(name, tmp_path):
    committed = json.loads((assets_root() / name / "manifest.json").read_text())
    result = build_asset(name, tmp_path)
    rebuilt = result.manifest
    assert rebuilt["files"] == committed["files"]
    for key in ("params", "decomposition", "geometry", "parts", "mass_properties"):
        assert rebuilt[key] == committed[key], key
    assert check_assets([name], tmp_path) == []


def test_fixtures_are_coacd_parts_and_held_objects_exact_boxes():
    for name, spec in SPECS.items():
        asset = load_asset(name)
        method = asset.manifest["decomposition"]["method"]
        if asset.role == "fixture":
            assert method == "coacd" and asset.manifest["decomposition"]["seed"] == spec.coacd.seed
            assert len(asset.parts) > 4  # a plate with openings is not one box
        else:
            assert method == "exact_boxes"
            assert all(len(p.vertices) == 8 for p in asset.parts)


def test_urdfs_have_no_material_and_name_existing_meshes():
    for name in ASSET_NAMES:
        asset = load_asset(name)
        root = ET.parse(asset.urdf).getroot()
        assert root.find(".//material") is None
        meshes = [m.get("filename") for m in root.iter("mesh")]
        collisions = [c.find("geometry/mesh").get("filename") for c in root.iter("collision")]
        assert collisions == [p.path.name for p in asset.parts]
        assert all((asset.directory / m).is_file() for m in meshes)
        assert (root.find(".//inertial") is not None) == (asset.role == "held")


_SAPIEN_LOAD = """
import sapien
from benchmark.assets import ASSET_NAMES, load_asset
scene = sapien.Scene([sapien.physx.PhysxCpuSystem()])
for name in ASSET_NAMES:
    asset = load_asset(name)
    builder = scene.create_urdf_loader().parse(str(asset.urdf))[1][0]
    builder.visual_records = []  # ManiSkill's builders drop visuals when the scene cannot render
    if asset.role == "fixture":
        builder.set_physx_body_type("static")
    entity = builder.build(name=name)
    body = entity.find_component_by_type(sapien.physx.PhysxRigidBaseComponent)
    assert len(body.collision_shapes) == len(asset.parts), name
print("ok")
"""


def test_urdfs_load_in_sapien_without_vulkan():
    env = dict(os.environ, VK_ICD_FILENAMES="/nonexistent")
    out = subprocess.run(
        [sys.executable, "-c", _SAPIEN_LOAD],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        cwd=Path(__file__).resolve().parents[1],
    )
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr[-2000:]


# --- the convex parts let the object in --------------------------------------------------------


@pytest.mark.parametrize("task", TASKS)
def test_fully_inserted_object_overlaps_no_convex_part(task):
    overlap = _overlap(task)
    assert overlap.sum() < NO_OVERLAP, f"overlaps parts {np.flatnonzero(overlap > 0)}"


@pytest.mark.parametrize("task", TASKS)
def test_the_whole_insertion_path_is_free(task):
    held, fixture = load_task_assets(task)
    full = fixture.geometry.full_depth
    axis = fixture.geometry.insert_axis
    for depth in np.linspace(-0.002, full, 7):
        assert _overlap(task, -(full - depth) * axis).sum() < NO_OVERLAP, depth


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("direction", [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0)])
def test_clearance_survives_the_decomposition(task, direction):
    """Off-centre by the clearance less 0.1 mm, the inserted object still touches no part."""
    _, fixture = load_task_assets(task)
    offset = (fixture.geometry.clearance - 0.0001) * np.asarray(direction, dtype=np.float64)
    assert _overlap(task, offset).sum() < NO_OVERLAP


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("direction", [(1, 0, 0), (0, 1, 0)])
def test_object_two_mm_off_to_the_side_overlaps(task, direction):
    held, _ = load_task_assets(task)
    overlap = _overlap(task, 0.002 * np.asarray(direction, dtype=np.float64))
    insert_volume = sum(float(np.prod(i.size)) for i in held.geometry.inserts)
    assert overlap.sum() > 0.05 * insert_volume


@pytest.mark.parametrize("task", TASKS)
def test_nothing_passes_beyond_full_insertion(task):
    """One millimetre deeper than fully inserted, the body runs into the entry face."""
    _, fixture = load_task_assets(task)
    assert _overlap(task, 0.001 * fixture.geometry.insert_axis).sum() > 10 * MM3


@pytest.mark.parametrize("name", ["socket", "usb_port"])
def test_convex_parts_cover_the_material(name):
    asset = load_asset(name)
    covered, excess = measure.coverage(asset.source_trimesh(), asset.part_vertices)
    assert covered > 0.999
    _, depth = measure.cavity_intrusion(asset.part_vertices, asset.manifest["geometry"]["holes"])
    assert depth < 0.25 * asset.geometry.clearance


# --- insertion geometry helpers ----------------------------------------------------------------


@pytest.mark.parametrize("task", TASKS)
def test_insertion_state_in_a_rotated_fixture_frame(task):
    held, fixture = load_task_assets(task)
    fixture_pose = np.r_[0.5, -0.1, 0.02, quat_from_rotvec(np.array([0.1, -0.2, 1.0]))]
    goal = inserted_pose(fixture, fixture_pose)
    depth, lateral = insertion_state(fixture, fixture_pose, held, goal)
    assert depth == pytest.approx(fixture.geometry.full_depth, abs=1e-9)
    assert lateral == pytest.approx(0.0, abs=1e-9)
    # 5 mm back out along the axis and 1 mm sideways, both in the fixture frame
    moved = compose(fixture_pose, np.r_[0.001, 0.0, 0.005, 0, 0, 0, 1])
    depth, lateral = insertion_state(fixture, fixture_pose, held, moved)
    assert depth == pytest.approx(fixture.geometry.full_depth - 0.005, abs=1e-9)
    assert lateral == pytest.approx(0.001, abs=1e-9)


def test_held_geometry_matches_the_parts():
    for name in ("plug", "usb_plug"):
        held = load_asset(name)
        g = held.geometry
        lowest = min(p.vertices[:, 2].min() for p in held.parts)
        assert lowest == pytest.approx(g.tip_offset[2], abs=1e-9)
        assert g.tip_offset[2] == pytest.approx(-g.insert_length)
        assert held.mass > 0


# --- stale or missing files are reported clearly -----------------------------------------------


@pytest.fixture
def socket_copy(tmp_path):
    shutil.copytree(assets_root() / "socket", tmp_path / "socket")
    return tmp_path


def test_edited_part_is_reported_with_its_file_and_the_fix(socket_copy):
    part = socket_copy / "socket" / "part_003.obj"
    part.write_text(part.read_text() + "v 0 0 0\n")
    problems = check_assets(["socket"], socket_copy)
    assert len(problems) == 1
    message = str(problems[0])
    assert str(part) in message and "sha256" in message
    assert "autoserl-bench assets build socket" in message
    with pytest.raises(AssetError, match="part_003.obj"):
        load_asset("socket", root=socket_copy)


def test_missing_part_and_missing_asset_are_reported(socket_copy):
    (socket_copy / "socket" / "part_000.obj").unlink()
    messages = [str(p) for p in check_assets(["socket", "plug"], socket_copy)]
    assert any("part_000.obj" in m and "missing" in m for m in messages)
    assert any("plug" in m and "never built" in m for m in messages)


def test_changed_parameters_make_an_asset_stale(socket_copy):
    manifest_path = socket_copy / "socket" / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["decomposition"]["threshold"] = 0.05
    manifest_path.write_text(json.dumps(manifest))
    [problem] = check_assets(["socket"], socket_copy)
    assert "CoACD parameters" in str(problem) and "manifest.json" in str(problem)


def test_cli_check_and_build(socket_copy, capsys):
    part = socket_copy / "socket" / "part_001.obj"
    part.write_text("")
    assert cli_main(["assets", "check", "socket", "--root", str(socket_copy)]) == 1
    assert "part_001.obj" in capsys.readouterr().err
    # build fills in what is missing (the held objects are quick) and skips what is current
    assert cli_main(["assets", "build", "plug", "usb_plug", "--root", str(socket_copy)]) == 0
    assert cli_main(["assets", "check", "plug", "usb_plug", "--root", str(socket_copy)]) == 0
    assert cli_main(["assets", "build", "plug", "--root", str(socket_copy)]) == 0
    assert "up to date" in capsys.readouterr().out
    assert cli_main(["assets", "check", "nonsense"]) == 2


def test_coacd_default_threshold_fills_the_slots_and_the_build_refuses_it(monkeypatch, tmp_path):
    """CoACD's default threshold (0.05) closes the socket's slots: the build must say so."""
    import dataclasses

    from benchmark.assets import AssetBuildError
    from benchmark.assets.specs import CoacdParams

    coarse = dataclasses.replace(SPECS["socket"], coacd=CoacdParams(threshold=0.05))
    monkeypatch.setitem(SPECS, "socket", coarse)
    with pytest.raises(AssetBuildError, match="Lower the CoACD threshold"):
        build_asset("socket", tmp_path)
    assert not (tmp_path / "socket").exists()
