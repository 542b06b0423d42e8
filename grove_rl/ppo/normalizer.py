"""Running mean and variance of observations, merged batch by batch (Chan et al.'s update)."""

from __future__ import annotations

import torch


class RunningNormalizer(torch.nn.Module):
    """Normalises inputs to zero mean and unit variance with statistics gathered so far.

    The statistics are buffers, so they travel with ``state_dict`` into checkpoints.
    """

    def __init__(self, dim: int, clip: float = 10.0, epsilon: float = 1e-8) -> None:
        super().__init__()
        self.clip = clip
        self.epsilon = epsilon
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(epsilon, dtype=torch.float64))

    @torch.no_grad()
    def update(self, batch: torch.Tensor) -> None:
        """Merge the statistics of ``batch`` (M, dim) into the running ones."""
        batch = batch.reshape(-1, self.mean.shape[0]).double()
        batch_mean, batch_var, batch_count = batch.mean(0), batch.var(0, unbiased=False), batch.shape[0]
        delta = batch_mean - self.mean
        total = self.count + batch_count
        self.mean += delta * batch_count / total
        self.var.copy_((self.var * self.count + batch_var * batch_count + delta**2 * self.count * batch_count / total) / total)
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(x - mean) / std``, clipped to ``[-clip, clip]``."""
        normalised = (x - self.mean.to(x.dtype)) / torch.sqrt(self.var.to(x.dtype) + self.epsilon)
        return normalised.clamp(-self.clip, self.clip)
