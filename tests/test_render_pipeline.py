"""The render-and-encode pipeline end to end: shards, index, resume, refusals, verify, crashes."""

import json
import multiprocessing
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace

import h5py
import numpy as np
import pytest

from pose2clip.cli import main
from pose2clip.clip.options import ClipOptions
from pose2clip.formats.shard_verify import verify_shards
from pose2clip.formats.shards import iter_shards, read_index, write_index, write_shard
from pose2clip.formats.store import write_pose_store
from pose2clip.render.machine import resolve_autocast, this_machine
from pose2clip.render.options import RenderError, RenderOptions, resolve_options
from pose2clip.render.pipeline import render_pose_store
from pose2clip.render.views import RenderSpec
from pose2clip.testing.generator import random_poses

TINY = {
    "embed_dim": 32,
    "vision_cfg": {"image_size": 224, "layers": 1, "width": 64, "head_width": 32, "patch_size": 32},
    "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1},
}


def make_store(path, n=20, seed=0):
    a, b = random_poses(n // 2, seed=seed, name="seq_a"), random_poses(n - n // 2, seed=seed + 1, name="seq_b")
    return write_pose_store(path, [a, b], ["train", "val"])


def options(config, **kw):
    base = dict(clip=ClipOptions(model=str(config), pretrained="random", autocast="none"), workers=0, shard_size=8, progress=False,
                render=RenderSpec(image_size=96))
    return RenderOptions(**(base | kw))


def cli_args(store, out, config, *extra):
    return ["render", str(store), "-o", str(out), "--clip-model", str(config), "--clip-pretrained", "random",
            "--clip-autocast", "none", "--shard-size", "8", "--image-size", "96", "--no-progress", *extra]


def all_rows(directory):
    out = {"pose_row": [], "features": [], "features_mean": [], "split": []}
    for f in iter_shards(directory):
        with f:
            for k in out:
                out[k].append(f[k][...])
    return {k: np.concatenate(v) for k, v in out.items()}


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("render")
    config = root / "tiny-pipeline.json"
    config.write_text(json.dumps(TINY))
    store = make_store(root / "poses.h5")
    reference = root / "reference"
    summary = render_pose_store(store, reference, options(config))
    return {"root": root, "config": config, "store": store, "reference": reference, "summary": summary}


def assert_same_rows(a, b):
    ra, rb = all_rows(a), all_rows(b)
    assert np.array_equal(ra["pose_row"], rb["pose_row"])
    assert len(np.unique(ra["pose_row"])) == len(ra["pose_row"])  # none twice
    assert np.allclose(ra["features"], rb["features"], atol=1e-4)


def test_end_to_end_20_poses_with_workers_then_verify(setup, tmp_path, capsys):
    out, sheets = tmp_path / "shards", tmp_path / "sheets"
    assert main(cli_args(setup["store"], out, setup["config"], "--workers", "1", "--save-images", str(sheets))) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["rows_written"] == 20 and summary["shards_planned"] == 3 and summary["refused"] == 0
    index = read_index(out)
    assert [e["rows"] for e in index["shards"]] == [8, 8, 4]
    rows = all_rows(out)
    assert np.array_equal(rows["pose_row"], np.arange(20))
    assert rows["features"].shape == (20, 5, 32)
    assert np.allclose(rows["features_mean"], rows["features"].mean(axis=1), atol=1e-6)
    assert list(rows["split"][[0, 19]].astype(str)) == ["train", "val"]
    assert not np.allclose(rows["features"][:, 0], rows["features"][:, 4])  # views differ in feature space
    with h5py.File(out / "shard-00000.h5") as f:
        assert f.attrs["clip_model"] == "tiny-pipeline" and f.attrs["clip_pretrained"] == "random"
        assert f.attrs["body"] == "mannequin" and f.attrs["image_size"] == 96
        assert json.loads(f.attrs["view_yaws_deg"]) == [0, 45, 90, 135, 180]
        assert "key" in json.loads(f.attrs["lights"])
    assert len(list(sheets.glob("pose-*.png"))) == 20
    assert_same_rows(out, setup["reference"])  # a worker process renders what this process renders
    assert main(["shards", "verify", str(out)]) == 0


def test_rerun_skips_finished_shards_and_refuses_other_settings(setup):
    again = render_pose_store(setup["store"], setup["reference"], options(setup["config"]))
    assert again["shards_skipped"] == 3 and again["shards_written"] == 0 and again["rows_written"] == 0
    with pytest.raises(RenderError, match="other settings.*image_size"):
        render_pose_store(setup["store"], setup["reference"], options(setup["config"], render=RenderSpec(image_size=64)))


def test_shard_missing_from_index_or_corrupted_is_redone(setup, tmp_path):
    out = tmp_path / "shards"
    shutil.copytree(setup["reference"], out)
    index = read_index(out)
    index["shards"] = index["shards"][:2]  # as if the run died after writing shard 2 but before its index entry
    write_index(out, index)
    with open(out / "shard-00000.h5", "r+b") as f:  # and shard 0 was damaged since
        f.seek(-100, os.SEEK_END)
        f.write(b"\0" * 50)
    summary = render_pose_store(setup["store"], out, options(setup["config"]))
    assert summary["shards_written"] == 2 and summary["shards_skipped"] == 1
    assert verify_shards(out) == []
    assert_same_rows(out, setup["reference"])


def test_bad_poses_are_refused_with_a_report(setup, tmp_path, capsys):
    seq = random_poses(10, seed=9, name="bad")
    seq.body_pose[2, 5, 0] = np.nan
    seq.transl[6] = (3.0, 1.0, 0.0)
    seq.root_orient[7] = (9.0, 0.0, 0.0)
    store = write_pose_store(tmp_path / "bad.h5", [seq], ["train"])
    out = tmp_path / "shards"
    assert main(cli_args(store, out, setup["config"])) == 0
    err = capsys.readouterr().err
    assert "refused 3 poses" in err and "pose row 2 (bad frame 2): NaN/Inf in body_pose" in err
    refused = json.loads((out / "refused.json").read_text())
    assert [(r["pose_row"], r["sequence"], r["frame"]) for r in refused] == [(2, "bad", 2), (6, "bad", 6), (7, "bad", 7)]
    assert "off the vertical axis" in refused[1]["reason"] and "'pelvis'" in refused[2]["reason"]
    assert sorted(all_rows(out)["pose_row"]) == [0, 1, 3, 4, 5, 8, 9]
    assert verify_shards(out) == []


def test_verify_reports_each_problem(setup, tmp_path, capsys):
    out = tmp_path / "shards"
    shutil.copytree(setup["reference"], out)
    with h5py.File(out / "shard-00001.h5") as f:
        rows = {k: f[k][...] for k in f if k not in ("features", "features_mean")}
        features = f["features"][...]
    features[3, 2, 7] = np.inf
    index = read_index(out)
    index["shards"][1] = write_shard(out, 1, rows, features, {})
    (out / "shard-00002.h5").unlink()
    write_index(out, index)
    problems = verify_shards(out)
    assert any("shard-00001.h5" in p and "NaN/Inf" in p and "'features'" in p for p in problems)
    assert any("schema" not in p and "shard-00002.h5" in p and "missing" in p for p in problems)
    with open(out / "shard-00000.h5", "r+b") as f:
        f.seek(2000)
        f.write(b"garbage")
    assert any("shard-00000.h5" in p and "SHA-256" in p for p in verify_shards(out))
    assert main(["shards", "verify", str(out)]) == 1
    assert "problem:" in capsys.readouterr().err
    assert verify_shards(tmp_path / "nothing") and "no shard index" in verify_shards(tmp_path / "nothing")[0]


def test_missing_or_unreadable_store_is_a_clear_error(setup, tmp_path, capsys):
    assert main(cli_args(tmp_path / "absent.h5", tmp_path / "o", setup["config"])) == 2  # a bad input
    err = capsys.readouterr().err
    assert err.startswith("pose2clip render: error: ") and "absent.h5: pose store not found" in err
    assert err.count("\n") == 1 and "Traceback" not in err
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not an hdf5 file")
    assert main(cli_args(junk, tmp_path / "o", setup["config"])) == 2
    err = capsys.readouterr().err
    assert "junk.h5" in err and "an HDF5 pose store" in err and err.count("\n") == 1


def test_dead_render_worker_is_a_clear_error_and_keeps_finished_shards(setup, tmp_path):
    store = make_store(tmp_path / "poses.h5", n=48, seed=3)
    out = tmp_path / "shards"
    caught = []

    def run():
        try:
            render_pose_store(store, out, options(setup["config"], workers=1, shard_size=4, chunk_size=2))
        except RenderError as exc:
            caught.append(exc)

    thread = threading.Thread(target=run)
    thread.start()
    deadline = time.time() + 60
    while not read_index(out)["shards"] and time.time() < deadline:
        time.sleep(0.02)
    for child in multiprocessing.active_children():
        os.kill(child.pid, signal.SIGKILL)
    thread.join(60)
    assert caught and "render worker process died" in str(caught[0])
    problems = verify_shards(out)
    assert len(problems) == 1 and "planned shards finished" in problems[0]  # finished shards intact


def test_full_disk_is_a_clear_error_and_keeps_finished_shards(setup, tmp_path, capsys):
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(disk)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip("a small real disk needs a tmpfs mount (root)")
    try:
        assert main(cli_args(setup["store"], disk / "shards", setup["config"], "--shard-size", "4")) == 1
        err = capsys.readouterr().err
        assert "No space left on device" in err and "finished shards are intact" in err
        problems = verify_shards(disk / "shards")
        assert len(problems) == 1 and "planned shards finished" in problems[0]
        assert not list((disk / "shards").glob("*.tmp"))
    finally:
        subprocess.run(["umount", str(disk)], check=True)


@pytest.mark.heavy
def test_kill_9_mid_run_then_rerun_equals_uninterrupted_run(setup, tmp_path):
    store = make_store(tmp_path / "poses.h5", n=28, seed=5)
    reference = tmp_path / "reference"
    render_pose_store(store, reference, options(setup["config"], shard_size=4))
    out = tmp_path / "shards"
    args = cli_args(store, out, setup["config"], "--workers", "1")
    args[args.index("--shard-size") + 1] = "4"
    proc = subprocess.Popen([sys.executable, "-m", "pose2clip.cli", *args], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "index.json").exists():
        time.sleep(0.01)
    while time.time() < deadline and len(read_index(out)["shards"]) < 2:
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)  # the run and its render worker, like a crash
    proc.wait()
    finished = len(read_index(out)["shards"])
    assert 2 <= finished < 7, "the kill must land in the middle of the run"
    summary = render_pose_store(store, out, options(setup["config"], shard_size=4))
    assert summary["shards_skipped"] == finished and summary["shards_written"] == 7 - finished
    assert not list(out.glob("*.tmp"))
    assert verify_shards(out) == []
    assert_same_rows(out, reference)


@pytest.mark.heavy
def test_ray_backend_on_local_cluster_gives_the_same_rows(setup, tmp_path):
    out = tmp_path / "ray"
    summary = render_pose_store(setup["store"], out, options(setup["config"], backend="ray", workers=2))
    assert summary["shards_written"] == 3
    assert verify_shards(out) == []
    assert_same_rows(out, setup["reference"])


def test_rendered_shards_match_their_pose_store(setup, capsys):
    assert verify_shards(setup["reference"], setup["store"]) == []
    assert main(["shards", "verify", str(setup["reference"])]) == 0  # the store is found next to the shard directory
    captured = capsys.readouterr()
    assert f"recorded in the index: {setup['store']}" in captured.err and "rows match the pose store" in captured.out


@pytest.mark.parametrize(("workers", "autocast"), [
    (1, "none"),
    pytest.param(2, "none", marks=pytest.mark.heavy),
    pytest.param(1, "bf16", marks=pytest.mark.heavy),
    pytest.param(2, "bf16", marks=pytest.mark.heavy),
])
def test_any_worker_count_and_precision_verifies_and_resumes(setup, tmp_path, workers, autocast):
    out = tmp_path / "shards"
    opts = options(setup["config"], workers=workers, limit=12, shard_size=4, chunk_size=3,
                   clip=ClipOptions(model=str(setup["config"]), pretrained="random", autocast=autocast))
    summary = render_pose_store(setup["store"], out, opts)
    assert summary["workers"] == workers and summary["encoder_threads"] >= 1 and summary["clip_autocast"] == autocast
    assert summary["shards_written"] == 3 and verify_shards(out, setup["store"]) == []
    with h5py.File(out / "shard-00000.h5") as f:
        assert f.attrs["clip_autocast"] == autocast and f.attrs["chunk_size"] == 3
    first = all_rows(out)
    fp32 = all_rows(setup["reference"])["features"][:12]
    if autocast == "none":
        assert np.allclose(first["features"], fp32, atol=1e-4)
    else:
        cosine = (first["features"] * fp32).sum(-1) / np.linalg.norm(first["features"], axis=-1) / np.linalg.norm(fp32, axis=-1)
        assert (cosine > 0.98).all() and not np.array_equal(first["features"], fp32)
    index = read_index(out)
    index["shards"] = index["shards"][:1]  # as if the run died after its first shard
    write_index(out, index)
    again = render_pose_store(setup["store"], out, replace(opts, workers=0, encoder_threads=1))  # other counts resume
    assert again["shards_skipped"] == 1 and again["shards_written"] == 2
    assert verify_shards(out, setup["store"]) == []
    resumed = all_rows(out)
    assert np.array_equal(resumed["pose_row"], first["pose_row"])
    assert np.allclose(resumed["features"], first["features"], atol=1e-5)
    other = "bf16" if autocast == "none" else "none"
    with pytest.raises(RenderError, match="other settings.*clip_autocast"):
        render_pose_store(setup["store"], out, replace(opts, clip=replace(opts.clip, autocast=other)))


def test_auto_resolves_for_this_machine_and_records_it(setup, tmp_path):
    out = tmp_path / "auto"
    summary = render_pose_store(setup["store"], out, options(setup["config"], workers="auto", limit=4, shard_size=4))
    machine = this_machine()
    expected = resolve_options(options(setup["config"], workers="auto"), machine, summary["clip_autocast"], "cpu")
    assert (summary["workers"], summary["encoder_threads"], summary["chunk_size"]) == (
        expected.workers, expected.encoder_threads, expected.chunk_size)
    assert summary["clip_autocast"] == resolve_autocast("auto", "cpu", machine.native_bf16)
    with h5py.File(out / "shard-00000.h5") as f:
        assert f.attrs["clip_autocast"] == summary["clip_autocast"] and f.attrs["chunk_size"] == expected.chunk_size
    assert verify_shards(out, setup["store"]) == []
