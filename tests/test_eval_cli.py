"""`pose2clip eval` end to end: a subset of the shipped evaluation set, a ratings CSV written
here, a small random-weight CLIP, every method (a Pose2CLIP checkpoint distilled from that
CLIP included), the report files read back; and its errors."""

import csv
import importlib.util
import json

import numpy as np
import pytest

from pose2clip.cli import main
from pose2clip.eval.evalset import load_texts, shipped_eval_set, write_eval_poses, write_texts
from pose2clip.formats.posefile import load_pose_file

TINY = {
    "embed_dim": 32,
    "vision_cfg": {"image_size": 224, "layers": 1, "width": 64, "head_width": 32, "patch_size": 32},
    "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1},
}
POSES, TEXTS = 5, 3
HAS_MEDIAPIPE = importlib.util.find_spec("mediapipe") is not None


@pytest.fixture(scope="module")
def evalset(tmp_path_factory):
    """A subset of the shipped set (5 poses, 3 texts), two raters' ratings, the tiny CLIP and a checkpoint."""
    import torch

    from pose2clip.model.config import Pose2CLIPConfig
    from pose2clip.model.network import Pose2CLIP

    root = tmp_path_factory.mktemp("evalset")
    poses_file, texts_file = shipped_eval_set()
    sequences = load_pose_file(poses_file)[:POSES]
    poses = write_eval_poses(root / "poses.npz", [s.sequence for s in sequences], sequences)
    shipped = load_texts(texts_file)
    texts = write_texts(root / "texts.csv", shipped.ids[:TEXTS], shipped.texts[:TEXTS], shipped.groups[:TEXTS])
    rng = np.random.default_rng(0)
    ratings = root / "ratings.csv"
    with open(ratings, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["rater", "pose_id", "text_id", "score"])
        for rater in ("r1", "r2"):
            for seq in sequences:
                for text_id in shipped.ids[:TEXTS]:
                    writer.writerow([rater, seq.sequence, text_id, f"{rng.random():.3f}"])
    config = root / "eval-cli-tiny-clip.json"
    config.write_text(json.dumps(TINY))
    torch.manual_seed(0)
    Pose2CLIP(Pose2CLIPConfig(hidden=[16], output_dim=32, clip_model=config.stem, clip_pretrained="random",
                              clip_random_seed=0)).save_pretrained(root / "ckpt")
    return {"poses": poses, "texts": texts, "ratings": ratings, "config": config, "ckpt": root / "ckpt",
            "pose_ids": [s.sequence for s in sequences], "text_ids": shipped.ids[:TEXTS]}


def argv(evalset, out, *extra):
    return ["eval", str(evalset["poses"]), str(evalset["texts"]), str(evalset["ratings"]), "-o", str(out),
            "--clip-model", str(evalset["config"]), "--clip-pretrained", "random", "--image-size", "96",
            "--resamples", "200", "--no-progress", "--threads", "1", *extra]


@pytest.mark.heavy
def test_eval_runs_every_method_and_writes_the_report(evalset, tmp_path, capsys):
    out = tmp_path / "report"
    assert main(argv(evalset, out, "--pose2clip", str(evalset["ckpt"]))) == 0
    printed = capsys.readouterr()
    assert "RANDOM weights" in printed.err  # the renderer's loud warning
    for name in ("sim_render", "image_prompt", "text_prompt", "vlm_rm", "hq_render", "pose2clip"):
        assert name in printed.out
    report = json.loads((out / "report.json").read_text())
    text = json.dumps(report)
    for name in ("sim_render", "image_prompt", "text_prompt", "vlm_rm", "hq_render", "pose2clip"):
        assert f'"{name}"' in text
    assert (out / "report.md").read_text().count("pose2clip") >= 2
    methods = report["methods"]
    for m in methods.values():  # chance, normalised score and rank agreement beside every score
        assert m["chance"]["range"][0] <= m["chance"]["mean"] <= m["chance"]["range"][1]
        assert m["normalized_score"]["interval"][0] <= m["normalized_score"]["interval"][1]
        assert set(m["rank_agreement"]) >= {"spearman", "kendall_tau_b", "preference_accuracy"}
    assert report["ceiling"]["method"] == "split-half" and report["ceiling"]["n_splits"] == 1  # two raters
    ranking = report["ranking"]
    assert ranking["resampling"] == "poses and raters" and len(ranking["pairs"]) == 15  # all 6 x 5 / 2 pairs
    assert sorted(ranking["order"]) == sorted(methods)
    for pair in ranking["pairs"]:
        assert (pair["p_value"] < 0.05) == (pair["interval"][0] > 0 or pair["interval"][1] < 0)
    from PIL import Image

    with Image.open(out / "matrices.png") as png:
        assert png.size[0] > 200 and png.size[1] > 100
    run = report["run"]
    assert run["clip"]["clip_pretrained"] == "random" and run["pose2clip_checkpoint"] == str(evalset["ckpt"])
    assert any("one text tower for every method" in n for n in run["notes"])  # the checkpoint's CLIP is the shared one
    assert set(run["seconds"]) == {"sim_render", "image_prompt", "text_prompt", "vlm_rm", "hq_render", "pose2clip"}
    # again into the same folder: refused unless asked
    assert main(argv(evalset, out, "--methods", "sim_render")) == 2
    assert "holds an earlier report" in capsys.readouterr().err
    assert main(argv(evalset, out, "--methods", "sim_render,hq_render", "--overwrite")) == 0


@pytest.mark.parametrize("extra,words", [
    (["--methods", "pose2clip"], "method 'pose2clip' needs a checkpoint: pass --pose2clip CKPT"),
    (["--methods", "sim_render,blender"], "unknown: blender"),
    (["--vlm-rm-alpha", "1.5"], "EvalOptions.vlm_rm_alpha: expected a number in [0, 1], found 1.5"),
    (["--resamples", "10"], "EvalOptions.resamples: expected a number >= 100, found 10"),
    (["--shards", "/no/such/shards"], "--shards /no/such/shards: no such shard directory"),
])
def test_bad_options_are_one_line_and_exit_2(evalset, tmp_path, extra, words, capsys):
    assert main(argv(evalset, tmp_path / "out", *extra)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("pose2clip eval: error: ") and words in err, err


def test_ratings_for_an_unknown_pose_are_refused_before_any_model_is_built(evalset, tmp_path, capsys):
    bad = tmp_path / "ratings.csv"
    bad.write_text(evalset["ratings"].read_text() + f"r1,key/no_such_pose,{evalset['text_ids'][0]},0.5\n")
    assert main(["eval", str(evalset["poses"]), str(evalset["texts"]), str(bad), "-o", str(tmp_path / "o"),
                 "--clip-model", "no-such-model-would-fail-later"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(bad) in err and "key/no_such_pose" in err, err


def test_the_simulator_joints_are_the_realism_probes_joints_in_its_order():
    from pose2clip.eval.realism import PROBE_JOINTS
    from pose2clip.humanoid.body import JOINT_BODIES

    assert tuple(JOINT_BODIES) == PROBE_JOINTS


@pytest.mark.skipif(HAS_MEDIAPIPE, reason="the realism extra is installed: the probe runs instead")
def test_realism_without_the_extra_says_how_to_install_it(evalset, tmp_path, capsys):
    assert main(argv(evalset, tmp_path / "out", "--methods", "sim_render", "--realism")) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--realism:" in err and "pose2clip[realism]" in err, err
    assert not (tmp_path / "out" / "report.json").exists()


@pytest.mark.heavy
@pytest.mark.skipif(not HAS_MEDIAPIPE, reason="needs the realism extra (MediaPipe)")
def test_realism_figures_reach_the_report(evalset, tmp_path):
    out = tmp_path / "out"
    assert main(argv(evalset, out, "--methods", "sim_render,image_prompt,hq_render", "--realism")) == 0
    realism = json.loads((out / "report.json").read_text())["realism"]
    assert set(realism) >= {"sim_render", "image_prompt", "hq_render"}
    assert len(realism["hq_render"]["views"]) == 5


@pytest.mark.heavy
def test_eval_runs_on_a_checkpoint_imported_from_an_authors_file(evalset, tmp_path, capsys):
    """`pose2clip import-reference` on a file written the GROVE authors' way, then `pose2clip eval --pose2clip`."""
    from reference_files import relocate, write_reference_files

    write_reference_files(tmp_path, [{"path": str(tmp_path / "model.pth"), "input": 73, "hidden": [16, 16],
                                      "output": 32, "seed": 0}])
    ckpt = tmp_path / "imported"
    assert main(["import-reference", str(relocate(tmp_path / "model.pth")), "-o", str(ckpt), "--clip-model",
                 evalset["config"].stem, "--clip-pretrained", "random", "--clip-random-seed", "0"]) == 0
    out = tmp_path / "report"
    assert main(argv(evalset, out, "--methods", "pose2clip", "--pose2clip", str(ckpt))) == 0
    capsys.readouterr()
    report = json.loads((out / "report.json").read_text())
    assert report["run"]["pose2clip_checkpoint"] == str(ckpt)
    assert any("one text tower for every method" in n for n in report["run"]["notes"])
    from pose2clip.model.network import Pose2CLIP

    sequences = load_pose_file(evalset["poses"])
    poses = {k: np.concatenate([getattr(s, k) for s in sequences]) for k in ("root_orient", "body_pose", "transl")}
    model = Pose2CLIP.from_pretrained(ckpt)
    assert model.config.encoding == "grove_smpl24_euler_height"
    assert [s.sequence for s in sequences] == report["pose_ids"]
    direct = model.similarity(poses, [t["text"] for t in report["texts"]]).numpy()
    assert np.allclose(report["methods"]["pose2clip"]["matrix"], direct, atol=1e-5)
