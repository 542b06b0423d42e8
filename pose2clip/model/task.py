"""The LightningModule that trains Pose2CLIP: loss, schedule, validation figures, best-model saving."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import lightning as L
import torch
import torch.nn.functional as F
from torch.optim.lr_scheduler import CosineAnnealingLR, LinearLR, SequentialLR

from pose2clip.model.metrics import feature_metrics
from pose2clip.model.network import Pose2CLIP

LOSSES = ("mse", "cosine")


def regression_loss(pred: torch.Tensor, target: torch.Tensor, loss: str) -> torch.Tensor:
    """MSE to the raw target features, or 1 - cosine."""
    if loss == "mse":
        return F.mse_loss(pred, target)
    return 1.0 - F.cosine_similarity(pred, target, dim=-1).mean()


class Pose2CLIPTask(L.LightningModule):
    """Train a Pose2CLIP model with Adam and a cosine schedule after a linear warm-up.

    Args:
        model: the network to train.
        eval_inputs, eval_targets: the held-out evaluation subset (encodings, mean features);
            after each validation epoch the model's figures on it are logged as ``val/mse``,
            ``val/cosine``, ``val/top1``, ``val/top5``, next to ``baselines``.
        baselines: the trivial predictors' figures on the same subset (logged every epoch).
        lr, warmup_fraction, loss: Adam learning rate, share of steps of linear warm-up, loss name.
    """

    def __init__(self, model: Pose2CLIP, eval_inputs: torch.Tensor, eval_targets: torch.Tensor,
                 baselines: dict[str, float], lr: float = 1e-4, warmup_fraction: float = 0.1,
                 loss: str = "mse") -> None:
        super().__init__()
        if loss not in LOSSES:
            raise ValueError(f"loss: expected one of {LOSSES}, found {loss!r}")
        self.model = model
        self.register_buffer("eval_inputs", eval_inputs.float(), persistent=False)
        self.register_buffer("eval_targets", eval_targets.float(), persistent=False)
        self.baselines = dict(baselines)
        self.lr, self.warmup_fraction, self.loss_name = lr, warmup_fraction, loss
        self.save_hyperparameters({"lr": lr, "warmup_fraction": warmup_fraction, "loss": loss,
                                   "encoding": model.config.encoding, "hidden": str(model.config.hidden),
                                   "parameters": model.num_parameters()})

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        """The loss of one balanced batch (logged as ``train/loss``)."""
        loss = regression_loss(self.model(batch["x"]), batch["y"], self.loss_name)
        self.log("train/loss", loss, prog_bar=True, batch_size=len(batch["x"]))
        return loss

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        """Loss and cosine over a batch of held-out poses (``val/loss``, ``val/cosine_all``)."""
        pred = self.model(batch["x"])
        n = len(batch["x"])
        self.log("val/loss", regression_loss(pred, batch["y"], self.loss_name), batch_size=n, sync_dist=True)
        cosine = F.cosine_similarity(pred, batch["y"], dim=-1).mean()
        self.log("val/cosine_all", cosine, batch_size=n, sync_dist=True, prog_bar=True)

    def on_validation_epoch_end(self) -> None:
        """The evaluation-subset figures next to the baselines' (identical on every DDP rank)."""
        figures = feature_metrics(self.model(self.eval_inputs), self.eval_targets)
        self.log_dict({f"val/{k}": v for k, v in figures.items()} | self.baselines)

    def configure_optimizers(self) -> dict:
        """Adam, with a per-step linear warm-up over ``warmup_fraction`` of the steps, then cosine."""
        optimizer = torch.optim.Adam(self.model.parameters(), lr=self.lr)
        total = max(2, int(self.trainer.estimated_stepping_batches))
        warmup = min(total - 1, max(1, math.ceil(self.warmup_fraction * total)))
        schedule = SequentialLR(
            optimizer,
            [LinearLR(optimizer, start_factor=1.0 / warmup, total_iters=warmup),
             CosineAnnealingLR(optimizer, T_max=total - warmup)],
            milestones=[warmup],
        )
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": schedule, "interval": "step"}}


class SaveBestPretrained(L.Callback):
    """Save the model with ``save_pretrained`` to ``<out>/best`` whenever ``monitor`` improves
    (higher is better), and to ``<out>/last`` when training ends; no pickled checkpoints.

    ``<out>/best/metrics.json`` holds the epoch and every logged figure of the best epoch.
    """

    def __init__(self, out_dir: str | os.PathLike, monitor: str = "val/cosine_all") -> None:
        self.out_dir, self.monitor = Path(out_dir), monitor
        self.best: float = -math.inf
        self.best_metrics: dict[str, float] = {}

    def on_validation_end(self, trainer: L.Trainer, pl_module: Pose2CLIPTask) -> None:
        """Save ``best/`` when the monitored figure improved."""
        if trainer.sanity_checking or self.monitor not in trainer.callback_metrics:
            return
        value = float(trainer.callback_metrics[self.monitor])
        if value > self.best:
            self.best = value
            self.best_metrics = {k: float(v) for k, v in trainer.callback_metrics.items()} | {"epoch": trainer.current_epoch}
            if trainer.is_global_zero:
                pl_module.model.save_pretrained(self.out_dir / "best")
                (self.out_dir / "best" / "metrics.json").write_text(json.dumps(self.best_metrics, indent=1, sort_keys=True))

    def on_train_end(self, trainer: L.Trainer, pl_module: Pose2CLIPTask) -> None:
        """Save ``last/``."""
        if trainer.is_global_zero:
            pl_module.model.save_pretrained(self.out_dir / "last")
