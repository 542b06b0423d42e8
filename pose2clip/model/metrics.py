"""Validation figures for predicted CLIP features, and the two trivial predictors they are read against.

- ``mse``: mean squared error per feature value against the raw target features;
- ``cosine``: mean cosine between prediction and target;
- ``top1`` / ``top5``: retrieval among the evaluated poses: the fraction of predictions whose
  own target is the nearest (among the 5 nearest) target by cosine.

Trivial predictors: the mean training feature for every pose (``mean_feature``), and the
target feature of the training pose nearest in standardised encoding space (``nearest_pose``).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from sklearn.neighbors import NearestNeighbors

RETRIEVAL_KS = (1, 5)


def feature_metrics(pred: torch.Tensor, target: torch.Tensor, ks: tuple[int, ...] = RETRIEVAL_KS) -> dict[str, float]:
    """MSE, mean cosine and retrieval top-k of predictions (M, D) against targets (M, D)."""
    pred, target = pred.float(), target.float()
    out = {"mse": F.mse_loss(pred, target).item(), "cosine": F.cosine_similarity(pred, target, dim=-1).mean().item()}
    sims = F.normalize(pred, dim=-1) @ F.normalize(target, dim=-1).T
    own = sims.diagonal()[:, None]
    rank = (sims > own).sum(dim=1)  # targets strictly closer than the pose's own
    for k in ks:
        out[f"top{k}"] = (rank < k).float().mean().item()
    return out


def nearest_rows(train_x: np.ndarray, query_x: np.ndarray) -> np.ndarray:
    """Index into ``train_x`` (N, d) of the nearest row to each query (M, d), Euclidean, brute force."""
    return NearestNeighbors(n_neighbors=1, algorithm="brute").fit(train_x).kneighbors(query_x, return_distance=False)[:, 0]


def baseline_metrics(mean_feature: np.ndarray, nearest_targets: np.ndarray, targets: np.ndarray) -> dict[str, float]:
    """Figures of both trivial predictors, keyed ``baseline_mean/<metric>`` and ``baseline_nearest/<metric>``.

    The mean predictor gives the same feature for every pose, so its retrieval is at chance
    level or below (ties count against it).
    """
    target = torch.from_numpy(np.asarray(targets, np.float32))
    mean = torch.from_numpy(np.asarray(mean_feature, np.float32)).expand_as(target)
    out = {}
    for name, pred in (("mean", mean), ("nearest", torch.from_numpy(np.asarray(nearest_targets, np.float32)))):
        out |= {f"baseline_{name}/{k}": v for k, v in feature_metrics(pred, target).items()}
    return out
