"""The evaluation's six methods on a small random-weight open_clip model and real renders
(MuJoCo's humanoid15, the pyrender mannequin), and the pieces they are made of: the red
circle, the robot-subject rewrite, VLM-RM's projection, the shard look-up."""

import json

import numpy as np
import pytest

from pose2clip.clip.factory import unit_rows
from pose2clip.clip.options import ClipOptions
from pose2clip.eval.methods import METHOD_NAMES, MethodParts, build_method, parse_method_names
from pose2clip.eval.methods.clip import SharedClip
from pose2clip.eval.methods.hq import HQRenders
from pose2clip.eval.methods.prompts import (
    RED,
    circle_around,
    draw_red_circle,
    robot_prompt,
    third_person,
    vlm_rm_reward,
)
from pose2clip.eval.methods.sim import SimRenders
from pose2clip.humanoid.views import LOOKAT, project_points, view_azimuths
from pose2clip.render.rig import CAMERA_DISTANCE
from pose2clip.render.views import RenderSpec
from pose2clip.testing.generator import random_poses

TINY = {  # about 0.1 M parameters: a real open_clip CLIP, fast on two cores
    "embed_dim": 32,
    "vision_cfg": {"image_size": 224, "layers": 1, "width": 64, "head_width": 32, "patch_size": 32},
    "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1},
}
SIZE = 96
TEXTS = ["raise both arms", "a person doing a handstand"]


@pytest.fixture(scope="module")
def tiny_config(tmp_path_factory):
    path = tmp_path_factory.mktemp("clip") / "eval-tiny-clip.json"
    path.write_text(json.dumps(TINY))
    return str(path)


@pytest.fixture(scope="module")
def parts(tiny_config):
    import torch

    torch.set_num_threads(1)
    clip = SharedClip(ClipOptions(model=tiny_config, pretrained="random", seed=0))
    sim, hq = SimRenders(SIZE), HQRenders(RenderSpec(image_size=SIZE))
    yield MethodParts(clip, sim, hq)
    sim.close()
    hq.close()


@pytest.fixture(scope="module")
def poses():
    return random_poses(3, seed=4).arrays()


def pooled(clip, images):
    """The expected features: every view encoded, raw features averaged over the five views, unit length."""
    n, v = images.shape[:2]
    raw = clip.image.encode(images.reshape(n * v, *images.shape[2:])).reshape(n, v, -1)
    return raw, unit_rows(raw.mean(axis=1))


# ---- each method end to end -------------------------------------------------------------------

@pytest.mark.parametrize("name", ["sim_render", "image_prompt", "text_prompt", "vlm_rm", "hq_render"])
def test_each_render_method_gives_a_finite_pose_by_text_matrix_of_view_pooled_features(name, parts, poses):
    method = build_method(name, parts)
    matrix = method.similarity(poses, TEXTS)
    assert method.name == name
    assert matrix.shape == (3, 2) and np.isfinite(matrix).all()
    clip = parts.clip
    if name == "hq_render":
        images = parts.hq.images(poses)
    elif name == "image_prompt":
        images = method.images(poses)
    else:
        images = parts.sim.images(poses)
    assert images.shape == (3, 5, SIZE, SIZE, 3)
    raw, features = pooled(clip, images)
    assert not np.allclose(raw[:, 0], raw[:, 2])  # the views differ, so the pooling is over real views
    texts = [robot_prompt(t) for t in TEXTS] if name in ("text_prompt", "vlm_rm") else TEXTS  # vlm_rm: robot goals
    if name == "vlm_rm":
        t = clip.encode_texts([*texts, "a humanoid robot"])
        expected = vlm_rm_reward(features, t[:2], t[2], 0.5)
    else:
        expected = features @ clip.encode_texts(texts).T
    assert np.allclose(matrix, expected, atol=1e-5)
    front_only = unit_rows(raw[:, 0]) @ clip.encode_texts(texts).T
    if name != "vlm_rm":
        assert not np.allclose(matrix, front_only, atol=1e-4)  # pooled, not one view
        assert np.abs(matrix).max() <= 1 + 1e-5


def test_vlm_rm_goal_as_given_or_with_the_robot_subject(parts, poses):
    from pose2clip.eval.methods.render_clip import VlmRm

    clip = parts.clip
    features = pooled(clip, parts.sim.images(poses))[1]
    raw = clip.encode_texts([*TEXTS, "a humanoid robot"])
    as_given = VlmRm(clip, parts.sim, alpha=1.0, robot_goal=False).similarity(poses, TEXTS)
    assert np.allclose(as_given, vlm_rm_reward(features, raw[:2], raw[2], 1.0), atol=1e-5)
    assert not np.allclose(as_given, VlmRm(clip, parts.sim, alpha=1.0).similarity(poses, TEXTS), atol=1e-4)


def test_the_simulator_render_is_made_once_for_the_four_simulator_methods(parts, poses):
    first = parts.sim.images(poses)
    for name in ("sim_render", "text_prompt", "vlm_rm"):
        build_method(name, parts).similarity(poses, TEXTS)
    assert parts.sim.images(poses) is first  # cached per pose batch, not rendered again
    other = random_poses(2, seed=9).arrays()
    assert parts.sim.images(other).shape[0] == 2 and not np.array_equal(parts.sim.images(other)[:, 0], first[:2, 0])


def test_pose2clip_method_shares_the_clip_text_tower_when_the_checkpoint_was_distilled_from_it(parts, poses, tmp_path):
    import torch

    from pose2clip.model.config import Pose2CLIPConfig
    from pose2clip.model.network import Pose2CLIP

    clip = parts.clip
    torch.manual_seed(0)
    for seed, same in ((0, True), (1, False)):
        config = Pose2CLIPConfig(hidden=[16], output_dim=32, clip_model=clip.image.model_name, clip_pretrained="random",
                                 clip_random_seed=seed)
        Pose2CLIP(config).save_pretrained(tmp_path / f"ckpt{seed}")
        method = build_method("pose2clip", MethodParts(clip, checkpoint=tmp_path / f"ckpt{seed}"))
        matrix = method.similarity(poses, TEXTS)
        assert matrix.shape == (3, 2) and np.isfinite(matrix).all()
        assert method.same_clip is same and (method.text_tower is clip.text) is same
        predicted = method.model.encode(poses).numpy()
        text = method.text_tower.encode(TEXTS).numpy()
        assert np.allclose(matrix, predicted @ text.T, atol=1e-6)
        if not same:
            assert "seed 1" in method.note and "not comparable" in method.note
            assert not np.allclose(text, clip.encode_texts(TEXTS))  # another model's texts indeed
    with pytest.raises(ValueError, match="needs a checkpoint: pass --pose2clip CKPT"):
        build_method("pose2clip", MethodParts(clip))


def test_method_names_parse_and_unknown_ones_are_named():
    assert parse_method_names("all") == METHOD_NAMES
    assert parse_method_names("pose2clip, sim_render") == ("sim_render", "pose2clip")  # table order
    with pytest.raises(ValueError, match=r"unknown: blender"):
        parse_method_names("sim_render,blender")
    with pytest.raises(ValueError, match="more than once"):
        parse_method_names("vlm_rm,vlm_rm")
    with pytest.raises(ValueError, match="expected a comma-separated list"):
        parse_method_names(" , ")


# ---- the simulator camera and the red circle --------------------------------------------------

def geom_ids(sim, qpos):
    """(N, 5, H, W) the geom MuJoCo's segmentation render shows at each pixel (-1: none) of configurations (N, nq)."""
    import mujoco

    model, data = sim.model, mujoco.MjData(sim.model)
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:], camera.distance, camera.elevation = LOOKAT, CAMERA_DISTANCE, 0.0
    renderer = mujoco.Renderer(model, sim.image_size, sim.image_size)
    renderer.enable_segmentation_rendering()
    out = []
    try:
        for q in qpos:
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            views = []
            for azimuth in view_azimuths():
                camera.azimuth = azimuth
                renderer.update_scene(data, camera)
                seg = renderer.render()
                views.append(np.where(seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM, seg[..., 0], -1))
            out.append(views)
    finally:
        renderer.close()
    return np.array(out)


def segmentation(sim, poses):
    """(P, 5, H, W) bool: the pixels that show a humanoid geom (not the floor)."""
    from pose2clip.humanoid.body_map import rotations_to_qpos
    from pose2clip.model.encodings import pose_rotations

    ids = geom_ids(sim, rotations_to_qpos(pose_rotations(poses, "amp15", "cpu").numpy()).qpos)
    return (ids >= 0) & (sim.model.geom_bodyid[np.maximum(ids, 0)] > 0)


def test_projection_frames_the_figure_that_mujoco_draws(parts, poses):
    import mujoco

    sim = parts.sim
    masks = segmentation(sim, poses)
    boxes = sim.figure_boxes(poses)
    for mask, box in zip(masks.reshape(-1, SIZE, SIZE), boxes.reshape(-1, 4)):
        ys, xs = np.nonzero(mask)
        assert len(xs) > 50  # the figure is in view
        # every figure pixel inside the projected box (one pixel of rasterisation slack), and the box tight
        assert xs.min() >= box[0] - 1 and xs.max() <= box[2] + 1 and ys.min() >= box[1] - 1 and ys.max() <= box[3] + 1
        tight = (xs.max() - xs.min() + 1) * (ys.max() - ys.min() + 1)
        assert (box[2] - box[0]) * (box[3] - box[1]) < 1.5 * tight
    # the projected centre of the head (standing at rest, front view) lands in the middle of its pixels
    head = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, "head")
    data = mujoco.MjData(sim.model)
    mujoco.mj_kinematics(sim.model, data)
    ys, xs = np.nonzero(geom_ids(sim, sim.model.qpos0[None])[0, 0] == head)
    xy, _ = project_points(data.geom_xpos[head], view_azimuths()[0], sim.fovy_deg, SIZE)
    assert len(xs) > 10 and np.allclose(xy, [xs.mean() + 0.5, ys.mean() + 0.5], atol=0.6)


def test_red_circle_changes_a_ring_around_the_figure_and_leaves_the_figure_untouched(parts, poses):
    sim = parts.sim
    circled = build_method("image_prompt", parts).images(poses)
    images, boxes, masks = sim.images(poses), sim.figure_boxes(poses), segmentation(sim, poses)
    yy, xx = np.mgrid[:SIZE, :SIZE] + 0.5
    for before, after, box, mask in zip(images.reshape(-1, SIZE, SIZE, 3), circled.reshape(-1, SIZE, SIZE, 3),
                                        boxes.reshape(-1, 4), masks.reshape(-1, SIZE, SIZE)):
        changed = (before != after).any(-1)
        assert not changed[mask].any()  # the figure untouched
        cx, cy, r = circle_around(box)
        distance = np.hypot(xx - cx, yy - cy)
        assert changed.sum() > 100
        assert (distance[changed] >= r - 1).all() and (distance[changed] <= r + 3 + 1.5).all()  # only in the ring
        assert (after[changed] == RED).all(-1).mean() > 0.95  # and red
        assert (distance[mask] < r).all()  # the circle goes around the whole figure


def test_red_circle_on_a_plain_image():
    image = np.full((64, 64, 3), 200, np.uint8)
    out = draw_red_circle(image, np.array([24.0, 20.0, 40.0, 44.0]), width=2)
    cx, cy, r = circle_around(np.array([24.0, 20.0, 40.0, 44.0]))
    assert (cx, cy) == (32.0, 32.0) and r == pytest.approx(np.hypot(16, 24) / 2 + 4)
    assert out[32, 32].tolist() == [200, 200, 200] and image[32, 32].tolist() == [200, 200, 200]  # copy, inside kept
    assert out[32, int(32 + r + 1)].tolist() == list(RED)  # on the ring, right of the centre


# ---- the text prompt --------------------------------------------------------------------------

@pytest.mark.parametrize("text,expected", [
    ("raise both arms", "a humanoid robot raises both arms"),
    ("bow at a right angle", "a humanoid robot bows at a right angle"),
    ("walk while sipping water", "a humanoid robot walks while sipping water"),
    ("touch your toes", "a humanoid robot touches its toes"),
    ("carry a box", "a humanoid robot carries a box"),
    ("do a cartwheel", "a humanoid robot does a cartwheel"),
    ("squat, then jump", "a humanoid robot squats, then jumps"),
    ("a person doing a handstand", "a humanoid robot doing a handstand"),
    ("a person putting their hands on their hips", "a humanoid robot putting its hands on its hips"),
    ("Someone is  kneeling", "a humanoid robot is kneeling"),
    ("A T-pose", "a humanoid robot in a T-pose"),
    ("jumping in place", "a humanoid robot jumping in place"),
    ("a humanoid robot waving", "a humanoid robot waving"),
])
def test_text_prompt_rewrite(text, expected):
    assert robot_prompt(text) == expected


def test_third_person():
    assert [third_person(v) for v in ("jump", "touch", "fix", "go", "carry", "play", "have", "kiss")] == [
        "jumps", "touches", "fixes", "goes", "carries", "plays", "has", "kisses"]


# ---- VLM-RM ------------------------------------------------------------------------------------

def test_vlm_rm_against_a_hand_worked_2d_example():
    g, b = np.array([[1.0, 0.0]]), np.array([0.0, 1.0])
    x = np.array([[0.6, 0.8]])
    # v = x - g = (-0.4, 0.8), |v|^2 = 0.8; d = g - b = (1, -1), s = v.d/|d| = -1.2/sqrt(2), s^2 = 0.72
    assert vlm_rm_reward(x, g, b, 0.0)[0, 0] == pytest.approx(0.6)  # 1 - 0.8/2: the cosine of x and g
    assert vlm_rm_reward(x, g, b, 1.0)[0, 0] == pytest.approx(1 - 0.72 / 2)  # only the part along d
    assert vlm_rm_reward(x, g, b, 0.5)[0, 0] == pytest.approx(1 - (0.25 * 0.8 + 0.75 * 0.72) / 2)
    assert vlm_rm_reward(g, g, b, 0.5)[0, 0] == pytest.approx(1.0)  # the goal itself: the highest reward


def test_vlm_rm_equals_the_projection_matrix_formula_and_alpha_1_ignores_the_orthogonal_part():
    rng = np.random.default_rng(0)
    x, g, b = unit_rows(rng.normal(size=(4, 8))), unit_rows(rng.normal(size=(3, 8))), unit_rows(rng.normal(size=8))
    for alpha in (0.0, 0.3, 0.5, 1.0):
        expected = np.empty((4, 3))
        for t in range(3):
            d = (g[t] - b)[:, None]
            P = alpha * d @ d.T / (d.T @ d) + (1 - alpha) * np.eye(8)
            expected[:, t] = 1 - 0.5 * np.linalg.norm((x - g[t]) @ P, axis=1) ** 2
        assert np.allclose(vlm_rm_reward(x, g, b, alpha), expected, atol=1e-6)
    assert np.allclose(vlm_rm_reward(x, g, b, 0.0), x @ g.T, atol=1e-6)  # alpha 0: cosine
    d = unit_rows(g[0] - b)
    other = rng.normal(size=8)
    other -= (other @ d) * d  # orthogonal to the goal-baseline line
    moved = x[:1] + 0.5 * other
    assert vlm_rm_reward(moved, g[:1], b, 1.0)[0, 0] == pytest.approx(vlm_rm_reward(x[:1], g[:1], b, 1.0)[0, 0])
    assert vlm_rm_reward(moved, g[:1], b, 0.5)[0, 0] != pytest.approx(vlm_rm_reward(x[:1], g[:1], b, 0.5)[0, 0])
    assert np.isfinite(vlm_rm_reward(x, b[None], b, 0.5)).all()  # a goal equal to the baseline: no line, no NaN
    with pytest.raises(ValueError, match=r"alpha: expected a number in \[0, 1\], found 1.5"):
        vlm_rm_reward(x, g, b, 1.5)


# ---- hq_render from existing shards ------------------------------------------------------------

def test_hq_render_reads_the_shards_features_for_the_poses_they_hold(parts, tiny_config, tmp_path):
    from pose2clip.formats.store import PoseStore, write_pose_store
    from pose2clip.render.options import RenderOptions
    from pose2clip.render.pipeline import render_pose_store

    store = write_pose_store(tmp_path / "poses.h5", [random_poses(4, seed=11, name="a")], ["train"])
    render_pose_store(store, tmp_path / "shards", RenderOptions(
        clip=ClipOptions(model=tiny_config, pretrained="random", seed=0), workers=0, progress=False,
        render=RenderSpec(image_size=SIZE)))
    with PoseStore(store) as s:
        stored = s.read(np.array([1, 3]))
    new = random_poses(1, seed=12).arrays()
    fields = ("root_orient", "body_pose", "hand_pose", "transl", "betas", "root_height")
    poses = {k: np.concatenate([stored[k], new[k] if k != "root_height" else new["transl"][:, 1]]) for k in fields}
    method = build_method("hq_render", MethodParts(parts.clip, hq=parts.hq, shards=tmp_path / "shards"))
    matrix = method.similarity(poses, TEXTS)
    assert method.from_shards.tolist() == [True, True, False]
    _, rendered = pooled(parts.clip, parts.hq.images(poses))
    assert np.allclose(method.features(poses), rendered, atol=1e-4)  # the shards hold what a new render gives
    assert np.allclose(matrix, rendered @ parts.clip.encode_texts(TEXTS).T, atol=1e-4)
    other = SharedClip(ClipOptions(model=tiny_config, pretrained="random", seed=5))
    with pytest.raises(ValueError, match="the shards' CLIP is not this run's.*seed 0, this run's seed 5"):
        build_method("hq_render", MethodParts(other, hq=parts.hq, shards=tmp_path / "shards")).similarity(poses, TEXTS)
    with pytest.raises(ValueError, match="field 'image_size': expected 64"):
        build_method("hq_render", MethodParts(parts.clip, hq=HQRenders(RenderSpec(image_size=64)),
                                              shards=tmp_path / "shards")).similarity(poses, TEXTS)
