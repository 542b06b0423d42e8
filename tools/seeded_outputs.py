"""Seeded outputs of the whole path, recorded once and compared after a change that must not change behaviour.

    python tools/seeded_outputs.py record  [--out tests/fixtures/seeded_outputs.json] [--parts P ...]
    python tools/seeded_outputs.py compare [--fixture tests/fixtures/seeded_outputs.json] [--parts P ...]

Each part runs a small seeded piece of the project through its public face (the encodings, the humanoid15 body
map, every embodiment's C-MuJoCo rollout, ``grove train`` on the C backend, the device loop and the two R_V
kinds, ``pose2clip eval`` with every method) and gives named arrays. The fixture keeps, per array, its shape,
dtype, the sha256 of its bytes (bit for bit) and a few statistics (what ``tests/test_seeded_outputs.py`` compares
within a tolerance, since another CPU may round differently). ``compare`` prints, per part, whether every array is
bit-identical, and exits 1 when one is not.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "tests" / "fixtures" / "seeded_outputs.json"
#: A real open_clip CLIP of about 0.1 M parameters whose input size is the render size used below (96).
TINY_CLIP = {
    "embed_dim": 32,
    "vision_cfg": {"image_size": 96, "layers": 1, "width": 64, "head_width": 32, "patch_size": 32},
    "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1},
}
TINY_CLIP_NAME = "seeded-outputs-tiny-clip"
#: progress.csv columns that measure the machine, not the run.
TIMING_COLUMNS = ("time", "sps", "per_s", "seconds", "wall")

Arrays = dict[str, np.ndarray]


def _tiny_clip(work: Path) -> Path:
    """The tiny CLIP's config file, registered with open_clip under :data:`TINY_CLIP_NAME`."""
    import open_clip

    path = work / f"{TINY_CLIP_NAME}.json"
    if not path.exists():
        path.write_text(json.dumps(TINY_CLIP))
        open_clip.add_model_config(path)
    return path


def _checkpoint(work: Path, encoding: str = "amp15_euler") -> Path:
    """A seeded random Pose2CLIP whose text tower is the tiny CLIP."""
    import torch

    from pose2clip.model.config import Pose2CLIPConfig
    from pose2clip.model.network import Pose2CLIP

    _tiny_clip(work)
    path = work / f"ckpt-{encoding}"
    if not path.exists():
        torch.manual_seed(0)
        Pose2CLIP(Pose2CLIPConfig(encoding=encoding, hidden=[16, 32], output_dim=32, clip_model=TINY_CLIP_NAME,
                                  clip_pretrained="random", clip_random_seed=0)).save_pretrained(path)
    return path


def encodings(work: Path) -> Arrays:
    """Every pose encoding of twelve seeded random poses."""
    from pose2clip.model.encodings import ENCODINGS, encode_poses
    from pose2clip.testing.generator import random_poses

    poses = random_poses(12, seed=5)
    return {name: encode_poses(poses, name) for name in sorted(ENCODINGS)}


def body_map(work: Path) -> Arrays:
    """Canonical poses to humanoid15 qpos, and the humanoid's state back to poses and encodings."""
    import torch

    from grove_rl.envs.humanoid15 import body_state_to_poses, canonical_to_qpos, encode_body_state
    from grove_rl.factory import make_vector_env
    from pose2clip.model.encodings import ENCODINGS
    from pose2clip.testing.generator import random_poses

    shown = canonical_to_qpos(random_poses(6, seed=6))
    env = make_vector_env("humanoid15", 6, nthread=0)
    env.reset(seed=0)
    for row in range(6):
        env.set_state(row, shown.qpos[row])
    state = env.body_state()
    back = body_state_to_poses(state)
    with torch.no_grad():
        encoded = {f"encode_body_state/{name}": encode_body_state(state, name).numpy()
                   for name in sorted(ENCODINGS)}
    return {"qpos": np.asarray(shown.qpos), "root_orient": back.root_orient, "body_pose": back.body_pose,
            "pos": state.pos.numpy(), "quat": state.quat.numpy(), **encoded}


def rollouts(work: Path) -> Arrays:
    """Every embodiment on the C backend: two envs, eight steps of seeded random actions."""
    from grove_rl.envs.embodiments import EMBODIMENTS
    from grove_rl.factory import make_vector_env

    out: Arrays = {}
    for name in sorted(EMBODIMENTS):
        env = make_vector_env(name, 2, nthread=0)
        obs, _ = env.reset(seed=0)
        rng = np.random.default_rng(1)
        observations, rewards, ends = [obs], [], []
        for _ in range(8):
            obs, reward, terminated, truncated, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
            observations.append(obs)
            rewards.append(reward)
            ends.append(np.stack([terminated, truncated]))
        out[f"{name}/obs"] = np.stack(observations)
        out[f"{name}/reward"] = np.stack(rewards)
        out[f"{name}/ends"] = np.stack(ends).astype(np.int8)
        out[f"{name}/pos"] = env.body_state().pos.numpy()
    return out


def _progress(run_dir: Path) -> Arrays:
    """The numeric, machine-independent columns of a run's ``progress.csv``."""
    with open(run_dir / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    columns = [c for c in rows[0] if not any(t in c for t in TIMING_COLUMNS)]
    return {column: np.array([float(row[column]) for row in rows]) for column in columns}


def _grove_train(work: Path, name: str, *flags: str) -> Arrays:
    from grove_rl.cli import main

    run_dir = work / name
    code = main(["train", *flags, "--seed", "0", "--no-progress", "-o", str(run_dir)])
    if code != 0:
        raise RuntimeError(f"grove train {' '.join(flags)} exited {code}")
    return _progress(run_dir)


SMALL_PPO = ("--num-envs", "4", "--num-steps", "16", "--update-epochs", "2", "--num-minibatches", "2")


def ppo(work: Path) -> Arrays:
    """``grove train`` on the C backend: cartpole and ant, expert reward, three updates each."""
    return {f"{env}/{k}": v for env in ("cartpole", "ant")
            for k, v in _grove_train(work, f"ppo-{env}", "--env", env, "--reward", "expert",
                                     "--total-steps", "192", *SMALL_PPO).items()}


def device_loop(work: Path) -> Arrays:
    """``grove train`` on the device loop (MuJoCo Warp, its CPU device here): cartpole, three updates."""
    return _grove_train(work, "ppo-warp-cartpole", "--env", "cartpole", "--reward", "expert", "--physics", "warp",
                        "--total-steps", "192", *SMALL_PPO)


def semantic(work: Path) -> Arrays:
    """``grove train --reward semantic`` on humanoid15: R_V from a Pose2CLIP checkpoint, and render + CLIP."""
    checkpoint = _checkpoint(work)
    common = ("--env", "humanoid15", "--reward", "semantic", "--instruction", "raise both arms",
              "--total-steps", "128", *SMALL_PPO)
    pose2clip = _grove_train(work, "rv-pose2clip", *common, "--pose2clip", str(checkpoint))
    render = _grove_train(work, "rv-render", *common, "--rv", "render", "--clip-model", TINY_CLIP_NAME,
                          "--clip-pretrained", "random", "--render-size", "96")
    return {**{f"pose2clip/{k}": v for k, v in pose2clip.items()}, **{f"render/{k}": v for k, v in render.items()}}


def evaluation(work: Path) -> Arrays:
    """``pose2clip eval`` with every method on five shipped poses, three texts and two seeded raters."""
    from pose2clip.cli import main
    from pose2clip.eval.evalset import load_texts, shipped_eval_set, write_eval_poses, write_texts
    from pose2clip.formats.posefile import load_pose_file

    config = _tiny_clip(work)
    poses_file, texts_file = shipped_eval_set()
    sequences = load_pose_file(poses_file)[:5]
    poses = write_eval_poses(work / "poses.npz", [s.sequence for s in sequences], sequences)
    shipped = load_texts(texts_file)
    texts = write_texts(work / "texts.csv", shipped.ids[:3], shipped.texts[:3], shipped.groups[:3])
    rng = np.random.default_rng(0)
    ratings = work / "ratings.csv"
    with open(ratings, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["rater", "pose_id", "text_id", "score"])
        for rater in ("r1", "r2"):
            for seq in sequences:
                for text_id in shipped.ids[:3]:
                    writer.writerow([rater, seq.sequence, text_id, f"{rng.random():.3f}"])
    out = work / "report"
    code = main(["eval", str(poses), str(texts), str(ratings), "-o", str(out), "--clip-model", str(config),
                 "--clip-pretrained", "random", "--image-size", "96", "--resamples", "200", "--no-progress",
                 "--threads", "1", "--pose2clip", str(_checkpoint(work))])
    if code != 0:
        raise RuntimeError(f"pose2clip eval exited {code}")
    report = json.loads((out / "report.json").read_text())
    arrays: Arrays = {}
    entries = {**{f"methods/{m}": e for m, e in report["methods"].items()},
               **{k: v for k, v in report.items() if k != "methods"}}
    for name, entry in sorted(entries.items()):  # per entry: its numbers in key order, and the keys themselves
        numbers = {k: v for k, v in _numbers(entry).items() if not any(t in k for t in TIMING_COLUMNS)}
        if not numbers:
            continue
        arrays[f"{name}/values"] = np.array([numbers[k] for k in sorted(numbers)], dtype=np.float64)
        arrays[f"{name}/keys"] = np.frombuffer("\n".join(sorted(numbers)).encode(), dtype=np.uint8)
    return arrays


def _numbers(entry: object, prefix: str = "") -> dict[str, float]:
    """The numbers of a report entry, flattened to ``a/b/0`` keys."""
    if isinstance(entry, dict):
        return {k: v for key, value in entry.items() for k, v in _numbers(value, f"{prefix}{key}/").items()}
    if isinstance(entry, list):
        return {k: v for i, value in enumerate(entry) for k, v in _numbers(value, f"{prefix}{i}/").items()}
    if isinstance(entry, bool) or not isinstance(entry, (int, float)):
        return {}
    return {prefix.rstrip("/"): float(entry)}


def render(work: Path) -> Arrays:
    """``pose2clip data build`` of the sample manifest, then ``pose2clip render`` of its first six poses: five
    mannequin views each through OSMesa, encoded by the tiny CLIP at its input size."""
    import h5py

    from pose2clip.cli import main

    _tiny_clip(work)
    store, shards = work / "sample.h5", work / "shards"
    if main(["data", "build", str(ROOT / "datasets" / "manifests" / "sample.toml"), "-o", str(store),
             "--no-progress"]) != 0:
        raise RuntimeError("pose2clip data build of the sample manifest failed")
    if main(["render", str(store), "-o", str(shards), "--clip-model", TINY_CLIP_NAME,
             "--clip-pretrained", "random", "--image-size", "96", "--limit", "6", "--shard-size", "3",
             "--workers", "1", "--no-progress"]) != 0:
        raise RuntimeError("pose2clip render failed")
    arrays: Arrays = {}
    for shard in sorted(shards.glob("*.h5")):
        with h5py.File(shard, "r") as f:
            f.visititems(lambda name, item: arrays.__setitem__(f"{shard.stem}/{name}", item[()])
                         if isinstance(item, h5py.Dataset) and item.dtype.kind in "fiub" else None)
    return arrays


PARTS: dict[str, Callable[[Path], Arrays]] = {
    "render": render, "encodings": encodings, "body_map": body_map, "rollouts": rollouts, "ppo": ppo, "device_loop": device_loop,
    "semantic": semantic, "evaluation": evaluation,
}


def summarize(array: np.ndarray) -> dict:
    """Shape, dtype, the sha256 of the bytes and statistics of one array."""
    array = np.ascontiguousarray(array)
    values = array.astype(np.float64).ravel()
    finite = values[np.isfinite(values)]
    return {"shape": list(array.shape), "dtype": str(array.dtype), "sha256": hashlib.sha256(array.tobytes()).hexdigest(),
            "sum": float(finite.sum()), "abs_sum": float(np.abs(finite).sum()), "first": values[:4].tolist(),
            "nonfinite": int(values.size - finite.size)}


def run_parts(names: list[str]) -> dict[str, dict[str, dict]]:
    """Each named part's arrays, summarized; the parts run in one scratch folder."""
    from pose2clip.gl import prepare_gl

    prepare_gl("osmesa")  # headless, as the `grove` command chooses, before any part loads mujoco
    import torch

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory(prefix="seeded-outputs-") as scratch:
        return {name: {key: summarize(value) for key, value in sorted(PARTS[name](Path(scratch)).items())}
                for name in names}


def differences(recorded: dict[str, dict], now: dict[str, dict]) -> list[str]:
    """Arrays of one part that are not bit-identical to the recording, each with what differs."""
    lines = [f"{key}: missing now" for key in recorded if key not in now]
    lines += [f"{key}: new" for key in now if key not in recorded]
    for key in sorted(set(recorded) & set(now)):
        old, new = recorded[key], now[key]
        if old["sha256"] != new["sha256"]:
            what = [f"{field} {old[field]} -> {new[field]}" for field in ("shape", "dtype", "sum", "first")
                    if old[field] != new[field]]
            lines.append(f"{key}: bytes differ ({'; '.join(what) or 'below the statistics shown'})")
    return lines


def main(argv: list[str] | None = None) -> int:
    """``record`` or ``compare``; the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("action", choices=("record", "compare"))
    parser.add_argument("--fixture", type=Path, default=FIXTURE)
    parser.add_argument("--parts", nargs="+", choices=sorted(PARTS), default=list(PARTS))
    args = parser.parse_args(argv)
    now = run_parts(args.parts)
    if args.action == "record":
        recorded = json.loads(args.fixture.read_text()) if args.fixture.exists() else {}
        recorded.update(now)
        args.fixture.parent.mkdir(parents=True, exist_ok=True)
        args.fixture.write_text(json.dumps(recorded, indent=1, sort_keys=True) + "\n")
        print(f"recorded {', '.join(args.parts)} in {args.fixture}")
        return 0
    recorded = json.loads(args.fixture.read_text())
    failed = False
    for name in args.parts:
        lines = differences(recorded.get(name, {}), now[name])
        failed |= bool(lines)
        print(f"{name}: {'bit-identical' if not lines else f'{len(lines)} arrays differ'} ({len(now[name])} arrays)")
        for line in lines:
            print("  " + line)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
