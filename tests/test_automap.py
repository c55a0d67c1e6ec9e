"""BVH files in other conventions: names, units and axes found from the file itself."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ams.assets import cmu_bvh
from ams.errors import ClipError
from ams.motion.validate import check_clip
from ams.retarget import bvh as bvh_io
from ams.retarget.automap import Skeleton, map_by_geometry, map_by_names, parse_name
from ams.retarget.pipeline import retarget_motion
from ams.retarget.sources import read_bvh

from .conftest import run_ams

FRAMES = 96  # 0.8 s of CMU at 120 fps: enough motion, little IK


def write_bvh(path, data: bvh_io.Bvh, names=None, scale=1.0, axes=None, keep=None):
    """``data`` as a BVH file, optionally renamed, rescaled, re-axed (new = axes · old) or
    with only the joints in ``keep``; the motion it describes is the same."""
    names = names or data.joint_names
    axes = np.eye(3) if axes is None else axes
    keep = list(range(len(data.joint_names))) if keep is None else keep
    children = {j: [c for c in keep if data.parents[c] == j] for j in keep}
    columns, start = [], 0
    for chans in data.channels:
        columns.append(list(range(start, start + len(chans))))
        start += len(chans)
    lines = ["HIERARCHY"]
    order = []

    def emit(j, depth):
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if data.parents[j] < 0 else 'JOINT'} {names[j]}")
        lines.append(pad + "{")
        offset = axes @ data.offsets[j] * scale
        lines.append(f"{pad}  OFFSET {offset[0]:.9f} {offset[1]:.9f} {offset[2]:.9f}")
        lines.append(f"{pad}  CHANNELS {len(data.channels[j])} {' '.join(data.channels[j])}")
        order.append(j)
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            lines.append(f"{pad}  End Site")
            lines.append(pad + "  {")
            lines.append(f"{pad}    OFFSET 0 0 0")
            lines.append(pad + "  }")
        lines.append(pad + "}")

    emit(0, 0)
    frames = min(FRAMES, data.frames)
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {data.frame_time:.9f}"]
    for t in range(frames):
        row = []
        for j in order:
            chans, values = data.channels[j], data.motion[t, columns[j]]
            pos = np.array([values[k] for k, c in enumerate(chans) if c.endswith("position")])
            rot_order = "".join(c[0] for c in chans if c.endswith("rotation"))
            angles = [values[k] for k, c in enumerate(chans) if c.endswith("rotation")]
            local = Rotation.from_euler(rot_order, angles, degrees=True).as_matrix()
            new_angles = iter(Rotation.from_matrix(axes @ local @ axes.T).as_euler(
                rot_order, degrees=True))
            new_pos = iter(axes @ pos * scale) if len(pos) == 3 else iter(())
            row += [next(new_pos) if c.endswith("position") else next(new_angles)
                    for c in chans]
        lines.append(" ".join(f"{v:.9f}" for v in row))
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def cmu():
    return bvh_io.parse_bvh(cmu_bvh("01_01"))


def test_joint_names_of_the_common_conventions_parse_to_side_and_part():
    cases = {"LeftUpLeg": ("left", "upleg"), "mixamorig:RightForeArm": ("right", "forearm"),
             "UpperLeg_L": ("left", "upperleg"), "thigh.R": ("right", "thigh"),
             "l_knee": ("left", "knee"), "Bip01 R Calf": ("right", "calf"),
             "LHipJoint": ("left", "hip"), "Head": (None, "head")}
    for name, (side, stem) in cases.items():
        parsed = parse_name(name)
        assert (parsed.side, parsed.stem) == (side, stem), name
    assert parse_name("LeftForeArmTwist").helper


def test_names_and_geometry_alone_find_the_same_cmu_keypoints(cmu):
    names = map_by_names(Skeleton(cmu.joint_names, cmu.parents,
                                  bvh_io.rest_positions(cmu, 1.0)))
    anonymous = [f"j{i}" for i in range(len(cmu.joint_names))]
    geometry = map_by_geometry(Skeleton(anonymous, cmu.parents,
                                        bvh_io.rest_positions(cmu, 1.0)))
    assert names["left_knee"] == "LeftLeg" and names["right_shoulder"] == "RightArm"
    assert {k: cmu.joint_names[int(v[1:])] for k, v in geometry.items()} == names


@pytest.mark.slow
def test_boxing_toes_retargets_to_valid_clips(g1_23):
    path = cmu_bvh("Boxing_Toes")
    human = read_bvh(path)
    assert human.conventions["mapping"] == "names"
    assert human.conventions["unit"].startswith("cm") and human.conventions["up"].startswith("y")
    assert human.conventions["joints"]["left_shoulder"] == "LeftShoulder"
    result = retarget_motion(human, g1_23)
    assert result.clips and result.report.kept > 0.5 * result.report.frames
    for clip in result.clips:
        assert not check_clip(clip), check_clip(clip)


@pytest.mark.slow
def test_mixamo_names_centimetres_and_z_up_give_the_same_g1_clip(cmu, g1_23, tmp_path):
    original = write_bvh(tmp_path / "cmu.bvh", cmu)
    renamed = [f"mixamorig:{n}" for n in cmu.joint_names]
    rewritten = write_bvh(tmp_path / "mixamo.bvh", cmu, names=renamed,
                          scale=bvh_io.UNITS["cmu"] / bvh_io.UNITS["cm"],
                          axes=bvh_io.UP_ROTATIONS["y"])
    a, b = read_bvh(original), read_bvh(rewritten)
    assert a.conventions["mapping"] == "built-in" and b.conventions["mapping"] == "names"
    assert b.conventions["unit"].startswith("cm") and b.conventions["up"].startswith("z")
    np.testing.assert_allclose(b.keypoints(), a.keypoints(), atol=1e-6)
    qpos_a = retarget_motion(a, g1_23).qpos  # every frame, before the feasibility filter
    qpos_b = retarget_motion(b, g1_23).qpos
    assert np.abs(qpos_a[:, :3] - qpos_b[:, :3]).max() < 1e-3  # root within 1 mm
    assert np.abs(qpos_a[:, 7:] - qpos_b[:, 7:]).max() < 1e-3  # joints within 1 mrad


def test_a_bvh_without_its_right_leg_is_one_line_naming_what_is_missing(cmu, tmp_path):
    leg = {"RHipJoint", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase"}
    keep = [j for j, n in enumerate(cmu.joint_names) if n not in leg]
    path = write_bvh(tmp_path / "one_leg.bvh", cmu, keep=keep)
    with pytest.raises(ClipError, match="right_hip, right_knee, right_ankle, right_toe"):
        read_bvh(path)
    result = run_ams("retarget", path, "--out", tmp_path / "lib")
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1 and "one_leg.bvh" in lines[0]
    assert "LeftUpLeg" in lines[0]  # the joint names it saw


def test_a_partial_skeleton_map_overrides_the_automatic_one(cmu, tmp_path):
    path = write_bvh(tmp_path / "x.bvh", cmu, names=[f"ns:{n}" for n in cmu.joint_names])
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps({"joints": {"head": "ns:Neck1"}}))
    from ams.retarget.skeletons import load_map

    human = read_bvh(path, skeleton=load_map(mapping, partial=True))
    assert human.conventions["joints"]["head"] == "ns:Neck1"
    assert human.conventions["joints"]["left_knee"] == "ns:LeftLeg"
    assert "skeleton map" in human.conventions["mapping"]


@pytest.mark.slow
def test_a_folder_of_mixed_bvh_files_gives_one_report(cmu, tmp_path):
    folder = tmp_path / "mixed"
    folder.mkdir()
    write_bvh(folder / "cmu_names.bvh", cmu)
    write_bvh(folder / "mixamo_cm_zup.bvh", cmu, names=[f"mixamorig:{n}" for n in
                                                       cmu.joint_names],
              scale=bvh_io.UNITS["cmu"] / bvh_io.UNITS["cm"], axes=bvh_io.UP_ROTATIONS["y"])
    leg = {"RHipJoint", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase"}
    write_bvh(folder / "one_leg.bvh", cmu,
              keep=[j for j, n in enumerate(cmu.joint_names) if n not in leg])
    result = run_ams("retarget", folder, "--out", tmp_path / "lib")
    assert result.returncode == 0, result.stderr  # not everything failed
    rows = {r["name"]: r for r in json.loads(
        (tmp_path / "lib" / "retarget_report.json").read_text())["clips"]}
    assert rows["one_leg"]["status"] == "error" and "right_hip" in rows["one_leg"]["reason"]
    assert rows["cmu_names"]["conventions"]["mapping"] == "built-in"
    mixamo = rows["mixamo_cm_zup"]["conventions"]
    assert mixamo["mapping"] == "names" and mixamo["up"].startswith("z")
    assert mixamo["unit"].startswith("cm")
    assert rows["mixamo_cm_zup"]["frames_in"] == rows["cmu_names"]["frames_in"]
