"""BioVision Hierarchy (BVH) motion files, read into SMPL.

A BVH file has a ``HIERARCHY`` section (``ROOT``/``JOINT name { OFFSET x y z; CHANNELS n
names...; children...; End Site { OFFSET x y z } }``) and a ``MOTION`` section (``Frames: N``,
``Frame Time: seconds``, then N lines with one value per channel in hierarchy order).

Forward kinematics: a joint's rotation relative to its parent is the product of its rotation
channels in the order they are listed (``Zrotation Xrotation Yrotation`` gives
``Rz @ Rx @ Ry``, each about the joint's own axes, in degrees); a joint sits at its parent's
position plus the parent's world rotation applied to its offset; a joint with position
channels uses them in place of its offset (the root's usual case), unless they stay near zero
below the root while its offset does not (MakeHuman's exports: then they add to it). End Sites become leaf
joints named ``<parent>_end``. Lengths are in the file's unit (scaled by ``length_scale``
to metres; canonical poses do not depend on it).
"""

from __future__ import annotations

import os
import re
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
from pose2clip.sources.rig_recognition import find_joint_map, select_joint_map

CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
CHANNEL_NAMES = {c.lower(): c for c in CHANNELS}  # channel names are read in any case


@dataclass(frozen=True)
class BvhJoint:
    """One joint of the hierarchy; ``channels`` are the names in file order."""

    name: str
    parent: int
    offset: np.ndarray
    channels: tuple[str, ...]


@dataclass(frozen=True)
class BvhFile:
    """A parsed BVH file: joints (parents first), the channel values (T, channels), frame time."""

    path: str
    joints: tuple[BvhJoint, ...]
    values: np.ndarray
    frame_time: float
    notes: tuple[str, ...] = ()  # what the reader tolerated (a frame count that disagrees, the text's encoding)


class _Tokens:
    """The tokens of the HIERARCHY text with their line numbers."""

    def __init__(self, path: str, text: str, first_line: int) -> None:
        self.path = path
        self.items = [
            (token, number)
            for number, line in enumerate(text.splitlines(), start=first_line)
            for token in line.split()
        ]
        self.pos = 0

    def next(self, field: str, expected: str) -> tuple[str, int]:
        if self.pos >= len(self.items):
            raise PoseDataError(self.path, field, expected, "the end of the HIERARCHY section")
        self.pos += 1
        return self.items[self.pos - 1]

    def expect(self, word: str, field: str) -> int:
        """The next token, which must be ``word`` (keywords in any case: ``End site``, ``offset``)."""
        token, line = self.next(field, repr(word))
        if token.lower() != word.lower():
            raise PoseDataError(self.path, field, repr(word), f"{token!r} on line {line}")
        return line

    def name(self, field: str, line: int) -> str:
        """A joint name: the rest of its keyword's line up to ``{`` (3ds Max Biped: ``Bip01 L Thigh``)."""
        words = []
        while self.pos < len(self.items) and self.items[self.pos][1] == line and self.items[self.pos][0] != "{":
            words.append(self.items[self.pos][0])
            self.pos += 1
        if not words:
            raise PoseDataError(self.path, field, "a joint name", f"none on line {line}")
        return " ".join(words)

    def numbers(self, count: int, field: str) -> np.ndarray:
        out = []
        for _ in range(count):
            token, line = self.next(field, f"{count} numbers")
            try:
                out.append(float(token))
            except ValueError:
                raise PoseDataError(self.path, field, f"{count} numbers", f"{token!r} on line {line}") from None
        values = np.array(out)
        if not np.isfinite(values).all():
            raise PoseDataError(self.path, field, "finite numbers", repr(out))
        return values


def _parse_joint(tokens: _Tokens, name: str, parent: int, joints: list[BvhJoint], end_site: bool = False) -> None:
    field = f"HIERARCHY.{name}"
    tokens.expect("{", field)
    tokens.expect("OFFSET", f"{field}.OFFSET")
    offset = tokens.numbers(3, f"{field}.OFFSET")
    if end_site:
        tokens.expect("}", field)
        joints.append(BvhJoint(name, parent, offset, ()))
        return
    token, line = tokens.next(field, "CHANNELS")
    if token.upper() != "CHANNELS":
        raise PoseDataError(tokens.path, f"{field}.CHANNELS", "'CHANNELS n name...'", f"{token!r} on line {line}")
    count_token, line = tokens.next(f"{field}.CHANNELS", "a channel count")
    if not count_token.isdigit():
        raise PoseDataError(tokens.path, f"{field}.CHANNELS", "a channel count", f"{count_token!r} on line {line}")
    names = [tokens.next(f"{field}.CHANNELS", "a channel name")[0] for _ in range(int(count_token))]
    channels = tuple(CHANNEL_NAMES.get(n.lower(), n) for n in names)
    bad = [c for c in channels if c not in CHANNELS] + [c for c in set(channels) if channels.count(c) > 1]
    if bad:
        raise PoseDataError(
            tokens.path,
            f"{field}.CHANNELS",
            f"distinct names among {CHANNELS}",
            f"{list(channels)} (line {line})",
        )
    index = len(joints)
    if any(j.name == name for j in joints):
        raise PoseDataError(tokens.path, field, "a unique joint name", "a repeated name")
    joints.append(BvhJoint(name, parent, offset, channels))
    while True:
        token, line = tokens.next(field, "JOINT, End Site or '}'")
        if token == "}":
            return
        if token.upper() == "JOINT":
            _parse_joint(tokens, tokens.name(field, line), index, joints)
        elif token.lower() == "end":
            tokens.expect("Site", field)
            _parse_joint(tokens, f"{name}_end", index, joints, end_site=True)
        else:
            raise PoseDataError(tokens.path, field, "JOINT, End Site or '}'", f"{token!r} on line {line}")


def parse_bvh(text: str, path: str = "<bvh>") -> BvhFile:
    """Parse the text of a BVH file; PoseDataError names the section, joint or frame at fault."""
    head = re.search(r"^\s*HIERARCHY\b", text, re.MULTILINE | re.IGNORECASE)
    if head is None:
        raise PoseDataError(path, "HIERARCHY", "a HIERARCHY section", "none")
    tail = re.search(r"^\s*MOTION\b", text, re.MULTILINE | re.IGNORECASE)
    if tail is None:
        raise PoseDataError(path, "MOTION", "a MOTION section after HIERARCHY", "none (truncated file?)")
    first_line = text.count("\n", 0, head.end()) + 1
    tokens = _Tokens(path, text[head.end() : tail.start()], first_line)
    line = tokens.expect("ROOT", "HIERARCHY.ROOT")
    root_name = tokens.name("HIERARCHY.ROOT", line)
    joints: list[BvhJoint] = []
    _parse_joint(tokens, root_name, -1, joints)
    if tokens.pos != len(tokens.items):
        token, line = tokens.items[tokens.pos]
        raise PoseDataError(path, "HIERARCHY", "one ROOT joint tree", f"{token!r} after it on line {line}")
    lines = text[tail.end() :].splitlines()
    values, frame_time, notes = _parse_motion(path, lines, sum(len(j.channels) for j in joints))
    return BvhFile(path, tuple(joints), values, frame_time, notes)


def _header_value(path: str, lines: list[str], index: int, key: str) -> tuple[str, int]:
    """The value after ``key`` (any case, spaces optional) on the next non-empty line."""
    while index < len(lines) and not lines[index].strip():
        index += 1
    pattern = r"\s*" + r"\s*".join(re.escape(word) for word in key.rstrip(":").split()) + r"\s*:"
    match = re.match(pattern, lines[index], re.IGNORECASE) if index < len(lines) else None
    if match is None:
        found = repr(lines[index].strip()) if index < len(lines) else "the end of the file"
        raise PoseDataError(path, f"MOTION.{key.rstrip(':')}", f"a '{key} value' line", found)
    return lines[index][match.end() :].strip(), index + 1


def _parse_motion(path: str, lines: list[str], channels: int) -> tuple[np.ndarray, float, tuple[str, ...]]:
    frames_text, i = _header_value(path, lines, 0, "Frames:")
    if not frames_text.isdigit():
        raise PoseDataError(path, "MOTION.Frames", "a frame count", repr(frames_text))
    time_text, i = _header_value(path, lines, i, "Frame Time:")
    try:
        frame_time = float(time_text)
    except ValueError:
        frame_time = float("nan")
    if not np.isfinite(frame_time) or frame_time <= 0:
        raise PoseDataError(
            path,
            "MOTION.Frame Time",
            "a positive frame time in seconds (unknown frame rate)",
            repr(time_text),
        )
    rows = [line.split() for line in lines[i:] if line.strip()]
    if not rows:
        raise PoseDataError(path, "MOTION.Frames", "at least one frame line", f"none (the header says {frames_text})")
    for k, row in enumerate(rows):
        if len(row) != channels:
            raise PoseDataError(path, f"MOTION frame {k}", f"{channels} channel values", f"{len(row)}")
    notes = ()
    if len(rows) != int(frames_text):
        notes = (f"the header says {int(frames_text)} frames, the file holds {len(rows)}: read {len(rows)}",)
    try:
        values = np.array(rows, dtype=np.float64).reshape(len(rows), channels)
    except ValueError:
        bad = next(k for k, row in enumerate(rows) if not _all_numbers(row))
        raise PoseDataError(path, f"MOTION frame {bad}", "numbers", "a value that is not a number") from None
    finite = np.isfinite(values).all(axis=1)
    if not finite.all():
        raise PoseDataError(path, f"MOTION frame {int(np.argmin(finite))}", "finite values", "NaN/Inf")
    return values, frame_time, notes


def _all_numbers(row: list[str]) -> bool:
    try:
        [float(v) for v in row]
    except ValueError:
        return False
    return True


def bvh_forward_kinematics(bvh: BvhFile, length_scale: float = 1.0) -> SkeletonMotion:
    """World positions and rotations of every joint (and End Site), in the file's world."""
    t = len(bvh.values)
    n = len(bvh.joints)
    positions = np.empty((t, n, 3))
    rotations = np.empty((t, n, 3, 3))
    rest = np.empty((n, 3))
    column = 0
    for i, joint in enumerate(bvh.joints):
        values = bvh.values[:, column : column + len(joint.channels)]
        column += len(joint.channels)
        rot_cols = [k for k, c in enumerate(joint.channels) if c.endswith("rotation")]
        local = np.broadcast_to(np.eye(3), (t, 3, 3))
        if rot_cols:
            seq = "".join(joint.channels[k][0] for k in rot_cols)  # upper case: intrinsic
            local = Rotation.from_euler(seq, values[:, rot_cols], degrees=True).as_matrix()
        offset = np.broadcast_to(joint.offset, (t, 3)).copy()
        pos_cols = [k for k, c in enumerate(joint.channels) if c.endswith("position")]
        if pos_cols:
            axes = ["XYZ".index(joint.channels[k][0]) for k in pos_cols]
            if joint.parent >= 0 and _holds_changes(values[:, pos_cols], joint.offset[axes]):
                offset[:, axes] += values[:, pos_cols]
            else:
                offset[:, axes] = values[:, pos_cols]
        if joint.parent < 0:
            positions[:, i], rotations[:, i], rest[i] = offset, local, joint.offset
        else:
            p = joint.parent
            rotations[:, i] = rotations[:, p] @ local
            positions[:, i] = positions[:, p] + np.einsum("tij,tj->ti", rotations[:, p], offset)
            rest[i] = rest[p] + joint.offset
    names = tuple(j.name for j in bvh.joints)
    parents = tuple(j.parent for j in bvh.joints)
    return SkeletonMotion(
        names, parents, rest * length_scale, positions * length_scale, rotations, frame_rate(bvh.frame_time), bvh.path
    )


def _holds_changes(values: np.ndarray, offset: np.ndarray) -> bool:
    """Whether a joint's position channels hold changes to its OFFSET rather than its position.

    Position channels below the root mean the joint's position in its parent's frame (MotionBuilder
    and the Bandai Namco rigs write the offset there); MakeHuman's exporter writes zeros there
    (Blender reads them as a change to the rest position). Channels that stay near zero while the
    OFFSET is not are read as changes.
    """
    size = np.linalg.norm(offset)
    return bool(size > 0 and np.median(np.linalg.norm(values, axis=-1)) < 0.1 * size)


def frame_rate(frame_time: float) -> float:
    """Frames per second of a ``Frame Time``; rounded to a whole rate within 0.05 % of it.

    Files print the frame time with a few decimals (``0.033333``, ``0.008333``), which would
    otherwise give rates such as 30.0003 or 120.005.
    """
    fps = 1.0 / frame_time
    whole = round(fps)
    return float(whole) if whole > 0 and abs(fps - whole) <= 5e-4 * fps else fps


def read_bvh(path: str | os.PathLike) -> BvhFile:
    """Read and parse a BVH file (plain or gzip); ``notes`` say how its text was decoded."""
    notes: list[str] = []
    bvh = parse_bvh(read_mocap_text(path, "BVH", notes), str(path))
    return replace(bvh, notes=tuple(notes) + bvh.notes)


def choose_joint_map(motion: SkeletonMotion) -> JointMap:
    """The first shipped BVH map whose joints the file all has, else the map ``rig_recognition`` finds."""
    return find_joint_map(motion)[0]


def load_bvh(
    path: str | os.PathLike,
    joint_map: str | os.PathLike | JointMap | None = None,
    up: str | None = None,
    length_scale: float | None = None,
    source: str = "bvh",
    step: int = 1,
    keep_implausible: bool = False,
) -> list[PoseSequence]:
    """Load a BVH file (``.bvh`` or ``.bvh.gz``) as one canonical SMPL sequence.

    Args:
        path: the motion file.
        joint_map: a shipped map's name, a map file, a ``JointMap``, or None: the shipped BVH
            map whose joint names the file has, else the map recognised from the skeleton
            (``find_joint_map``).
        up: the file's vertical axis ("y", "z", "-y", "x", ...); None or "auto": found from the
            motion (``orientation.resolve_up``); a declared axis the motion contradicts is an error.
        length_scale: metres per file unit (only the un-canonicalised joint positions use it);
            None: the unit found from the skeleton's height.
        source: the provenance source name.
        step: keep every ``step``-th frame (before the costly canonicalisation); ``frame``
            keeps each kept frame's index in the file.
        keep_implausible: keep a sequence that fails the plausibility gate (its import report says so).
    """
    path = Path(path)
    bvh = read_bvh(path)
    motion = bvh_forward_kinematics(bvh)
    frame = np.arange(len(motion))[::step]
    motion = motion.every(step)
    jmap, found = select_joint_map(motion, joint_map, "bvh")
    motion, report = orient(motion, resolve_joints(motion, jmap), up, length_scale)
    report = found | report | {"notes": list(bvh.notes)}
    sequence = path.name.removesuffix(".gz").removesuffix(".bvh")
    return [retarget_sequence(motion, jmap, source, sequence, frame=frame, keep_implausible=keep_implausible,
                              report=report)]
