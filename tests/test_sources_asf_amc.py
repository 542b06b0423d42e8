"""ASF/AMC files: parsing, the skeleton's own forward kinematics, retargeting and bad files."""

import gzip

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pose2clip.sources.asf_amc import INCH, asf_forward_kinematics, load_amc, parse_amc, parse_asf
from pose2clip.formats.errors import PoseDataError
from pose2clip.skeleton import forward_kinematics, joint_index
from pose2clip.sources.joint_maps import load_joint_map
from pose2clip.sources.registry import load

# A CMU-named skeleton (inches x 0.45), y-up, facing +z, its left at +x, arms straight out.
# The right humerus has a turned local frame (axis 90 0 0: its y axis is the world's z), so
# raising the right arm (a -90 degree turn about the world z) is "ry -90" in the AMC.
BONES = [  # name, parent, direction, length (inches), axis, dof
    ("lhipjoint", "root", (1, -1, 0), 4.0, (0, 0, 0), ""),
    ("lfemur", "lhipjoint", (0, -1, 0), 17.0, (0, 0, 20), "rx ry rz"),
    ("ltibia", "lfemur", (0, -1, 0), 17.0, (0, 0, 20), "rx"),
    ("lfoot", "ltibia", (0, -0.3, 1), 5.0, (-90, 0, 20), "rx rz"),
    ("ltoes", "lfoot", (0, 0, 1), 2.0, (-90, 0, 20), "rx"),
    ("rhipjoint", "root", (-1, -1, 0), 4.0, (0, 0, 0), ""),
    ("rfemur", "rhipjoint", (0, -1, 0), 17.0, (0, 0, -20), "rx ry rz"),
    ("rtibia", "rfemur", (0, -1, 0), 17.0, (0, 0, -20), "rx"),
    ("rfoot", "rtibia", (0, -0.3, 1), 5.0, (-90, 0, -20), "rx rz"),
    ("rtoes", "rfoot", (0, 0, 1), 2.0, (-90, 0, -20), "rx"),
    ("lowerback", "root", (0, 1, 0), 4.5, (0, 0, 0), "rx ry rz"),
    ("upperback", "lowerback", (0, 1, 0), 4.5, (0, 0, 0), "rx ry rz"),
    ("thorax", "upperback", (0, 1, 0), 4.5, (0, 0, 0), "rx ry rz"),
    ("lowerneck", "thorax", (0, 1, 0), 4.0, (0, 0, 0), "rx ry rz"),
    ("upperneck", "lowerneck", (0, 1, 0), 4.0, (0, 0, 0), "rx ry rz"),
    ("head", "upperneck", (0, 1, 0), 4.0, (0, 0, 0), "rx ry rz"),
    ("lclavicle", "thorax", (1, 0.3, 0), 7.0, (0, 0, 0), "ry rz"),
    ("lhumerus", "lclavicle", (1, 0, 0), 11.0, (180, -30, -90), "rx ry rz"),
    ("lradius", "lhumerus", (1, 0, 0), 10.0, (180, -30, -90), "rx"),
    ("lwrist", "lradius", (1, 0, 0), 3.0, (0, 90, 90), "ry"),
    ("rclavicle", "thorax", (-1, 0.3, 0), 7.0, (0, 0, 0), "ry rz"),
    ("rhumerus", "rclavicle", (-1, 0, 0), 11.0, (90, 0, 0), "rx ry rz"),
    ("rradius", "rhumerus", (-1, 0, 0), 10.0, (90, 0, 0), "rx"),
    ("rwrist", "rradius", (-1, 0, 0), 3.0, (0, -90, -90), "ry"),
]
LENGTH_UNIT = 0.45


def asf_text() -> str:
    lines = [":version 1.10", ":name TEST", ":units", "  mass 1.0", f"  length {LENGTH_UNIT}", "  angle deg",
             ":documentation", "  written by the tests", ":root", "   order TX TY TZ RX RY RZ", "   axis XYZ",
             "   position 0 0 0", "   orientation 0 0 0", ":bonedata"]
    for i, (name, _, direction, length, axis, dof) in enumerate(BONES, start=1):
        d = np.asarray(direction, float) / np.linalg.norm(direction)
        lines += ["  begin", f"     id {i}", f"     name {name}", f"     direction {d[0]:.6f} {d[1]:.6f} {d[2]:.6f}",
                  f"     length {length * LENGTH_UNIT:.5f}", f"     axis {axis[0]} {axis[1]} {axis[2]} XYZ"]
        if dof:
            lines.append(f"    dof {dof}")
            lines.append("    limits " + "\n           ".join(["(-180.0 180.0)"] * len(dof.split())))
        lines.append("  end")
    lines += [":hierarchy", "  begin"]
    for parent in ["root"] + [b[0] for b in BONES]:
        children = [b[0] for b in BONES if b[1] == parent]
        if children:
            lines.append(f"    {parent} {' '.join(children)}")
    return "\n".join(lines + ["  end"]) + "\n"


def amc_text(frames: list[dict[str, tuple[float, ...]]]) -> str:
    lines = ["#!OML:ASF test.asf", ":FULLY-SPECIFIED", ":DEGREES"]
    for number, frame in enumerate(frames, start=1):
        lines.append(str(number))
        lines.append("root " + " ".join(f"{v:g}" for v in frame.get("root", (0, 36 * LENGTH_UNIT, 0, 0, 0, 0))))
        for name, _, _, _, _, dof in BONES:
            if dof:
                values = frame.get(name, (0,) * len(dof.split()))
                lines.append(f"{name} " + " ".join(f"{v:g}" for v in values))
    return "\n".join(lines) + "\n"


def raised_right_arm_frames():
    return [{}, {"root": (3, 16.2, 1, 0, 40, 0), "rhumerus": (0, -90, 0)}]


def write_take(folder, frames, asf_name="test.asf", amc_name="test.amc"):
    (folder / asf_name).write_text(asf_text())
    path = folder / amc_name
    path.write_text(amc_text(frames))
    return path


def test_raised_right_arm_ends_above_the_head(tmp_path):
    [seq] = load_amc(write_take(tmp_path, raised_right_arm_frames()))
    assert (seq.source, seq.sequence, seq.fps, seq.frame.tolist()) == ("cmu", "test", 120.0, [0, 1])
    pos, _ = forward_kinematics(seq.root_orient, seq.body_pose, seq.transl)
    wrist, head = pos[:, joint_index("right_wrist")], pos[:, joint_index("head")]
    assert wrist[0, 1] < head[0, 1]
    assert wrist[1, 1] > head[1, 1] + 0.1
    left = [joint_index(n) for n in ("left_collar", "left_shoulder", "left_elbow", "left_wrist")]
    assert np.allclose(seq.body_pose[0, [j - 1 for j in left]], seq.body_pose[1, [j - 1 for j in left]], atol=1e-5)
    relative = pos[:, left] - pos[:, :1]
    assert np.allclose(relative[0], relative[1], atol=1e-4)


def test_forward_kinematics_convention():
    skeleton = parse_asf(asf_text(), "t.asf")
    assert skeleton.metres_per_unit == pytest.approx(INCH / 0.45)
    motion = parse_amc(amc_text(raised_right_arm_frames()), skeleton, "t.amc")
    posed = asf_forward_kinematics(skeleton, motion)
    names = list(posed.names)
    # Root: rotations about the fixed world axes in 'order', position TX TY TZ in file units.
    assert np.allclose(posed.rotations[1, 0], Rotation.from_euler("y", 40, degrees=True).as_matrix())
    assert np.allclose(posed.positions[1, 0], np.array([3, 16.2, 1]) * skeleton.metres_per_unit)
    # rhumerus: L = C M C^-1 with C = Rx(90), M = Ry(-90), i.e. a -90 degree turn about world z
    # relative to its parent; the bone starts at its parent's end and runs R direction * length.
    relative = posed.rotations[1, names.index("rclavicle")].T @ posed.rotations[1, names.index("rhumerus")]
    assert np.allclose(relative, Rotation.from_euler("z", -90, degrees=True).as_matrix())
    bone = posed.positions[0, names.index("rradius")] - posed.positions[0, names.index("rhumerus")]
    assert np.allclose(bone, [-11 * INCH, 0, 0])
    clavicle_end = posed.positions[0, names.index("rhumerus")] - posed.positions[0, names.index("thorax")]
    assert np.allclose(clavicle_end, 4.5 * INCH * np.array([0, 1, 0]) + 7 * INCH * np.array([-1, 0.3, 0]) / np.hypot(1, 0.3))
    assert np.allclose(posed.rest, posed.positions[0] - posed.positions[0, 0] + posed.rest[0])


def test_gzip_cmu_naming_and_skeleton_lookup(tmp_path):
    (tmp_path / "86.asf").write_text(asf_text())
    path = tmp_path / "86_01.amc.gz"
    path.write_bytes(gzip.compress(amc_text(raised_right_arm_frames()).encode()))
    (tmp_path / "other.asf").write_text(asf_text())  # CMU naming wins over "the only .asf"
    [seq] = load_amc(path, fps=60.0)
    assert (seq.sequence, seq.fps, len(seq)) == ("86_01", 60.0, 2)
    [second] = load_amc(path, step=2)
    assert second.frame.tolist() == [0] and np.allclose(second.body_pose, seq.body_pose[:1])
    plain = write_take(tmp_path, raised_right_arm_frames(), "x.asf", "x.amc")
    assert np.allclose(seq.body_pose, load_amc(plain)[0].body_pose, atol=1e-5)


def test_loaded_through_the_source_registry(tmp_path):
    path = write_take(tmp_path, raised_right_arm_frames())
    [seq] = load("asf_amc", path, skeleton=tmp_path / "test.asf")
    assert np.allclose(seq.body_pose, load_amc(path)[0].body_pose)


def test_skeleton_not_found(tmp_path):
    path = tmp_path / "07_02.amc"
    path.write_text(amc_text([{}]))
    with pytest.raises(PoseDataError) as info:
        load_amc(path)
    assert info.value.path == str(path) and info.value.field == "skeleton"


def drop_lines(text: str, start: str, count: int = 1) -> str:
    lines = text.splitlines()
    i = next(k for k, line in enumerate(lines) if line.strip().startswith(start))
    return "\n".join(lines[:i] + lines[i + count :]) + "\n"


BAD_ASF = {
    "no hierarchy": (lambda t: t[: t.index(":hierarchy")], ":hierarchy"),
    "no root": (lambda t: t.replace(":root", ":rooot"), ":root"),
    "no direction": (lambda t: drop_lines(t, "direction 0.000000 -1.000000"), ":bonedata.lfemur.direction"),
    "bad angle unit": (lambda t: t.replace("angle deg", "angle grad"), ":units.angle"),
    "bad axis order": (lambda t: t.replace("axis 0 0 20 XYZ", "axis 0 0 20 XXZ", 1), ":bonedata.lfemur.axis"),
    "translation dof": (lambda t: t.replace("dof rx ry rz", "dof tx ry rz", 1), ":bonedata.lfemur.dof"),
    "unclosed bone": (lambda t: t[: t.index(":hierarchy")].rstrip().removesuffix("end") + "\n:hierarchy\n", ":bonedata.rwrist"),
    "unknown parent": (lambda t: t.replace("    lowerneck upperneck", "    lowernek upperneck"), ":hierarchy"),
}


@pytest.mark.parametrize("case", sorted(BAD_ASF))
def test_bad_skeletons_name_the_file_and_field(tmp_path, case):
    damage, field = BAD_ASF[case]
    write_take(tmp_path, [{}])
    (tmp_path / "test.asf").write_text(damage(asf_text()))
    with pytest.raises(PoseDataError) as info:
        load_amc(tmp_path / "test.amc")
    assert info.value.path == str(tmp_path / "test.asf")
    assert info.value.field == field


BAD_AMC = {
    "truncated": (lambda t: t.rsplit("\n", 6)[0] + "\n", "frame 2"),
    "wrong value count": (lambda t: t.replace("rhumerus 0 -90 0", "rhumerus 0 -90"), "frame 2.rhumerus"),
    "NaN": (lambda t: t.replace("root 3 16.2 1", "root nan 16.2 1"), "frame 2.root"),
    "not a number": (lambda t: t.replace("root 3 16.2 1", "root x 16.2 1"), "frame 2.root"),
    "unknown bone": (lambda t: t.replace("rhumerus 0 -90 0", "rhumerrus 0 -90 0"), "frame 2.rhumerrus"),
    "empty": (lambda t: t[: t.index("\n1\n")] + "\n", "frames"),
    "frames out of order": (lambda t: t.replace("\n2\n", "\n1\n"), "frame numbers"),
    "values before a frame": (lambda t: t.replace(":DEGREES\n1\n", ":DEGREES\n"), "frames"),
}


@pytest.mark.parametrize("case", sorted(BAD_AMC))
def test_bad_motions_name_the_file_and_field(tmp_path, case):
    damage, field = BAD_AMC[case]
    path = write_take(tmp_path, [{}])
    path.write_text(damage(amc_text(raised_right_arm_frames())))
    with pytest.raises(PoseDataError) as info:
        load_amc(path)
    assert info.value.path == str(path)
    assert info.value.field == field


def test_map_errors_name_the_joint(tmp_path):
    path = write_take(tmp_path, [{}])
    (tmp_path / "test.asf").write_text(asf_text().replace("ltoes", "ltoe"))
    path.write_text(amc_text([{}]).replace("ltoes", "ltoe"))
    with pytest.raises(PoseDataError, match="ltoes") as info:
        load_amc(path, joint_map="cmu_asf")
    assert info.value.field == "joint 'ltoes'"
    # Given no map, the skeleton is recognised from its shape (CMU's bones but one).
    [seq] = load_amc(path)
    report = seq.import_report
    assert report["joint_map_from"].startswith("recognised") and report["joints"]["left_foot"] == "ltoe"
    assert report["joints"] == dict(load_joint_map("cmu_asf").joints, left_foot="ltoe")
    bad_map = tmp_path / "bad.toml"
    bad_map.write_text('format = "asf"\n[joints]\npelvis = "root"\nleft_hand = "lhand"\n')
    with pytest.raises(PoseDataError) as info:
        load_amc(path, joint_map=bad_map)
    assert (info.value.path, info.value.field) == (str(bad_map), "joints.left_hand")
    with pytest.raises(PoseDataError, match="no_such_map"):
        load_amc(path, joint_map="no_such_map")
