"""The synthetic teachers: the kernel teacher's cosine is the documented kernel of body-point distances."""

import numpy as np
import pytest

from pose2clip.formats.shard_verify import verify_shards
from pose2clip.formats.shards import read_index
from pose2clip.skeleton import SMPL_JOINT_NAMES, forward_kinematics
from pose2clip.testing.generator import random_motion
from pose2clip.testing.synthetic import KERNEL_SCALE, checkpoint_features, synthetic_features, write_synthetic_shards


def _unit_cosines(features: np.ndarray) -> np.ndarray:
    """Cosines (N, N) of the views' mean unit features (N, V, D), as Pose2CLIP's targets pool them."""
    f = features.astype(np.float64)
    f /= np.linalg.norm(f, axis=-1, keepdims=True)
    f = f.mean(axis=1)
    f /= np.linalg.norm(f, axis=-1, keepdims=True)
    return f @ f.T


def _body_points(root_orient: np.ndarray, body_pose: np.ndarray) -> np.ndarray:
    """The joints and the points 10 cm along each joint frame's x and z axes, relative to the pelvis (N, 72, 3)."""
    pos, rot = forward_kinematics(root_orient, body_pose)
    rel = pos - pos[:, :1]
    return np.concatenate([rel, rel + 0.1 * rot[..., 0], rel + 0.1 * rot[..., 2]], axis=1)


def test_the_kernel_teachers_pooled_cosine_is_the_gaussian_kernel_of_body_point_distances():
    motion = random_motion(60, seed=3)
    root, body = motion.root_orient[::6], motion.body_pose[::6]  # 10 poses, 0.2 s apart: near and far pairs
    features = synthetic_features(root, body, np.zeros(len(root)), dim=12_000, teacher="kernel")  # five views
    points = _body_points(root, body).reshape(len(root), -1)
    d2 = ((points[:, None] - points[None]) ** 2).sum(-1)
    kernel = np.exp(-d2 / (2 * KERNEL_SCALE**2))
    cosines = _unit_cosines(features)
    # random Fourier features: error ~ 1/sqrt(2 * 12000); the views' own features: no cross-view terms
    assert np.abs(cosines - kernel).max() < 0.04
    assert kernel.min() < 0.6  # the pairs span the kernel's range, not only its top
    # different views of one pose are different features (the body turned), its pooled feature one
    turned = synthetic_features(root[:1], body[:1], np.zeros(1), dim=512, teacher="kernel")
    assert _unit_cosines(turned.transpose(1, 0, 2))[0, 1:].max() < 0.9


def test_the_kernel_teacher_sees_a_limbs_twist_about_its_bone_which_the_smooth_one_barely_does():
    root, body = np.zeros((2, 3)), np.zeros((2, 21, 3))  # SMPL's T pose, and ...
    t_pose, _ = forward_kinematics(root[:1], body[:1])
    shoulder, elbow = SMPL_JOINT_NAMES.index("right_shoulder"), SMPL_JOINT_NAMES.index("right_elbow")
    bone = t_pose[0, elbow] - t_pose[0, shoulder]
    body[1, shoulder - 1] = np.pi / 2 * bone / np.linalg.norm(bone)  # ... its right arm turned 90 degrees about its bone
    pos, _ = forward_kinematics(root, body)
    assert np.abs(pos[1] - pos[0]).max() < 0.04  # the joints barely move: the hand by 4 cm, the rest not
    smooth = _unit_cosines(synthetic_features(root, body, np.ones(2), dim=512))[0, 1]
    kernel = _unit_cosines(synthetic_features(root, body, np.ones(2), dim=512, teacher="kernel"))[0, 1]
    assert 1 - kernel > 10 * (1 - smooth)
    assert kernel < 0.99


def test_kernel_teacher_shards_verify_and_name_their_teacher(tmp_path):
    for teacher in ("smooth", "kernel"):
        shards = write_synthetic_shards(tmp_path / teacher, sequences=3, frames=5, dim=16, teacher=teacher,
                                        attrs={"views": 5, "feature_dim": 16})
        assert verify_shards(shards) == []
        assert read_index(shards)["attrs"]["clip_model"] == f"synthetic-{teacher}"
    with pytest.raises(ValueError, match="teacher: expected one of \\('smooth', 'kernel'\\) or a Pose2CLIP checkpoint "
                                         "directory, found 'sharp'"):
        write_synthetic_shards(tmp_path / "bad", sequences=1, frames=2, dim=4, teacher="sharp")


def test_a_checkpoint_teacher_gives_the_checkpoints_predictions_of_the_turned_poses(tmp_path):
    import torch
    from scipy.spatial.transform import Rotation

    from pose2clip.formats.canonical import root_height
    from pose2clip.model.config import Pose2CLIPConfig
    from pose2clip.model.encodings import encode_poses
    from pose2clip.model.network import Pose2CLIP

    torch.manual_seed(0)
    config = Pose2CLIPConfig(encoding="grove_smpl24_euler_height", hidden=[16], output_dim=8, activation="relu",
                             clip_model="ViT-B-32", clip_pretrained="file:teacher.pt")
    Pose2CLIP(config).save_pretrained(tmp_path / "teacher")
    model = Pose2CLIP.from_pretrained(tmp_path / "teacher")
    motion = random_motion(6, seed=1)
    height = root_height(motion.transl)
    features = checkpoint_features(motion.root_orient, motion.body_pose, height, tmp_path / "teacher", (0.0, 90.0))
    assert features.shape == (6, 2, 8) and features.dtype == np.float32
    turned = (Rotation.from_euler("y", 90, degrees=True) * Rotation.from_rotvec(motion.root_orient)).as_rotvec()
    for view, root in ((0, motion.root_orient), (1, turned)):
        x = encode_poses({"root_orient": root, "body_pose": motion.body_pose, "root_height": height},
                         config.encoding)
        with torch.no_grad():
            assert np.allclose(features[:, view], model(torch.from_numpy(x)).numpy(), atol=1e-6)
    assert np.abs(features[:, 0] - features[:, 1]).max() > 1e-3  # the root's heading reaches a grove_* model
    shards = write_synthetic_shards(tmp_path / "shards", sequences=3, frames=4, dim=8,
                                    teacher=str(tmp_path / "teacher"), attrs={"views": 5, "feature_dim": 8})
    assert verify_shards(shards) == []
    attrs = read_index(shards)["attrs"]
    assert attrs["clip_model"] == "ViT-B-32" and attrs["clip_pretrained"] == "file:teacher.pt"
