"""A PPO run's directory: refusing or clearing an earlier run, and the per-update log (``progress.csv``, TensorBoard
scalars under ``tb/``, ``reward_terms.jsonl``, the in-memory history)."""

from __future__ import annotations

import csv
import json
import math
import shutil
from collections.abc import Sequence
from pathlib import Path

CSV_FIELDS = (
    "update", "global_step", "wall_s", "steps_per_s", "learning_rate", "policy_loss", "value_loss",
    "entropy", "approx_kl", "clip_fraction", "reward_per_step", "expert_reward_per_step",
    "episodes", "episode_return", "episode_expert_return", "episode_length",
)

RUN_OUTPUTS = ("policy", "summary.json", "progress.csv")  # what a finished or running run leaves behind
#: What a run may also have written, removed when a run is overwritten.
RUN_EXTRAS = ("reward_terms.jsonl", "reward_events.jsonl", "reward_code.py", "rollout_poses")


def check_run_dir(run_dir: Path, overwrite: bool = False) -> None:
    """Refuse (``FileExistsError``) a run directory that holds an earlier run, unless ``overwrite``."""
    earlier = [name for name in RUN_OUTPUTS if (Path(run_dir) / name).exists()]
    if earlier and not overwrite:
        raise FileExistsError(f"{run_dir}: holds an earlier run ({', '.join(earlier)}); "
                              "choose another output directory or pass --overwrite to replace it")


def prepare_run_dir(run_dir: Path, overwrite: bool = False) -> Path:
    """:func:`check_run_dir`, then create ``run_dir`` and remove an overwritten run's :data:`RUN_EXTRAS`."""
    run_dir = Path(run_dir)
    check_run_dir(run_dir, overwrite)
    run_dir.mkdir(parents=True, exist_ok=True)
    for name in RUN_EXTRAS:
        path = run_dir / name
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)
    return run_dir


class RunLog:
    """CSV, TensorBoard and the in-memory history of one run."""

    def __init__(self, run_dir: Path, term_names: Sequence[str] = ()) -> None:
        from torch.utils.tensorboard import SummaryWriter

        self.history: list[dict[str, float]] = []
        self._csv_file = (run_dir / "progress.csv").open("w", newline="")
        self._csv = csv.DictWriter(self._csv_file, fieldnames=(*CSV_FIELDS, *term_names), extrasaction="ignore")
        self._csv.writeheader()
        self._tb = SummaryWriter(str(run_dir / "tb"))
        self._run_dir = run_dir

    def write(self, row: dict[str, float], terms: dict[str, float]) -> None:
        """One update: the CSV row (with the reward's fixed terms), TensorBoard, and every term to JSONL."""
        row = {**row, **terms}
        self.history.append(row)
        self._csv.writerow(row)
        self._csv_file.flush()
        for key, value in row.items():
            if key not in ("update", "global_step") and not math.isnan(value):
                self._tb.add_scalar(f"{'reward' if key in terms else 'train'}/{key}", value, int(row["global_step"]))
        if terms:
            self.append_jsonl("reward_terms.jsonl", {"update": row["update"], "global_step": row["global_step"],
                                                     **{k: (None if math.isnan(v) else v) for k, v in terms.items()}})

    def append_jsonl(self, name: str, record: dict) -> None:
        """Append one JSON record to ``name`` in the run directory."""
        with (self._run_dir / name).open("a") as f:
            f.write(json.dumps(record) + "\n")

    def close(self) -> None:
        """Close the CSV file and the TensorBoard writer."""
        self._csv_file.close()
        self._tb.close()
