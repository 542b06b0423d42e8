"""CLIP image encoder on open_clip: any model name and weights tag, a local weights file, or random.

Default: ``ViT-B-32`` with the ``laion2b_s34b_b79k`` tag, the features the reference code
distilled from. ``pretrained="random"`` builds the architecture with seeded random weights for
offline smoke runs (the features then mean nothing; a loud warning says so). A model name may
also be the path of an open_clip model-config JSON file, registered with
``open_clip.add_model_config`` under the file's stem.

Images go through the model's own preprocessing transform (for images already at the model's
input size, the same arithmetic on the whole batch at once: equal bit for bit, much cheaper),
are batched, run on CUDA when present, under the autocast dtype chosen by
``machine.resolve_autocast`` (``auto``: fp16 on CUDA, bf16 on a CPU with native bf16, else
fp32); the raw (unnormalised) image features are returned as float32. On CUDA a batch goes
from pinned host memory to the GPU with a non-blocking copy on a side stream, and
``encode_stream`` stages the next batches in a thread while the GPU encodes this one.
"""

from __future__ import annotations

import queue
import sys
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from pose2clip.render.machine import native_bf16, resolve_autocast

DEFAULT_MODEL = "ViT-B-32"
DEFAULT_PRETRAINED = "laion2b_s34b_b79k"
RANDOM = "random"
AUTOCAST_DTYPES = ("auto", "none", "bf16", "fp16")
#: Images per forward pass when no batch size is given.
DEFAULT_BATCH = {"cpu": 64, "cuda": 512}

RANDOM_WARNING = (
    "\n" + "!" * 78 + "\n"
    "!! CLIP model {model} built with RANDOM weights (--clip-pretrained random).\n"
    "!! Its features mean nothing: use them only to smoke-test the pipeline, never to train.\n"
    + "!" * 78
)


class ClipImageEncoder:
    """Encodes batches of RGB images with an open_clip model's image tower.

    Args:
        model: open_clip model name (``open_clip.list_models()``), ``hf-hub:org/repo``, or a
            path to a model-config JSON file.
        pretrained: a weights tag for that model (``open_clip.list_pretrained()``), or
            ``"random"``; ignored when ``weights`` is given.
        weights: path of a local weights file (open_clip loads it, ``weights_only``).
        device: 'cpu', 'cuda', ... ; default CUDA when present.
        autocast: 'auto', 'none' (fp32), 'bf16' or 'fp16' autocast around the forward pass
            (``self.autocast`` is the resolved dtype: never 'auto').
        batch_size: images per forward pass (None: ``DEFAULT_BATCH`` of the device).
        seed: torch seed for random weights, so that random runs are reproducible.
    """

    def __init__(
        self,
        model: str = DEFAULT_MODEL,
        pretrained: str = DEFAULT_PRETRAINED,
        weights: str | None = None,
        device: str | None = None,
        autocast: str = "auto",
        batch_size: int | None = None,
        seed: int = 0,
    ) -> None:
        import open_clip
        import torch

        if autocast not in AUTOCAST_DTYPES:
            raise ValueError(f"autocast must be one of {AUTOCAST_DTYPES}, got {autocast!r}")
        self._torch = torch
        self.model_name = _register_config_file(model, open_clip)
        self.device = device or ("cuda" if torch.cuda.is_available() else "cpu")
        self.cuda = self.device.split(":")[0] == "cuda"
        self.autocast = resolve_autocast(autocast, self.device, native_bf16(_cpu_flags()))
        self.batch_size = batch_size or DEFAULT_BATCH["cuda" if self.cuda else "cpu"]
        if weights is not None:
            if not Path(weights).is_file():
                raise FileNotFoundError(f"--clip-weights {weights}: no such file (expected an open_clip state dict)")
            source = str(weights)
        elif pretrained == RANDOM:
            source = None
        else:
            known = open_clip.list_pretrained_tags_by_model(self.model_name)
            if known and pretrained not in known:
                raise ValueError(f"CLIP model {self.model_name!r} has no weights tag {pretrained!r}; known tags: {known}")
            source = pretrained
        torch.manual_seed(seed)
        try:
            net, _, preprocess = open_clip.create_model_and_transforms(self.model_name, pretrained=source, device=self.device)
        except RuntimeError as exc:
            raise RuntimeError(
                f"could not load CLIP weights {source!r} for {self.model_name!r} ({exc}). Hub tags need internet; "
                "offline, pass a local file with --clip-weights PATH or use --clip-pretrained random for a smoke run"
            ) from exc
        self.model, self.preprocess = net.eval(), preprocess
        self._tensor_preprocess = _tensor_preprocess_params(preprocess)
        if self._tensor_preprocess is not None:  # on the device once: a tensor made per batch would sync the GPU
            _, mean, std = self._tensor_preprocess
            self._mean_std = tuple(torch.tensor(v, device=self.device)[:, None, None] for v in (mean, std))
        self._copy_stream = torch.cuda.Stream(self.device) if self.cuda else None
        self.pretrained = "random" if source is None else (f"file:{Path(source).name}" if weights else pretrained)
        self.weights_sha256 = _sha256(weights) if weights else None
        self.config_sha256 = _sha256(model) if model.endswith(".json") else None
        self.seed = seed
        if source is None:
            print(RANDOM_WARNING.format(model=self.model_name), file=sys.stderr, flush=True)

    @property
    def dim(self) -> int:
        """Feature dimension of the image embedding."""
        return int(self.model.visual.output_dim)

    def encode(self, images: np.ndarray) -> np.ndarray:
        """Raw image features (N, D) float32 of RGB uint8 images (N, H, W, 3)."""
        out = [self._forward(self._stage(images[s : s + self.batch_size])) for s in range(0, len(images), self.batch_size)]
        return np.concatenate(out) if out else np.zeros((0, self.dim), np.float32)

    def encode_stream(self, batches: Iterable[np.ndarray], ahead: int = 2) -> Iterator[np.ndarray]:
        """``encode`` of each image array, in order; a thread stages up to ``ahead`` arrays in advance.

        Staging is preprocessing and, on CUDA, the pinned, non-blocking copy to the GPU on a side
        stream, so the GPU never waits for a transfer: while it encodes one batch the next ones are
        already on their way. The arrays are drawn from ``batches`` by the staging thread.
        """
        ready: queue.Queue = queue.Queue(maxsize=max(1, ahead))
        stop = threading.Event()

        def stage_all() -> None:
            try:
                for images in batches:
                    parts = [self._stage(images[s : s + self.batch_size]) for s in range(0, len(images), self.batch_size)]
                    while not stop.is_set():
                        try:
                            ready.put(("batch", parts), timeout=0.1)
                            break
                        except queue.Full:
                            continue
                    if stop.is_set():
                        return
                ready.put(("end", None))
            except BaseException as exc:  # handed to the consumer, raised there
                ready.put(("error", exc))
            finally:
                close = getattr(batches, "close", None)
                if close is not None:
                    close()  # a generator's clean-up (a render pool's shutdown) runs now, in this thread

        thread = threading.Thread(target=stage_all, name="clip-stage", daemon=True)
        thread.start()
        try:
            while True:
                kind, value = ready.get()
                if kind == "end":
                    return
                if kind == "error":
                    raise value
                out = [self._forward(part) for part in value]
                yield np.concatenate(out) if out else np.zeros((0, self.dim), np.float32)
        finally:
            stop.set()
            while thread.is_alive():  # unblock a staging thread waiting on a full queue
                try:
                    ready.get(timeout=0.1)
                except queue.Empty:
                    pass

    def _stage(self, images: np.ndarray):
        """A batch on its way to the device: (tensor, CUDA event or None).

        Images at the model's input size stay uint8 pixels (N, H, W, 3), normalised on the
        device by ``model_input``; others go through the model's transform image by image. On
        CUDA the tensor is copied from pinned memory, non-blocking, on the copy stream.
        """
        from PIL import Image

        torch = self._torch
        if self._at_input_size(images):
            batch = torch.from_numpy(np.ascontiguousarray(images))
        elif len(images):
            batch = torch.stack([self.preprocess(Image.fromarray(im)) for im in images])
        else:
            return None, None
        if not self.cuda:
            return batch, None
        with torch.cuda.stream(self._copy_stream):
            batch = batch.pin_memory().to(self.device, non_blocking=True)
            event = torch.cuda.Event()
            event.record(self._copy_stream)
        return batch, event

    def _at_input_size(self, images: np.ndarray) -> bool:
        return self._tensor_preprocess is not None and images.shape[1:] == (*self._tensor_preprocess[0], 3)

    def model_input(self, batch):
        """The model's input (N, 3, H, W) float32 of a staged batch: uint8 pixels (N, H, W, 3) are scaled and
        normalised as the model's transform does (ToTensor, Normalize: the same arithmetic, bit for bit)."""
        torch = self._torch
        if batch.dtype != torch.uint8:
            return batch
        mean, std = self._mean_std
        return batch.permute(0, 3, 1, 2).contiguous().to(torch.float32).div(255).sub_(mean).div_(std)

    def _forward(self, staged) -> np.ndarray:
        """Features (N, D) float32 of a staged batch."""
        torch = self._torch
        batch, event = staged
        if batch is None:
            return np.zeros((0, self.dim), np.float32)
        if event is not None:
            stream = torch.cuda.current_stream(self.device)
            stream.wait_event(event)
            batch.record_stream(stream)  # allocated on the copy stream, used on this one
        dtype = {"bf16": torch.bfloat16, "fp16": torch.float16}.get(self.autocast)
        with torch.no_grad(), torch.autocast(self.device.split(":")[0], dtype=dtype, enabled=dtype is not None):
            features = self.model.encode_image(self.model_input(batch))
        return features.float().cpu().numpy()

    def provenance(self) -> dict:
        """What identifies the features: model, weights tag or file hash, precision."""
        from importlib.metadata import version

        info = {
            "clip_model": self.model_name,
            "clip_pretrained": self.pretrained,
            "clip_autocast": self.autocast,
            "clip_package": f"open_clip_torch {version('open_clip_torch')}",
            "feature_dim": self.dim,
        }
        if self.weights_sha256:
            info["clip_weights_sha256"] = self.weights_sha256
        if self.config_sha256:
            info["clip_model_config_sha256"] = self.config_sha256
        if self.pretrained == RANDOM:
            info["clip_random_seed"] = self.seed
        return info


def _tensor_preprocess_params(preprocess) -> tuple[tuple[int, int], tuple, tuple] | None:
    """((H, W), mean, std) when ``preprocess`` is open_clip's Resize, CenterCrop, convert, ToTensor,
    Normalize to a square size (so an image already of that size is only scaled and normalised),
    else None."""
    from torchvision import transforms as T

    steps = list(getattr(preprocess, "transforms", []))
    names = [type(t).__name__ for t in steps]
    if names != ["Resize", "CenterCrop", "MaybeConvertMode", "MaybeToTensor", "Normalize"]:
        return None
    resize, crop, normalize = steps[0], steps[1], steps[4]
    size = resize.size if isinstance(resize.size, int) else (resize.size[0] if len(resize.size) == 1 else None)
    if not isinstance(resize, T.Resize) or size is None or tuple(crop.size) != (size, size):
        return None
    return (size, size), tuple(normalize.mean), tuple(normalize.std)


def _cpu_flags() -> frozenset[str]:
    """This CPU's flags (see ``machine.this_machine``)."""
    from pose2clip.render.machine import this_machine

    return this_machine().cpu_flags


def _register_config_file(model: str, open_clip) -> str:
    """Register a model-config JSON path with open_clip and return its model name."""
    path = Path(model)
    if path.suffix == ".json":
        if not path.is_file():
            raise FileNotFoundError(f"CLIP model config {path} not found (expected an open_clip model-config JSON)")
        open_clip.add_model_config(path)
        return path.stem
    if model not in open_clip.list_models() and not model.startswith(("hf-hub:", "local-dir:")):
        raise ValueError(f"unknown CLIP model {model!r}; see open_clip.list_models() or pass a config JSON path")
    return model


def _sha256(path: str) -> str:
    from pose2clip.formats.shards import file_sha256

    return file_sha256(path)
