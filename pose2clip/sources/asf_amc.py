"""Acclaim ASF skeletons and AMC motions (the CMU mocap database's format), read into SMPL.

ASF (Acclaim Skeleton File v1.10): ``:units`` (``length`` multiplier, ``angle deg|rad``),
``:root`` (``order`` of the AMC root channels, ``axis`` order and ``position``/``orientation``
preset), ``:bonedata`` (``begin ... end`` blocks with ``id``, ``name``, ``direction`` (a unit
vector in the world at rest), ``length``, ``axis ax ay az ORDER`` (the bone's local frame),
``dof`` and ``limits``) and ``:hierarchy`` (``parent child child ...`` lines).
AMC: optional ``:FULLY-SPECIFIED`` and ``:DEGREES``/``:RADIANS``, then per frame its number on
a line of its own and one ``bone value value ...`` line per bone with degrees of freedom, the
values in the bone's ``dof`` order (the root's in its ``order``).

Forward kinematics follows the ASF convention: a bone with axis frame ``C`` and motion
rotation ``M`` (its dof angles applied one after the other about the axes of C, in dof order)
turns relative to its parent by ``L = C M C^-1``; its world rotation is ``R_parent L``; it
starts at its parent's end and ends ``R direction * length`` further on. The root turns by
``O M_root`` (O the preset orientation, M_root its rotation channels about the fixed world axes
in ``order``) and sits at ``position + (TX, TY, TZ)``. Lengths are inches times the
``length`` multiplier (CMU: 0.45), so one unit is ``0.0254 / multiplier`` metres. The world
is y-up.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from pose2clip.formats.canonical import PoseSequence
from pose2clip.formats.errors import PoseDataError
from pose2clip.sources.joint_maps import JointMap
from pose2clip.sources.mocap_text import read_mocap_text
from pose2clip.sources.orientation import orient
from pose2clip.sources.retarget import SkeletonMotion, resolve_joints, retarget_sequence
from pose2clip.sources.rig_recognition import select_joint_map

INCH = 0.0254  # metres
CMU_FPS = 120.0  # the CMU database's capture rate; AMC files carry no frame rate
ROTATION_DOFS = ("rx", "ry", "rz")
ROOT_CHANNELS = ("TX", "TY", "TZ", "RX", "RY", "RZ")


@dataclass(frozen=True)
class AsfBone:
    """One ``:bonedata`` block; angles in the skeleton's angle unit, lengths in its length unit."""

    id: int
    name: str
    direction: np.ndarray  # (3,) unit vector in the world at rest
    length: float
    axis: np.ndarray  # (3,) angles of the local frame
    axis_order: str  # e.g. "XYZ"
    dof: tuple[str, ...]
    limits: tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class AsfSkeleton:
    """A parsed ASF file. ``parents`` maps every bone to its parent bone or ``"root"``."""

    path: str
    name: str
    length_unit: float
    degrees: bool
    root_order: tuple[str, ...]
    root_axis: str
    root_position: np.ndarray
    root_orientation: np.ndarray
    bones: dict[str, AsfBone]
    parents: dict[str, str]

    @property
    def metres_per_unit(self) -> float:
        """Metres per length unit of the file (ASF's base unit is the inch)."""
        return INCH / self.length_unit

    def joint_names(self) -> list[str]:
        """``root`` then every bone, each after its parent (the order of ``SkeletonMotion``)."""
        children: dict[str, list[str]] = {}
        for bone, parent in self.parents.items():
            children.setdefault(parent, []).append(bone)
        order, queue = ["root"], ["root"]
        while queue:
            for child in children.get(queue.pop(0), []):
                order.append(child)
                queue.append(child)
        return order


@dataclass(frozen=True)
class AmcMotion:
    """A parsed AMC file: frame numbers and per-bone channel values (T, channels)."""

    path: str
    frames: np.ndarray
    values: dict[str, np.ndarray]
    degrees: bool | None  # None when the file names no angle unit


def _lines(text: str) -> list[tuple[int, list[str]]]:
    """Numbered token lists of the non-empty lines; ``#`` comments, commas, parentheses dropped."""
    out = []
    for number, line in enumerate(text.splitlines(), start=1):
        tokens = line.split("#", 1)[0].replace(",", " ").replace("(", " ").replace(")", " ").split()
        if tokens:
            out.append((number, tokens))
    return out


def _numbers(
    path: str, field: str, entry: tuple[list[str], int], count: int, allow_infinite: bool = False
) -> np.ndarray:
    """The first ``count`` tokens of an entry ``(tokens, line)`` as numbers."""
    tokens, line = entry
    try:
        values = np.array([float(t) for t in tokens[:count]])
    except ValueError:
        raise PoseDataError(path, field, f"{count} numbers", f"{tokens!r} on line {line}") from None
    if len(values) != count:
        raise PoseDataError(path, field, f"{count} numbers", f"{len(values)} on line {line}")
    if not allow_infinite and not np.isfinite(values).all():
        raise PoseDataError(path, field, "finite numbers", f"{tokens[:count]!r} on line {line}")
    return values


def _axis_order(path: str, field: str, token: str, line: int) -> str:
    order = token.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise PoseDataError(path, field, "a rotation order such as XYZ", f"{token!r} on line {line}")
    return order


def parse_asf(text: str, path: str = "<asf>") -> AsfSkeleton:
    """Parse the text of an ASF skeleton file; PoseDataError names the section and field."""
    section, units, root = None, {"length": 1.0, "angle": "deg"}, {}
    name, bones, bone, hierarchy = "", [], None, []
    for line, tokens in _lines(text):
        key = tokens[0].lower()
        if key.startswith(":"):
            if bone is not None:
                raise PoseDataError(path, _bone_field(bone), "'end' closing the bone", f"{tokens[0]} on line {line}")
            section = key
            if key == ":name":
                name = " ".join(tokens[1:])
            continue
        if section == ":units" and len(tokens) >= 2:
            if key == "length":
                units["length"] = float(_numbers(path, ":units.length", (tokens[1:], line), 1)[0])
            elif key == "angle":
                units["angle"] = tokens[1].lower()
        elif section == ":root":
            root[key] = (tokens[1:], line)
        elif section == ":bonedata":
            if key == "begin":
                bone = {"_line": line}
            elif key == "end":
                if bone is None:
                    raise PoseDataError(path, ":bonedata", "'begin' before 'end'", f"'end' on line {line}")
                bones.append(bone)
                bone = None
            elif bone is None:
                raise PoseDataError(path, ":bonedata", "'begin' opening a bone", f"{tokens[0]!r} on line {line}")
            elif _is_number(key):  # a continuation line of 'limits'
                bone.setdefault("limits", ([], line))[0].extend(tokens)
            else:
                bone[key] = (tokens[1:], line)
        elif section == ":hierarchy" and key not in ("begin", "end"):
            hierarchy.append((tokens, line))
    if bone is not None:
        raise PoseDataError(path, _bone_field(bone), "'end' closing the bone", "the end of the file")
    if units["angle"] not in ("deg", "rad"):
        raise PoseDataError(path, ":units.angle", "deg or rad", repr(units["angle"]))
    if units["length"] <= 0:
        raise PoseDataError(path, ":units.length", "a positive multiplier", repr(units["length"]))
    if not root:
        raise PoseDataError(path, ":root", "a :root section with order, axis, position, orientation", "none")
    if not bones:
        raise PoseDataError(path, ":bonedata", "at least one bone", "none")
    parsed = {}
    for b in bones:
        parsed_bone = _parse_bone(path, b)
        if parsed_bone.name in parsed or parsed_bone.name == "root":
            raise PoseDataError(path, f":bonedata.{parsed_bone.name}", "a unique bone name", "a repeated name")
        parsed[parsed_bone.name] = parsed_bone
    order, position, orientation, axis = _parse_root(path, root)
    return AsfSkeleton(
        path=path, name=name, length_unit=units["length"], degrees=units["angle"] == "deg",
        root_order=order, root_axis=axis, root_position=position, root_orientation=orientation,
        bones=parsed, parents=_parse_hierarchy(path, hierarchy, parsed),
    )


def _parse_root(path: str, root: dict) -> tuple[tuple[str, ...], np.ndarray, np.ndarray, str]:
    for key in ("order", "axis", "position", "orientation"):
        if key not in root:
            raise PoseDataError(path, f":root.{key}", f"a '{key}' line in :root", "none")
    tokens, line = root["order"]
    order = tuple(t.upper() for t in tokens)
    if not order or any(t not in ROOT_CHANNELS for t in order) or len(set(order)) != len(order):
        raise PoseDataError(
            path,
            ":root.order",
            f"distinct channels among {ROOT_CHANNELS}",
            f"{tokens!r} on line {line}",
        )
    axis_tokens, axis_line = root["axis"]
    axis = _axis_order(path, ":root.axis", axis_tokens[0] if axis_tokens else "", axis_line)
    position = _numbers(path, ":root.position", root["position"], 3)
    orientation = _numbers(path, ":root.orientation", root["orientation"], 3)
    return order, position, orientation, axis


def _bone_field(block: dict) -> str:
    """The field name of a bone block: ``:bonedata.<name>`` (``:bonedata`` when unnamed)."""
    tokens = block.get("name", ([], 0))[0]
    return f":bonedata.{tokens[0]}" if tokens else ":bonedata"


def _parse_bone(path: str, block: dict) -> AsfBone:
    where = _bone_field(block)
    for key in ("name", "direction", "length", "axis"):
        if key not in block:
            raise PoseDataError(
                path,
                f"{where}.{key}",
                f"a '{key}' line in the bone",
                f"none (bone from line {block['_line']})",
            )
    name = block["name"][0][0]
    direction = _numbers(path, f"{where}.direction", block["direction"], 3)
    length = float(_numbers(path, f"{where}.length", block["length"], 1)[0])
    axis_tokens, axis_line = block["axis"]
    axis = _numbers(path, f"{where}.axis", block["axis"], 3)
    if len(axis_tokens) < 4:
        raise PoseDataError(
            path,
            f"{where}.axis",
            "three angles and a rotation order",
            f"{axis_tokens!r} on line {axis_line}",
        )
    order = _axis_order(path, f"{where}.axis", axis_tokens[3], axis_line)
    norm = np.linalg.norm(direction)
    if length < 0 or (norm == 0 and length > 0):
        raise PoseDataError(
            path,
            f"{where}.direction",
            "a non-zero direction and a length >= 0",
            f"{direction} x {length}",
        )
    dof = tuple(t.lower() for t in block.get("dof", ([], 0))[0])
    bad = [d for d in dof if d not in ROTATION_DOFS]
    if bad or len(set(dof)) != len(dof):
        raise PoseDataError(path, f"{where}.dof", f"distinct rotation dofs among {ROTATION_DOFS}", repr(dof))
    limits = ()
    if "limits" in block:
        limit_tokens = block["limits"][0]
        values = _numbers(path, f"{where}.limits", block["limits"], 2 * len(dof), allow_infinite=True)
        if len(limit_tokens) != 2 * len(dof):
            raise PoseDataError(
                path,
                f"{where}.limits",
                f"{len(dof)} (min max) pairs",
                f"{len(limit_tokens)} numbers",
            )
        limits = tuple((float(lo), float(hi)) for lo, hi in values.reshape(-1, 2))
    bone_id = int(block["id"][0][0]) if "id" in block and block["id"][0] else 0
    return AsfBone(bone_id, name, direction / (norm if norm > 0 else 1.0), length, axis, order, dof, limits)


def _parse_hierarchy(path: str, lines: list, bones: dict[str, AsfBone]) -> dict[str, str]:
    parents: dict[str, str] = {}
    for tokens, line in lines:
        parent, children = tokens[0], tokens[1:]
        if parent != "root" and parent not in bones:
            raise PoseDataError(path, ":hierarchy", "a parent that is 'root' or a bone", f"{parent!r} on line {line}")
        for child in children:
            if child not in bones:
                raise PoseDataError(
                    path,
                    ":hierarchy",
                    "children that are bones of :bonedata",
                    f"{child!r} on line {line}",
                )
            if child in parents:
                raise PoseDataError(
                    path,
                    ":hierarchy",
                    f"one parent for bone {child!r}",
                    f"a second one on line {line}",
                )
            parents[child] = parent
    for bone in bones:
        node, seen = bone, set()
        while node != "root":
            if node not in parents:
                raise PoseDataError(path, ":hierarchy", f"a parent for bone {node!r}", "none")
            if node in seen:
                raise PoseDataError(path, ":hierarchy", "a tree below root", f"a cycle through {node!r}")
            seen.add(node)
            node = parents[node]
    return parents


def parse_amc(text: str, skeleton: AsfSkeleton, path: str = "<amc>") -> AmcMotion:
    """Parse the text of an AMC motion for this skeleton; PoseDataError names frame and bone."""
    expected = {"root": len(skeleton.root_order)} | {n: len(b.dof) for n, b in skeleton.bones.items() if b.dof}
    degrees: bool | None = None
    frames: list[int] = []
    rows: dict[str, list[list[str]]] = {bone: [] for bone in expected}
    current: dict[str, list[str]] | None = None

    def close_frame(end: str) -> None:
        missing = [b for b in expected if b not in current]
        if missing:
            raise PoseDataError(
                path, f"frame {frames[-1]}", f"a line for every bone with dofs ({len(expected)})",
                f"{len(current)} before {end}; missing {missing}",
            )
        for bone, values in current.items():
            rows[bone].append(values)

    for line, tokens in _lines(text):
        head = tokens[0]
        if head.startswith(":"):
            if head.upper() in (":DEGREES", ":RADIANS"):
                degrees = head.upper() == ":DEGREES"
            continue
        if len(tokens) == 1 and head.isdigit():
            if current is not None:
                close_frame(f"frame {head} on line {line}")
            if frames and int(head) <= frames[-1]:
                raise PoseDataError(
                    path,
                    "frame numbers",
                    "increasing frame numbers",
                    f"{head} after {frames[-1]} on line {line}",
                )
            frames.append(int(head))
            current = {}
            continue
        if current is None:
            raise PoseDataError(path, "frames", "a frame number before the bone lines", f"{head!r} on line {line}")
        if head not in expected:
            if head in skeleton.bones and len(tokens) == 1:
                continue  # a bone without dofs listed with no values
            raise PoseDataError(
                path,
                f"frame {frames[-1]}.{head}",
                f"a bone with dofs of {skeleton.path}",
                f"unknown bone on line {line}",
            )
        if head in current:
            raise PoseDataError(
                path,
                f"frame {frames[-1]}.{head}",
                "one line per bone and frame",
                f"a repeat on line {line}",
            )
        if len(tokens) - 1 != expected[head]:
            raise PoseDataError(
                path, f"frame {frames[-1]}.{head}", f"{expected[head]} values", f"{len(tokens) - 1} on line {line}"
            )
        current[head] = tokens[1:]
    if current is None:
        raise PoseDataError(path, "frames", "at least one frame", "no frames (an empty motion)")
    close_frame("the end of the file")
    values = {}
    for bone, table in rows.items():
        try:
            array = np.array(table, dtype=np.float64)
        except ValueError:
            bad = next(i for i, r in enumerate(table) if not all(_is_number(v) for v in r))
            raise PoseDataError(path, f"frame {frames[bad]}.{bone}", "numbers", repr(table[bad])) from None
        finite = np.isfinite(array).all(axis=1)
        if not finite.all():
            raise PoseDataError(path, f"frame {frames[int(np.argmin(finite))]}.{bone}", "finite values", "NaN/Inf")
        values[bone] = array
    return AmcMotion(path, np.array(frames, np.int64), values, degrees)


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def asf_forward_kinematics(skeleton: AsfSkeleton, motion: AmcMotion, fps: float = CMU_FPS) -> SkeletonMotion:
    """World positions (metres, y-up) and rotations of ``root`` and every bone's start.

    A bone stands for the joint at its start, where it rotates (its parent's end).
    """
    names = skeleton.joint_names()
    t = len(motion.frames)
    degrees = skeleton.degrees if motion.degrees is None else motion.degrees
    scale = skeleton.metres_per_unit
    root_values = motion.values["root"]
    rot_cols = [i for i, c in enumerate(skeleton.root_order) if c[0] == "R"]
    preset = Rotation.from_euler(skeleton.root_axis.lower(), skeleton.root_orientation, degrees=skeleton.degrees)
    root_rot = np.tile(preset.as_matrix(), (t, 1, 1))
    if rot_cols:
        seq = "".join(skeleton.root_order[i][1].lower() for i in rot_cols)
        root_rot = root_rot @ Rotation.from_euler(seq, root_values[:, rot_cols], degrees=degrees).as_matrix()
    root_pos = np.tile(skeleton.root_position, (t, 1))
    for i, channel in enumerate(skeleton.root_order):
        if channel[0] == "T":
            root_pos[:, "XYZ".index(channel[1])] += root_values[:, i]
    local = {}
    for name, bone in skeleton.bones.items():
        axis = Rotation.from_euler(bone.axis_order.lower(), bone.axis, degrees=skeleton.degrees).as_matrix()
        if bone.dof:
            m = Rotation.from_euler("".join(d[1] for d in bone.dof), motion.values[name], degrees=degrees).as_matrix()
            local[name] = axis @ m @ axis.T
        else:
            local[name] = np.broadcast_to(np.eye(3), (t, 3, 3))
    positions, rotations = _pose(skeleton, names, root_rot, root_pos * scale, local, scale)
    identity = np.eye(3)[None]
    rest_local = {n: identity for n in skeleton.bones}
    rest, _ = _pose(skeleton, names, identity, skeleton.root_position[None] * scale, rest_local, scale)
    parents = tuple(-1 if n == "root" else names.index(skeleton.parents[n]) for n in names)
    return SkeletonMotion(tuple(names), parents, rest[0], positions, rotations, float(fps), skeleton.path)


def _pose(
    skeleton: AsfSkeleton,
    names: list[str],
    root_rot: np.ndarray,
    root_pos: np.ndarray,
    local: dict[str, np.ndarray],
    scale: float,
) -> tuple[np.ndarray, np.ndarray]:
    """World positions (T, J, 3) of every bone's start and world rotations (T, J, 3, 3)."""
    t = len(root_rot)
    positions = np.empty((t, len(names), 3))
    rotations = np.empty((t, len(names), 3, 3))
    ends = {"root": root_pos}
    positions[:, 0], rotations[:, 0] = root_pos, root_rot
    for i, name in enumerate(names[1:], start=1):
        bone, parent = skeleton.bones[name], skeleton.parents[name]
        rotations[:, i] = rotations[:, names.index(parent)] @ local[name]
        positions[:, i] = ends[parent]
        ends[name] = ends[parent] + rotations[:, i] @ (bone.direction * bone.length * scale)
    return positions, rotations


def find_skeleton(amc_path: Path) -> Path:
    """The ASF of an AMC by CMU convention: ``SS.asf`` beside ``SS_TT.amc``, or the only ``.asf``."""
    stem = amc_path.name.removesuffix(".gz").removesuffix(".amc")
    folder = amc_path.parent
    for candidate in (folder / f"{stem}.asf", folder / f"{stem.split('_')[0]}.asf"):
        if candidate.exists():
            return candidate
    found = sorted(folder.glob("*.asf"))
    if len(found) == 1:
        return found[0]
    raise PoseDataError(
        str(amc_path), "skeleton",
        f"{stem}.asf or {stem.split('_')[0]}.asf beside it, or a single .asf in {folder} (or name it: "
        f"paths = {{ skeleton = \"x.asf\" }} in a manifest, skeleton= in Python)",
        f"{len(found)} .asf files: {[p.name for p in found]}",
    )


def read_asf(path: str | os.PathLike, notes: list[str] | None = None) -> AsfSkeleton:
    """Read and parse an ASF file (plain or gzip); how its text was decoded goes to ``notes``."""
    return parse_asf(read_mocap_text(path, "ASF", notes), str(path))


def read_amc(path: str | os.PathLike, skeleton: AsfSkeleton, notes: list[str] | None = None) -> AmcMotion:
    """Read and parse an AMC file (plain or gzip) for a skeleton; how its text was decoded goes to ``notes``."""
    return parse_amc(read_mocap_text(path, "AMC", notes), skeleton, str(path))


def load_amc(
    path: str | os.PathLike,
    skeleton: str | os.PathLike | None = None,
    joint_map: str | os.PathLike | JointMap | None = None,
    fps: float = CMU_FPS,
    source: str = "cmu",
    step: int = 1,
    up: str | None = None,
    keep_implausible: bool = False,
) -> list[PoseSequence]:
    """Load an AMC motion (``.amc`` or ``.amc.gz``) as one canonical SMPL sequence.

    Args:
        path: the motion file.
        skeleton: its ASF file; default found by CMU convention (``find_skeleton``).
        joint_map: a shipped map's name, a map file, or a loaded ``JointMap`` (made for ASF);
            None: ``cmu_asf`` when the skeleton has its bones, else the map recognised from the
            skeleton (``rig_recognition.find_joint_map``).
        fps: the capture rate (AMC files carry none; CMU's is 120).
        source: the provenance source name.
        step: keep every ``step``-th frame (before the costly canonicalisation); ``frame``
            keeps each kept frame's index in the file.
        up: the world's up axis (ASF's is y); None or "auto": found from the motion, and a
            declared axis the motion contradicts is an error.
        keep_implausible: keep a sequence that fails the plausibility gate (its import report says so).
    """
    path = Path(path)
    if not np.isfinite(fps) or fps <= 0:
        raise PoseDataError(str(path), "fps", "a positive frame rate", repr(fps))
    notes: list[str] = []
    skeleton_path = find_skeleton(path) if skeleton is None else Path(skeleton)
    asf = read_asf(skeleton_path, notes)
    notes = [f"{skeleton_path.name}: {n}" for n in notes]
    motion = read_amc(path, asf, notes)
    posed = replace(asf_forward_kinematics(asf, motion, fps), file=str(path)).every(step)
    jmap, found = select_joint_map(posed, joint_map, "asf")
    posed, report = orient(posed, resolve_joints(posed, jmap), up, 1.0)
    unit = f"ASF length multiplier {asf.length_unit:g} ({asf.metres_per_unit:.5f} m per unit)"
    report = found | report | {"unit": unit, "notes": notes}
    sequence = path.name.removesuffix(".gz").removesuffix(".amc")
    frame = (motion.frames - motion.frames[0])[::step]
    return [retarget_sequence(posed, jmap, source, sequence, frame=frame, keep_implausible=keep_implausible,
                              report=report)]
