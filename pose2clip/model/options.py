"""Options of ``fit`` (kept apart so the command line can read defaults without importing Lightning)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class FitOptions:
    """Training options (defaults: DESIGN section 1).

    Attributes:
        encoding: pose encoding name.
        hidden: hidden layer widths.
        activation: "gelu" or "relu".
        clusters: number of k-means++ clusters (clamped to the number of training poses).
        max_epochs: training epochs.
        epoch_length: samples drawn per epoch (default: the number of training poses).
        batch_size, lr, warmup_fraction: Adam batch size, learning rate, warm-up share of steps.
        loss: "mse" (to the raw features) or "cosine".
        target: "features_mean" or "features" (a random view per sample).
        devices, accelerator, strategy: Lightning's; several devices use DDP.
        num_workers: DataLoader worker processes (each opens its own shard handles).
        memory_budget_gib: targets are loaded whole when they fit, else streamed.
        eval_poses: held-out poses for retrieval and the baseline comparison.
        seed: seed of everything (weights, clustering, sampling).
        progress_bar: show Lightning's progress bar.
        threads: torch CPU threads (None leaves torch's default).
    """

    encoding: str = "smpl24_euler_height"
    hidden: list[int] = field(default_factory=lambda: [256, 1024])
    activation: str = "gelu"
    clusters: int = 500
    max_epochs: int = 20
    epoch_length: int | None = None
    batch_size: int = 512
    lr: float = 1e-4
    warmup_fraction: float = 0.1
    loss: str = "mse"
    target: str = "features_mean"
    devices: int | str = "auto"
    accelerator: str = "auto"
    strategy: str = "auto"
    num_workers: int = 0
    memory_budget_gib: float = 4.0
    eval_poses: int = 1000
    seed: int = 0
    progress_bar: bool = True
    threads: int | None = None
