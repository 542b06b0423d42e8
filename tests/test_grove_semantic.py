"""The semantic reward R_V: Pose2CLIP through the body map, the render + CLIP baseline, goal poses, errors."""

from __future__ import annotations

import json

import numpy as np
import open_clip
import pytest
import torch
import torch.nn.functional as F
from humanoid_states import random_hinge_qpos, show

from grove_rl.envs.humanoid15 import body_state_to_poses, canonical_to_qpos, encode_body_state
from grove_rl.factory import make_vector_env
from grove_rl.rewards.semantic import Pose2ClipReward, RenderClipReward, load_goal_pose
from pose2clip.eval.methods.prompts import vlm_rm_reward
from pose2clip.formats.posefile import save_pose_file
from pose2clip.humanoid.body import HUMANOID15_BODIES
from pose2clip.model.config import Pose2CLIPConfig
from pose2clip.model.encodings import EncodingError, encode_poses_torch
from pose2clip.model.network import Pose2CLIP
from pose2clip.render.clip_encoder import ClipImageEncoder
from pose2clip.sources.key_poses import key_pose

torch.set_num_threads(1)

TINY_CLIP = {  # a real open_clip CLIP, small enough for two cores
    "embed_dim": 32,
    "vision_cfg": {"image_size": 64, "layers": 1, "width": 32, "head_width": 16, "patch_size": 16},
    "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1},
}


@pytest.fixture(scope="module")
def tiny_clip(tmp_path_factory):
    path = tmp_path_factory.mktemp("clipcfg") / "grove-test-tiny-clip.json"
    path.write_text(json.dumps(TINY_CLIP))
    open_clip.add_model_config(path)
    return "grove-test-tiny-clip"


def small_model(encoding: str = "amp15_euler", clip_model: str = "ViT-B-32", seed: int = 0) -> Pose2CLIP:
    torch.manual_seed(seed)
    return Pose2CLIP(Pose2CLIPConfig(encoding=encoding, hidden=[64, 128], output_dim=32, clip_model=clip_model,
                                     clip_pretrained="random", clip_random_seed=3))


def exactly_shown_poses(env, n: int, seed: int):
    """Canonical poses the humanoid shows exactly: random hinge angles within their ranges, read back."""
    show(env, random_hinge_qpos(env.model.qpos0, n, seed))
    return body_state_to_poses(env.body_state())


def test_rv_from_the_body_map_equals_rv_of_the_canonical_encoding():
    n = 128
    env = make_vector_env("humanoid15", n)
    env.reset(seed=0)
    poses = exactly_shown_poses(env, n, seed=1)
    fitted = canonical_to_qpos(poses)
    assert fitted.clipped.max() == 0 and fitted.residual.max() < 1e-6  # the humanoid shows them exactly
    for row in range(n):
        env.set_state(row, fitted.qpos[row])
    state = env.body_state()
    canonical = encode_poses_torch(poses, "amp15_euler").reshape(n, 15, 3)
    # An elbow bent past 90 degrees has x = z = +-pi exactly, the sign set by rounding; both sides
    # write it +pi (encodings.unwrap_near_minus_pi), so those poses count too. Euler's outer
    # angles trade at gimbal lock; keep the poses 1 degree away from it, as the body map's test does.
    away = (np.pi / 2 - canonical[:, :, 1].abs()).amin(1) > np.radians(1.0)
    elbows = [HUMANOID15_BODIES.index(b) for b in ("right_lower_arm", "left_lower_arm")]
    past_90 = (np.pi - canonical[:, elbows][..., [0, 2]].abs() < 1e-3).flatten(1).any(1)
    assert away.sum() >= 100 and (away & past_90).sum() >= 50  # measured: 123 and 72
    simulated = encode_body_state(state).reshape(n, 15, 3)
    # the body map's measured agreement is 1.2e-6 rad on random poses; its test holds it to 1e-4 rad
    assert (simulated - canonical)[away].abs().max() < 1e-4

    model = small_model()
    reward = Pose2ClipReward.from_goal_pose(model, load_goal_pose("arms_raised"))
    from_body_map = reward(state, torch.zeros(n, 26))
    from_canonical = model.encode(poses) @ reward.target
    assert from_body_map.shape == (n,)
    # a Pose2CLIP of these widths moves its cosine by well under 1e-5 for 1e-4 rad of input
    assert (from_body_map - from_canonical)[away].abs().max() < 1e-5
    assert from_body_map.std() > 0.01  # the poses differ, and so does the reward
    env.close()


def test_goal_pose_reward_is_highest_at_the_goal_and_batched():
    model = small_model(seed=4)
    goal = load_goal_pose("arms_raised")
    assert goal.sequence == "key/arms_raised" and len(goal) == 1
    reward = Pose2ClipReward.from_goal_pose(model, goal)
    env = make_vector_env("humanoid15_held", 3)
    env.reset(seed=0)
    shown = canonical_to_qpos(goal).qpos[0]
    env.set_state(0, shown)
    env.set_state(2, shown)
    values = reward(env.body_state(), torch.zeros(3, 26))
    assert values[0] == pytest.approx(values[2].item(), abs=1e-6)
    # the target is the goal as the humanoid shows it (shoulders clipped from 180 to 160 degrees): R_V is 1 there
    assert values[0] == pytest.approx(1.0, abs=1e-5) and values[0] > values[1] + 0.05  # row 1: the rest pose
    canonical_target = model.encode(goal)[0]  # the out-of-reach canonical pose's own feature is another target
    assert float(reward.target @ canonical_target) < 1 - 1e-3
    assert reward.label == "pose: key/arms_raised"
    env.close()


def test_instruction_target_is_the_checkpoints_text_feature(tiny_clip):
    model = small_model(clip_model=tiny_clip)
    reward = Pose2ClipReward.from_instruction(model, "raise both arms")
    tower = model.text_tower()
    tokens = open_clip.get_tokenizer(tiny_clip)(["raise both arms"])
    with torch.no_grad():
        expected = F.normalize(tower.model.encode_text(tokens), dim=-1)[0]
    assert torch.allclose(reward.target, expected, atol=1e-6)
    env = make_vector_env("humanoid15", 2)
    env.reset(seed=0)
    state = env.body_state()
    assert torch.allclose(reward(state, torch.zeros(2, 26)), model.encode(encode_body_state(state)) @ expected, atol=1e-6)
    with pytest.raises(ValueError, match="empty"):
        Pose2ClipReward.from_instruction(model, "  ")
    env.close()


def test_wrong_checkpoints_states_and_goal_files_get_one_clear_error(tmp_path):
    model = small_model()
    with pytest.raises(ValueError, match="32-D feature"):
        Pose2ClipReward(model, torch.ones(16))
    with pytest.raises(ValueError, match="finite and non-zero"):
        Pose2ClipReward(model, torch.zeros(32))
    reward = Pose2ClipReward(model, torch.ones(32))
    ant = make_vector_env("ant", 2)
    ant.reset(seed=0)
    with pytest.raises(ValueError, match="humanoid15's bodies"):
        reward(ant.body_state(), torch.zeros(2, 8))
    with pytest.raises(EncodingError, match="unknown pose encoding 'smpl22'"):
        encode_body_state(make_vector_env("humanoid15", 1).body_state(), "smpl22")
    ant.close()
    with pytest.raises(FileNotFoundError, match="neither a key pose .*arms_raised"):
        load_goal_pose(str(tmp_path / "nope.npz"))
    two = tmp_path / "two.npz"
    pose = key_pose("t_pose")
    save_pose_file(two, [pose, key_pose("arms_raised")])
    with pytest.raises(ValueError, match="one frame .* found 2"):
        load_goal_pose(str(two))
    one = tmp_path / "one.npz"
    save_pose_file(one, [pose])
    loaded = load_goal_pose(str(one))
    assert np.allclose(loaded.body_pose, pose.body_pose, atol=1e-6)


def test_render_clip_reward_matches_its_renders_and_vlm_rm_projection(tiny_clip):
    encoder = ClipImageEncoder(tiny_clip, pretrained="random", seed=1, batch_size=16)
    goal = key_pose("arms_raised")
    imitation = RenderClipReward.from_goal_pose("humanoid15_held", goal, encoder, image_size=64)
    env = make_vector_env("humanoid15_held", 2)
    env.reset(seed=0)
    env.set_state(0, canonical_to_qpos(goal).qpos[0])
    state = env.body_state()
    values = imitation(state, torch.zeros(2, 26))
    assert values.shape == (2,) and values[0] == pytest.approx(1.0, abs=1e-5)  # the same render as the target's
    assert values[1] < values[0]
    images = imitation.render(state.qpos.numpy())
    assert images.shape == (2, 5, 64, 64, 3) and images.std() > 1.0
    imitation.close()

    text = RenderClipReward.from_instruction("humanoid15_held", "raise both arms", encoder,
                                             baseline="a humanoid robot", alpha=0.5, image_size=64)
    features = text.render_features(state.qpos.numpy())
    assert np.allclose(np.linalg.norm(features, axis=1), 1.0, atol=1e-6)
    expected = vlm_rm_reward(features, text.target[None], text.baseline, 0.5)[:, 0]
    assert torch.allclose(text(state, torch.zeros(2, 26)), torch.as_tensor(expected), atol=1e-6)
    text.alpha = 0.0  # no projection: 1 - |x - g|^2 / 2 of unit vectors, the plain cosine
    assert torch.allclose(text(state, torch.zeros(2, 26)).double(), torch.as_tensor(features @ text.target), atol=1e-5)
    text.close()
    with pytest.raises(ValueError, match="goal poses are for"):
        RenderClipReward.from_goal_pose("ant", goal, encoder)
    env.close()


@pytest.mark.parametrize("encoding", ["smpl24_euler_height", "smpl24_rot6d_height"])
def test_a_checkpoint_on_smpl24_poses_drives_r_v(encoding):
    """Issue 23: a checkpoint of the SMPL encodings (`make demo` trains smpl24_euler_height) drives R_V through the
    body map: the goal pose shown by the humanoid scores 1, other states less; an instruction target is a cosine."""
    model = small_model(encoding=encoding)
    goal = load_goal_pose("arms_raised")
    reward = Pose2ClipReward.from_goal_pose(model, goal)
    env = make_vector_env("humanoid15", 3)
    env.reset(seed=0)
    env.set_state(0, canonical_to_qpos(goal).qpos[0])
    values = reward(env.body_state(), torch.zeros(3, 26))
    assert values.shape == (3,) and values[0] == pytest.approx(1.0, abs=1e-5) and (values[1:] < values[0] - 1e-4).all()
    text_reward = Pose2ClipReward(model, torch.ones(32))
    cosines = text_reward(env.body_state(), torch.zeros(3, 26))
    assert torch.isfinite(cosines).all() and (cosines.abs() <= 1 + 1e-6).all() and cosines.std() > 0
    env.close()
