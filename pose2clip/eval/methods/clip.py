"""One open_clip model shared by every method of the evaluation: its image tower and its text tower.

The model is loaded once by :func:`pose2clip.clip.factory.load_clip`; the image tower is the
render stage's :class:`pose2clip.render.clip_encoder.ClipImageEncoder` on it (preprocessing,
batching, autocast), the text tower :class:`pose2clip.model.text.ClipTextTower` on the *same*
model object, so the image and text features always come from one model.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from pose2clip.clip.factory import unit_rows
from pose2clip.clip.options import RANDOM, ClipOptions


class SharedClip:
    """The image and text towers of one open_clip model, built once from ``ClipOptions``.

    Attributes:
        image: the :class:`ClipImageEncoder` (raw image features, batched).
        text: the :class:`ClipTextTower` on the same model (unit text features).
    """

    def __init__(self, options: ClipOptions, progress: bool = False) -> None:
        from pose2clip.model.text import ClipTextTower
        from pose2clip.render.clip_encoder import ClipImageEncoder

        self.progress = progress
        self.image = ClipImageEncoder.from_options(options)
        self.text = ClipTextTower.of(self.image.clip)
        self._features: dict[str, np.ndarray] = {}

    @property
    def dim(self) -> int:
        """Width of the shared embedding."""
        return self.image.dim

    def encode_views(self, images: np.ndarray, what: str = "renders") -> np.ndarray:
        """Unit features (N, D) of N poses' view images (N, V, H, W, 3) uint8: raw features mean-pooled over V.

        The pooling is the one Pose2CLIP is trained on (the shards' ``features_mean``): the mean of
        the V raw (unnormalised) view features, then scaled to unit length. ``what`` names the
        images on the progress bar.
        """
        from tqdm import tqdm

        from pose2clip.render.encode import chunks, encode_views

        n, views = images.shape[:2]
        out = np.zeros((n, self.dim), np.float32)
        step = max(1, self.image.batch_size // max(views, 1))
        with tqdm(total=n, desc=f"CLIP: {what}", unit="pose", disable=not self.progress, leave=False) as bar:
            for part in chunks(n, step):
                out[part] = encode_views(self.image, images[part]).mean(axis=1)
                bar.update(part.stop - part.start)
        return unit_rows(out)

    def cached_views(self, key: str, images: Callable[[], np.ndarray], what: str = "renders") -> np.ndarray:
        """:meth:`encode_views` of ``images()``, computed once per ``key`` (methods sharing one render share its features)."""
        if key not in self._features:
            self._features[key] = self.encode_views(images(), what)
        return self._features[key]

    def forget(self) -> None:
        """Drop the cached view features (the benchmark times each method from cold)."""
        self._features.clear()

    def encode_texts(self, texts: Sequence[str]) -> np.ndarray:
        """Unit text features (T, D) float32."""
        return self.text.encode(list(texts)).cpu().numpy().astype(np.float32)

    def provenance(self) -> dict:
        """What identifies the model (the image encoder's provenance: name, weights, precision, seed)."""
        return self.image.provenance()

    def same_as(self, clip_model: str, clip_pretrained: str, clip_random_seed: int | None) -> tuple[bool, str]:
        """Whether a recorded CLIP (a checkpoint's or shards' ``clip_*`` fields) is this model, and why not.

        Weights files are matched by file name (``file:NAME``, what the render records); random
        weights by their seed as well.
        """
        mine = (self.image.model_name, self.image.pretrained)
        if (clip_model, clip_pretrained) != mine:
            return False, f"recorded CLIP {clip_model!r} / {clip_pretrained!r}, this run's {mine[0]!r} / {mine[1]!r}"
        if clip_pretrained == RANDOM and clip_random_seed != self.image.seed:
            return False, f"random CLIP weights of seed {clip_random_seed}, this run's seed {self.image.seed}"
        return True, f"the same CLIP ({clip_model!r} / {clip_pretrained!r})"

