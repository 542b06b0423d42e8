"""Joint-name maps: which joint of a mocap skeleton drives each SMPL body joint.

A map is a TOML file with ``name``, ``description``, ``format`` ("asf", "bvh" or "poselib") and a
``[joints]`` table ``smpl_joint = "source joint"`` over SMPL's 22 body joints (``pelvis`` is
required; an omitted joint keeps its rest rotation relative to its parent). The maps shipped
here are found by name (``cmu_asf``, ``cmu_bvh``, ``mixamo``, ``amp_humanoid``); a user's own map is passed as a
path. See docs/mocap.md.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

from pose2clip.formats.errors import PoseDataError
from pose2clip.skeleton import NUM_BODY_JOINTS, SMPL_JOINT_NAMES

MAP_DIR = Path(__file__).parent
BODY_JOINTS: tuple[str, ...] = SMPL_JOINT_NAMES[: NUM_BODY_JOINTS + 1]
FORMATS = ("asf", "bvh", "poselib")


@dataclass(frozen=True)
class JointMap:
    """A validated joint-name map: ``joints[smpl_name] = source_name``."""

    name: str
    format: str
    joints: dict[str, str]
    path: str
    description: str = ""


def available_maps(fmt: str | None = None) -> list[str]:
    """Names of the shipped maps, optionally only those for one format ("asf" or "bvh")."""
    names = sorted(p.stem for p in MAP_DIR.glob("*.toml"))
    return [n for n in names if fmt is None or load_joint_map(n).format == fmt]


def load_joint_map(name_or_path: str | os.PathLike) -> JointMap:
    """Load a shipped map by name or a user's map file by path; PoseDataError if malformed."""
    path = Path(name_or_path)
    if path.suffix != ".toml" and not path.exists():
        shipped = MAP_DIR / f"{name_or_path}.toml"
        if not shipped.exists():
            raise PoseDataError(
                str(name_or_path), "joint map", f"a map file or one of {available_maps()}", "neither"
            )
        path = shipped
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PoseDataError(str(path), "file", "a joint-map TOML file", "no such file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise PoseDataError(str(path), "file", "valid TOML", f"a parse error ({exc})") from exc
    fmt = data.get("format")
    if fmt not in FORMATS:
        raise PoseDataError(str(path), "format", f"one of {FORMATS}", repr(fmt))
    joints = data.get("joints")
    if not isinstance(joints, dict) or not joints:
        raise PoseDataError(str(path), "joints", "a [joints] table of smpl_joint = 'source joint'", repr(joints))
    for smpl, source in joints.items():
        if smpl not in BODY_JOINTS:
            raise PoseDataError(str(path), f"joints.{smpl}", f"an SMPL body joint, one of {BODY_JOINTS}", repr(smpl))
        if not isinstance(source, str) or not source:
            raise PoseDataError(str(path), f"joints.{smpl}", "a source joint name (a string)", repr(source))
    if "pelvis" not in joints:
        raise PoseDataError(str(path), "joints.pelvis", "the source joint that drives the pelvis", "no entry")
    sources = list(joints.values())
    repeated = sorted({s for s in sources if sources.count(s) > 1})
    if repeated:
        raise PoseDataError(str(path), "joints", "each source joint used once", f"{repeated} used twice")
    ordered = {j: joints[j] for j in BODY_JOINTS if j in joints}
    return JointMap(str(data.get("name", path.stem)), fmt, ordered, str(path), str(data.get("description", "")))


def check_map_format(joint_map: JointMap, fmt: str) -> None:
    """PoseDataError unless the map was written for this format (a map for ASF bones is no BVH map)."""
    if joint_map.format != fmt:
        raise PoseDataError(
            joint_map.path, "format", f"{fmt!r} (a map for {fmt.upper()} files)",
            f"{joint_map.format!r}: map {joint_map.name!r} is for {joint_map.format.upper()} files",
        )
