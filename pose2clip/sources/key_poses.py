"""Named key poses, authored joint by joint: a pose source for the evaluation set and grove_rl's goal poses.

Each key pose is a set of joint angles in degrees, written per SMPL body joint (names of
``pose2clip.skeleton.SMPL_JOINT_NAMES``) as Euler ``'xyz'`` angles ``(x, y, z)`` relative to
the joint's parent, in the convention of ``pose2clip.testing.generator.JOINT_LIMITS_DEG``:
extrinsic rotations (``R = Rz @ Ry @ Rx``, see ``pose2clip.rotations``) in the T-pose frame,
where x points to the body's left, y up and z forward. So for a leg, x < 0 swings the thigh
forward and x > 0 at the knee folds the shin back; for an arm (sideways in the T-pose) z
raises the left arm (z > 0) or lowers it, y swings it forward (y < 0 for the left arm) or back,
x turns it about its own axis; the left elbow bends with y < 0. The right side mirrors the
left: ``(x, y, z)`` on the left is ``(x, -y, -z)`` on the right. Joints left out stay at 0 (the
T-pose); every angle lies within ``JOINT_LIMITS_DEG`` (a test checks it). The pelvis gets its
own Euler angles in the world (x > 0 tips the whole body forward about the pelvis).

``key_pose(name)`` turns a pose into one canonical frame (``canonicalize``: heading removed,
feet on the ground), sequence name ``key/NAME``. ``KEY_POSES[name].meaning`` says what each
pose is; ``python -m pose2clip.sources.key_poses`` lists them; docs/eval.md shows them
rendered (``python -m pose2clip.render.key_pose_sheet docs/img/key_poses.png`` makes that picture).
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from pose2clip.formats.canonical import PoseSequence, canonicalize
from pose2clip.rotations import euler_to_matrix, matrix_to_axis_angle
from pose2clip.skeleton import NUM_BODY_JOINTS, joint_index

Euler = tuple[float, float, float]
"""Euler 'xyz' angles in degrees (see the module docstring)."""

SOURCE = "key"
"""The ``source`` of every key pose, and the prefix of its sequence name (``key/NAME``)."""
FPS = 30.0
"""Nominal frame rate of the one-frame key-pose sequences (a pose file needs one)."""


@dataclass(frozen=True)
class KeyPose:
    """A named pose: what it means and the joint angles that make it.

    Attributes:
        name: the key, also the pose's id after ``key/`` and grove_rl's ``--goal-pose NAME``.
        meaning: one sentence saying what the pose is, as a person would see it.
        joints: Euler 'xyz' degrees per SMPL body joint name; joints left out stay at zero.
        pelvis: Euler 'xyz' degrees of the pelvis in the world (x > 0 leans forward).
    """

    name: str
    meaning: str
    joints: Mapping[str, Euler] = field(default_factory=dict)
    pelvis: Euler = (0.0, 0.0, 0.0)


def mirror(angles: Euler) -> Euler:
    """The right-side angles of left-side ones: ``(x, y, z) -> (x, -y, -z)`` (reflection x -> -x)."""
    x, y, z = angles
    return (x, -y, -z)


def side(which: str, joints: Mapping[str, Euler]) -> dict[str, Euler]:
    """Left-side angles ``{part: angles}`` put on side ``which`` ("left" or "right", mirrored there)."""
    if which not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {which!r}")
    return {f"{which}_{part}": (a if which == "left" else mirror(a)) for part, a in joints.items()}


# Arm positions, left side (`side` and `symmetric` mirror them onto the right).
ARM_AT_SIDE = {"shoulder": (0.0, 0.0, -80.0), "elbow": (0.0, -10.0, 0.0)}
"""Hanging by the side of the body: lowered 80 degrees, elbow bent 10."""
ARM_A = {"shoulder": (0.0, 0.0, -45.0)}
"""Straight, lowered 45 degrees in the body's plane (the A-pose)."""
ARM_UP = {"collar": (0.0, 0.0, 30.0), "shoulder": (0.0, 0.0, 60.0)}
"""Straight up beside the head: raised 90 degrees (collar 30 + shoulder 60)."""
ARM_V = {"collar": (0.0, 0.0, 20.0), "shoulder": (0.0, 0.0, 40.0)}
"""Straight, raised 60 degrees (30 from vertical): one stroke of a V."""
ARM_FORWARD = {"collar": (0.0, -10.0, 0.0), "shoulder": (0.0, -85.0, 25.0)}
"""Straight forward at shoulder height: swung forward (collar 10 + shoulder 85 degrees), then
lifted 25 degrees (the rest arm droops a little below the shoulder)."""
ARM_ON_HIP = {"shoulder": (60.0, 0.0, -60.0), "elbow": (0.0, -70.0, 0.0)}
"""Hand on the hip, elbow out to the side: upper arm turned in 60 and lowered 60 degrees, elbow bent 70."""
ARM_WAVING = {"collar": (0.0, 0.0, 10.0), "shoulder": (-60.0, 0.0, 0.0), "elbow": (0.0, -100.0, 0.0)}
"""Upper arm out to the side (raised 10 at the collar) and turned out 60 degrees, elbow bent 100:
the forearm points up, the hand beside the head."""
ARM_FOLDED_FRONT = {"collar": (0.0, -20.0, -10.0), "shoulder": (50.0, -35.0, -75.0), "elbow": (0.0, -80.0, 0.0)}
"""Folded over the chest, the forearm across to the other side (upper arm turned in 50, swung
forward 35 and lowered 75 degrees, elbow bent 80); ARM_FOLDED_BACK lies just below and behind it."""
ARM_FOLDED_BACK = {"collar": (0.0, -20.0, -10.0), "shoulder": (50.0, -25.0, -75.0), "elbow": (0.0, -90.0, 0.0)}
"""The lower of two folded arms (swung forward 25, elbow bent 90)."""


def symmetric(joints: Mapping[str, Euler]) -> dict[str, Euler]:
    """Left-side angles ``{part: angles}`` on both sides (mirrored on the right)."""
    return side("left", joints) | side("right", joints)


KEY_POSES: dict[str, KeyPose] = {p.name: p for p in (
    KeyPose("t_pose", "standing straight, both arms stretched out sideways at shoulder height (the T-pose)"),
    KeyPose("a_pose", "standing straight, both arms stretched down and out at 45 degrees (the A-pose)",
            symmetric(ARM_A)),
    KeyPose("stand", "standing relaxed, arms hanging by the sides",
            symmetric(ARM_AT_SIDE)),
    KeyPose("arms_raised", "standing, both arms raised straight up above the head",
            symmetric(ARM_UP)),
    KeyPose("right_arm_raised", "standing, the right arm raised straight up, the left hanging by the side",
            side("right", ARM_UP) | side("left", ARM_AT_SIDE)),
    KeyPose("hurrah", "standing, both arms raised high and apart in a V (a cheer: hurrah)",
            symmetric(ARM_V)),
    KeyPose("wave", "standing, the right upper arm out to the side and its forearm up, the hand beside the head "
            "(waving hello); the left arm hangs by the side",
            side("right", ARM_WAVING) | side("left", ARM_AT_SIDE)),
    KeyPose("reach_forward", "standing, the back bent a little forward, both arms stretched straight forward "
            "at shoulder height",
            {"spine1": (10.0, 0.0, 0.0), **symmetric(ARM_FORWARD)}),
    KeyPose("arms_crossed", "standing, arms folded over the chest, each hand by the other arm "
            "(the left forearm in front)",
            side("left", ARM_FOLDED_FRONT) | side("right", ARM_FOLDED_BACK)),
    KeyPose("hands_on_hips", "standing, hands on the hips, elbows pointing out to the sides",
            symmetric(ARM_ON_HIP)),
    # Pelvis pitched 85 forward, hips bent 85 back so the legs stay upright, spine 10 more: the
    # torso (pelvis to neck) is 88 degrees from vertical.
    KeyPose("bow", "bowing at a right angle: legs straight and upright, the straight torso bent 90 degrees "
            "forward at the hips, arms hanging towards the floor",
            {**symmetric({"hip": (-85.0, 0.0, 0.0)}), "spine1": (10.0, 0.0, 0.0),
             **symmetric({"shoulder": (0.0, -75.0, -10.0)})}, pelvis=(85.0, 0.0, 0.0)),
    # Thighs 70 degrees forward of vertical (pelvis 30 - hip 100), shins 20 forward (+ knee 90),
    # feet flat (ankle -20).
    KeyPose("squat", "squatting: thighs near horizontal, knees bent 90 degrees, heels down, torso leaning "
            "forward, arms stretched forward for balance",
            {**symmetric({"hip": (-100.0, 0.0, 0.0), "knee": (90.0, 0.0, 0.0), "ankle": (-20.0, 0.0, 0.0)}),
             **symmetric(ARM_FORWARD)}, pelvis=(30.0, 0.0, 0.0)),
    KeyPose("knee_up", "standing on the left leg, the right knee raised to hip height (thigh horizontal, "
            "shin hanging down)",
            side("right", {"hip": (-90.0, 0.0, 0.0), "knee": (90.0, 0.0, 0.0)}) | symmetric(ARM_A)),
    # Pelvis leaning back 10: the right leg is 75 degrees forward of vertical, the left hip's 10
    # keeps the standing leg upright.
    KeyPose("kick", "kicking forward: the straight right leg swung forward and up, leaning back a little "
            "on the left leg",
            side("right", {"hip": (-65.0, 0.0, 0.0)}) | side("left", {"hip": (10.0, 0.0, 0.0)}) | symmetric(ARM_A),
            pelvis=(-10.0, 0.0, 0.0)),
    KeyPose("lunge", "a forward lunge: the right foot forward with its knee bent 90 degrees, the left leg "
            "behind with its knee low, torso upright, hands on the hips",
            side("right", {"hip": (-85.0, 0.0, 0.0), "knee": (85.0, 0.0, 0.0)})
            | side("left", {"hip": (20.0, 0.0, 0.0), "knee": (80.0, 0.0, 0.0), "ankle": (30.0, 0.0, 0.0)})
            | symmetric(ARM_ON_HIP)),
    # Pelvis leaning back 10 and hips bent 80: legs horizontal.
    KeyPose("sit_on_ground", "sitting on the ground, legs stretched out in front, torso leaning back a "
            "little, hands on the ground beside the hips",
            {**symmetric({"hip": (-80.0, 0.0, 0.0)}), **symmetric({"shoulder": (0.0, 10.0, -80.0)})},
            pelvis=(-10.0, 0.0, 0.0)),
)}

KEY_POSE_NAMES: tuple[str, ...] = tuple(KEY_POSES)
"""Every key pose's name, in the order of the evaluation set and the contact sheet."""


def key_pose_angles(pose: KeyPose) -> tuple[np.ndarray, np.ndarray]:
    """Axis-angle ``root_orient (1, 3)`` and ``body_pose (1, 21, 3)`` of a key pose (not yet canonical)."""
    euler = np.zeros((1 + NUM_BODY_JOINTS, 3))
    euler[0] = pose.pelvis
    for name, angles in pose.joints.items():
        index = joint_index(name)
        if not 1 <= index <= NUM_BODY_JOINTS:
            raise ValueError(f"key pose {pose.name!r}: {name!r} is not an SMPL body joint (1..{NUM_BODY_JOINTS})")
        euler[index] = angles
    rotvec = matrix_to_axis_angle(euler_to_matrix(np.radians(euler), "xyz"))
    return rotvec[None, 0], rotvec[None, 1:]


def key_pose(name: str) -> PoseSequence:
    """The key pose ``name`` as one canonical frame (sequence ``key/NAME``, feet on the ground).

    Raises KeyError listing the names when there is no such pose.
    """
    if name not in KEY_POSES:
        raise KeyError(f"unknown key pose {name!r}; expected one of {', '.join(KEY_POSE_NAMES)}")
    root_orient, body_pose = key_pose_angles(KEY_POSES[name])
    seq = PoseSequence(root_orient, body_pose, np.zeros((1, 3)), source=SOURCE, sequence=f"{SOURCE}/{name}", fps=FPS)
    return canonicalize(seq, up="y")


def key_poses(names: Sequence[str] = KEY_POSE_NAMES) -> list[PoseSequence]:
    """The key poses ``names`` (default all, in ``KEY_POSE_NAMES`` order), one canonical frame each."""
    return [key_pose(name) for name in names]


def main(argv: list[str] | None = None) -> None:
    """Command line: list the key poses, one ``name: meaning`` a line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.parse_args(argv)
    for name in KEY_POSE_NAMES:
        print(f"{name}: {KEY_POSES[name].meaning}")


if __name__ == "__main__":
    main()
