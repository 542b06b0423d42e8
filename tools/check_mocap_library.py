"""Check a folder of real mocap files against their own forward kinematics: imported right, or refused?

Usage: ``python tools/check_mocap_library.py FOLDER [--frames 120] [--json out.json]``

Per file (``*.bvh``, ``*.bvh.gz``, ``*.amc`` with its ``.asf``) it imports the file the way a user
would, with no map (``load_bvh`` / ``load_amc``), and prints: what the rig was recognised as and
how, the outcome (``right``, ``refused`` with the reason, or ``WRONG``: imported with a bone error
above ``RIGHT_MEAN_DEG`` / ``RIGHT_MAX_DEG``), the mean and worst bone-direction error in degrees,
the up axis and the unit the import found.

The reference is the file's own forward kinematics, computed here apart from the project's
readers and retargeting (small BVH and ASF/AMC parsers of its own, scipy's ``Rotation`` for the
angles). The SMPL result's joints come from SMPL's FK of the stored parameters. Per SMPL bone whose
two ends are mapped, the angle between SMPL's bone and the source's segment between the mapped
joints is taken per frame, after turning the source's world to y-up (its up axis found here: the
axis nearest the mean pelvis-to-head direction) and fitting per frame the turn about the vertical
that canonicalisation removed. The pelvis-to-hip and spine3-to-collar bones are replaced by the
hip and shoulder lines (where a rig puts those joints is its own geometry); the pelvis-to-spine1
bone keeps the two skeletons' rest-geometry difference (CMU's: about 25 degrees) and is reported
apart from the mean.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from pose2clip.formats.errors import PoseDataError
from pose2clip.skeleton import SMPL_JOINT_NAMES, SMPL_PARENTS, forward_kinematics
from pose2clip.sources.joint_maps import load_joint_map

RIGHT_MEAN_DEG = 5.0  # mean over the bones (pelvis-to-spine1 apart) and frames
RIGHT_MAX_DEG = 15.0  # the worst bone's mean over frames
SIDE_LINES = {"hip line": ("right_hip", "left_hip"), "shoulder line": ("right_shoulder", "left_shoulder")}
REST_GEOMETRY_BONES = {"pelvis->spine1"}  # reported, not in the mean


# ---- the file's own forward kinematics, apart from the project ------------------------------------

def _decode(raw: bytes) -> str:
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        return raw.decode("utf-16")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("cp1252", errors="replace")


def bvh_fk(path: Path) -> tuple[list[str], np.ndarray, float]:
    """Joint names, world positions (T, J, 3) in file units and axes, and the frame time of a BVH file."""
    raw = path.read_bytes()
    if raw[:2] == b"\x1f\x8b":
        import gzip

        raw = gzip.decompress(raw)
    text = _decode(raw).replace("\r\n", "\n").replace("\r", "\n")
    head, motion = re.split(r"^\s*MOTION\s*$", text, maxsplit=1, flags=re.MULTILINE | re.IGNORECASE)
    names, parents, offsets, channels, stack = [], [], [], [], []
    lines = [line.strip() for line in head.splitlines() if line.strip()]
    for line in lines:
        word = line.split()[0].upper()
        if word in ("ROOT", "JOINT"):
            names.append(line.split(None, 1)[1].split("{")[0].strip())
            parents.append(stack[-1] if stack else -1)
            channels.append([])
            offsets.append(None)
        elif word == "END":
            names.append(names[stack[-1]] + "_end")
            parents.append(stack[-1])
            channels.append([])
            offsets.append(None)
        elif word.startswith("{"):
            stack.append(len(names) - 1)
        elif word.startswith("}"):
            stack.pop()
        elif word == "OFFSET":
            offsets[-1] = np.array([float(v) for v in line.split()[1:4]])
        elif word == "CHANNELS":
            channels[-1] = line.split()[2:]
    body = [line for line in motion.splitlines() if line.strip()]
    frame_time = float(body[1].split(":")[1])
    values = np.array([[float(v) for v in line.split()] for line in body[2:]])
    t, n = len(values), len(names)
    pos, rot = np.zeros((t, n, 3)), np.zeros((t, n, 3, 3))
    column = 0
    for j in range(n):
        chans = channels[j]
        vals = values[:, column:column + len(chans)]
        column += len(chans)
        offset = np.tile(offsets[j], (t, 1))
        order, angles = "", []
        for k, c in enumerate(chans):
            axis, kind = c[0].upper(), c[1:].lower()
            if kind == "position":
                k_axis = "XYZ".index(axis)
                if parents[j] >= 0 and np.abs(vals[:, k]).max() < 1e-3 < np.linalg.norm(offsets[j]):
                    offset[:, k_axis] += vals[:, k]  # zeros below the root (MakeHuman): changes to the OFFSET
                else:
                    offset[:, k_axis] = vals[:, k]
            else:
                order += axis
                angles.append(vals[:, k])
        local = Rotation.from_euler(order, np.stack(angles, 1), degrees=True).as_matrix() if order \
            else np.tile(np.eye(3), (t, 1, 1))
        p = parents[j]
        if p < 0:
            pos[:, j], rot[:, j] = offset, local
        else:
            pos[:, j] = pos[:, p] + np.einsum("tij,tj->ti", rot[:, p], offset)
            rot[:, j] = rot[:, p] @ local
    return names, pos, frame_time


def asf_fk(path: Path) -> tuple[list[str], np.ndarray]:
    """Joint names (a bone's joint is its start) and world positions (T, J, 3) of an AMC motion with its ASF.

    The ASF convention (as CMU's own viewer and AMCParser read it): a bone's frame ``C`` is its
    ``axis`` (fixed-axis Euler angles in degrees), its motion ``M`` its dof angles about fixed axes
    x, y, z; it turns by ``C M C^-1`` relative to its parent and ends ``direction * length`` (turned)
    past its start. The skeleton is ``SS.asf`` or ``SS_TT.asf`` beside ``SS_TT.amc``, else the only ASF.
    """
    stem = path.name.split(".")[0]
    candidates = [path.with_name(stem + ".asf"), path.with_name(stem.split("_")[0] + ".asf")]
    asf = next((c for c in candidates if c.exists()), None) or next(path.parent.glob("*.asf"))
    words = [line.split("#")[0].replace("(", " ").replace(")", " ").replace(",", " ").split()
             for line in _decode(asf.read_bytes()).splitlines()]
    bones, parents, section, bone = {}, {}, None, None
    for w in words:
        if not w:
            continue
        if w[0].startswith(":"):
            section = w[0]
            continue
        if section == ":root" and w[0] == "order":
            root_order = [c.lower() for c in w[1:]]
        elif section == ":bonedata":
            if w[0] == "begin":
                bone = {"dof": []}
            elif w[0] == "end":
                bones[bone["name"]] = bone
            elif w[0] == "name":
                bone["name"] = w[1]
            elif w[0] == "direction":
                bone["direction"] = np.array([float(v) for v in w[1:4]])
            elif w[0] == "length":
                bone["length"] = float(w[1])
            elif w[0] == "axis":
                bone["C"] = Rotation.from_euler(w[4].lower(), [float(v) for v in w[1:4]], degrees=True)
            elif w[0] == "dof":
                bone["dof"] = [c.lower() for c in w[1:]]
        elif section == ":hierarchy" and w[0] not in ("begin", "end"):
            for child in w[1:]:
                parents[child] = w[0]
    frames, current = [], None
    for line in _decode(path.read_bytes()).splitlines():
        w = line.split()
        if not w or w[0].startswith((":", "#")):
            continue
        if len(w) == 1 and w[0].isdigit():
            current = {}
            frames.append(current)
        elif current is not None:
            current[w[0]] = [float(v) for v in w[1:]]
    order = ["root"]
    while len(order) < len(bones) + 1:
        order += [b for b in bones if b not in order and parents.get(b) in order]
    t = len(frames)
    pos, end, rot = {}, {}, {}
    values = {n: np.array([f.get(n, [0.0] * (6 if n == "root" else len(bones[n]["dof"]))) for f in frames])
              for n in order}
    root = dict(zip(root_order, values["root"].T))
    rot["root"] = Rotation.from_euler("xyz", np.stack([root.get(a, np.zeros(t)) for a in ("rx", "ry", "rz")], 1),
                                      degrees=True)
    pos["root"] = end["root"] = np.stack([root.get(a, np.zeros(t)) for a in ("tx", "ty", "tz")], 1)
    for n in order[1:]:
        b = bones[n]
        angles = np.zeros((t, 3))
        for k, d in enumerate(b["dof"]):
            if d in ("rx", "ry", "rz"):
                angles[:, "xyz".index(d[1])] = values[n][:, k]
        local = b["C"] * Rotation.from_euler("xyz", angles, degrees=True) * b["C"].inv()
        rot[n] = rot[parents[n]] * local
        pos[n] = end[parents[n]]
        end[n] = pos[n] + rot[n].apply(b["direction"] * b["length"])
    return order, np.stack([pos[n] for n in order], 1)
# ---- comparison ------------------------------------------------------------------------------------

def _to_y_up(up: np.ndarray) -> np.ndarray:
    """The axis-aligned rotation taking the world axis nearest ``up`` to +y (a proper rotation)."""
    k = int(np.argmax(np.abs(up)))
    sign = np.sign(up[k])
    target = np.zeros(3)
    target[k] = sign
    if k == 1:
        return np.eye(3) if sign > 0 else np.diag([1.0, -1.0, -1.0])
    rotation, _ = Rotation.align_vectors([[0.0, 1.0, 0.0]], [target])
    return np.round(rotation.as_matrix())


def _lookup(names: list[str], joint: str) -> int:
    short = {re.split(r"[:|]", n)[-1]: i for i, n in enumerate(names)}
    return names.index(joint) if joint in names else short[joint]


def compare(seq, names: list[str], positions: np.ndarray, joints: dict[str, str]) -> dict:
    """Bone-direction errors (degrees) of an imported sequence against the source's own joints."""
    index = {SMPL_JOINT_NAMES.index(smpl): _lookup(names, joint) for smpl, joint in joints.items()}
    source = positions[np.asarray(seq.frame)]
    top = next(SMPL_JOINT_NAMES.index(n) for n in ("head", "neck", "spine3", "spine2")
               if SMPL_JOINT_NAMES.index(n) in index)
    up_vectors = source[:, index[top]] - source[:, index[0]]
    up = (up_vectors / np.linalg.norm(up_vectors, axis=-1, keepdims=True)).mean(0)
    m = _to_y_up(up)
    source = source @ m.T
    smpl, _ = forward_kinematics(seq.root_orient, seq.body_pose, seq.transl)
    bones = {}
    for c in range(1, 22):
        p = SMPL_PARENTS[c]
        if SMPL_JOINT_NAMES[p] == "pelvis" and "hip" in SMPL_JOINT_NAMES[c]:
            continue
        if SMPL_JOINT_NAMES[p] == "spine3" and "collar" in SMPL_JOINT_NAMES[c]:
            continue
        if c in index and p in index:
            bones[f"{SMPL_JOINT_NAMES[p]}->{SMPL_JOINT_NAMES[c]}"] = (p, c)
    for line, (a, b) in SIDE_LINES.items():
        a, b = SMPL_JOINT_NAMES.index(a), SMPL_JOINT_NAMES.index(b)
        if a in index and b in index:
            bones[line] = (a, b)
    keys = list(bones)
    a = np.stack([smpl[:, c] - smpl[:, p] for p, c in bones.values()], 1)
    b = np.stack([source[:, index[c]] - source[:, index[p]] for p, c in bones.values()], 1)
    keep = np.linalg.norm(b, axis=-1).min(0) > 1e-6 * np.linalg.norm(b, axis=-1).max()
    a, b, keys = a[:, keep], b[:, keep], [k for k, ok in zip(keys, keep) if ok]
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    num = np.sum(a[..., 0] * b[..., 2] - a[..., 2] * b[..., 0], axis=1)  # the yaw that best lays b onto a
    den = np.sum(a[..., 0] * b[..., 0] + a[..., 2] * b[..., 2], axis=1)
    yaw = Rotation.from_euler("y", np.arctan2(num, den)[:, None]).as_matrix()
    turned = np.einsum("tij,tbj->tbi", yaw, b)
    angle = np.degrees(np.arccos(np.clip(np.sum(a * turned, -1), -1, 1))).mean(0)
    per_bone = dict(zip(keys, angle.round(2).tolist()))
    counted = {k: v for k, v in per_bone.items() if k not in REST_GEOMETRY_BONES}
    worst = max(counted, key=counted.get)
    axis = "xyz"[int(np.argmax(np.abs(up)))]
    return {"mean_deg": round(float(np.mean(list(counted.values()))), 2), "worst_bone": worst,
            "worst_deg": counted[worst], "pelvis_spine1_deg": per_bone.get("pelvis->spine1"),
            "bones": len(counted), "up_here": ("-" if up[int(np.argmax(np.abs(up)))] < 0 else "") + axis,
            "per_bone": per_bone}


def check_file(path: Path, frames: int) -> dict:
    """Import one file with no map and measure it against its own forward kinematics."""
    from pose2clip.sources.asf_amc import load_amc
    from pose2clip.sources.bvh import load_bvh

    is_amc = path.name.lower().endswith((".amc", ".amc.gz"))
    names, positions = asf_fk(path) if is_amc else bvh_fk(path)[:2]
    step = max(1, len(positions) // frames)
    row: dict = {"file": path.name, "frames": len(positions), "joints": len(names)}
    load = load_amc if is_amc else load_bvh
    try:
        [seq] = load(path, step=step)
    except PoseDataError as error:
        row |= {"outcome": "refused", "reason": f"{error.field}: {error}"}
        if error.field != "plausibility":
            return row
        [seq] = load(path, step=step, keep_implausible=True)  # what the gate refused: measured all the same
    report = seq.import_report
    joints = report.get("joints") or load_joint_map(report["joint_map"]).joints
    measured = compare(seq, names, positions, joints)
    right = measured["mean_deg"] <= RIGHT_MEAN_DEG and measured["worst_deg"] <= RIGHT_MAX_DEG
    if row.get("outcome") == "refused":  # the gate's refusal: was the pose wrong (a right refusal) or right?
        row["measured_if_kept"] = "right" if right else "wrong"
    return {"outcome": "right" if right else "WRONG"} | row | {
        "map": report["joint_map"],
        "map_from": report["joint_map_from"].split(" (")[0], "sides_from": report.get("sides_from"),
        "names": {k: v for k, v in report.get("names", {}).items() if k != "disagree"} | (
            {"disagree": report["names"]["disagree"]} if report.get("names", {}).get("disagree") else {}),
        "up": report["up"], "up_from": report["up_from"], "unit": report["unit"],
        "rest_from_geometry": report.get("rest_from_geometry", []),
        "gate_mean_deg": report["plausibility"].get("mean_bone_error_deg"), "joint_map": joints,
    } | measured


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--frames", type=int, default=120, help="about this many frames per file are checked")
    parser.add_argument("--json", type=Path, help="write every row (per-bone errors, maps) here")
    args = parser.parse_args(argv)
    files = sorted(p for p in args.folder.rglob("*")
                   if p.name.lower().endswith((".bvh", ".bvh.gz", ".amc", ".amc.gz")))
    rows = []
    for path in files:
        try:
            row = check_file(path, args.frames)
        except Exception as error:  # a crash is a finding too: print it and go on
            row = {"file": path.name, "outcome": "CRASH", "reason": f"{type(error).__name__}: {error}"}
        rows.append(row)
        if row["outcome"] in ("refused", "CRASH"):
            print(f"{row['file']}: {row['outcome']}: {row['reason'][:300]}")
        if "mean_deg" in row:
            kept = f" [refused; kept it measures {row['measured_if_kept']}]" if row["outcome"] == "refused" else ""
            print(f"{row['file']}: {row['outcome']}{kept}  mean {row['mean_deg']:.1f} deg, worst {row['worst_bone']} "
                  f"{row['worst_deg']:.1f} (pelvis->spine1 {row['pelvis_spine1_deg']}), {row['bones']} bones; "
                  f"map {row['map']} ({row['map_from']}, sides from {row['sides_from']}), names {row['names']}; "
                  f"up {row['up']} ({row['up_from']}; here {row['up_here']}), unit {row['unit']}")
        sys.stdout.flush()
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    counts = {k: sum(r["outcome"] == k for r in rows) for k in ("right", "refused", "WRONG", "CRASH")}
    print(f"{len(rows)} files: {counts}")
    return 1 if counts["WRONG"] or counts["CRASH"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
