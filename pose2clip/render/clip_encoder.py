"""CLIP image encoder: the image tower of a model built by :func:`pose2clip.clip.factory.load_clip`.

Default: ``ViT-B-32`` with the ``laion2b_s34b_b79k`` tag (``pose2clip.clip.options``), the
features the reference code distilled from; any open_clip model name or config JSON, weights
tag, local file or seeded random weights (see the factory).

Images go through the model's own preprocessing transform, as whole batches on the device when
it is open_clip's standard one: scaled and normalised there; images of another square size
resized first exactly as the transform's PIL bicubic resize does (on CUDA on the GPU,
``pose2clip.clip.preprocess``; on a CPU by Pillow, faster there); equal bit for bit, cheaper
than the transform image by image. A model with another transform, or non-square images, go
through the transform image by image. Batches run on CUDA when present,
under the autocast dtype chosen by ``machine.resolve_autocast`` (``auto``: fp16 on CUDA, bf16 on
a CPU with native bf16, else fp32); the raw (unnormalised) image features are returned as
float32. On CUDA a batch goes from pinned host memory to the GPU with a non-blocking copy on a
side stream, and ``encode_stream`` stages the next batches in a thread while the GPU encodes
this one.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator

import numpy as np

from pose2clip.clip.options import AUTOCAST_DTYPES, DEFAULT_MODEL, DEFAULT_PRETRAINED, ClipOptions
from pose2clip.render.machine import native_bf16, resolve_autocast

#: Images per forward pass when no batch size is given.
DEFAULT_BATCH = {"cpu": 64, "cuda": 512}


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
        clip: an already built :class:`pose2clip.clip.factory.LoadedClip` to encode with
            (model, pretrained, weights, device and seed are then its own).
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
        clip=None,
    ) -> None:
        import torch

        from pose2clip.clip.factory import load_clip
        from pose2clip.clip.preprocess import standard_transform

        if autocast not in AUTOCAST_DTYPES:
            raise ValueError(f"autocast must be one of {AUTOCAST_DTYPES}, got {autocast!r}")
        self._torch = torch
        self.clip = clip if clip is not None else load_clip(model, pretrained, weights, device, seed)
        self.model, self.preprocess, self.model_name = self.clip.model, self.clip.preprocess, self.clip.model_name
        self.device, self.seed, self.pretrained = self.clip.device, self.clip.seed, self.clip.pretrained
        self.cuda = self.device.split(":")[0] == "cuda"
        self.autocast = resolve_autocast(autocast, self.device, native_bf16(_cpu_flags()))
        self.batch_size = batch_size or DEFAULT_BATCH["cuda" if self.cuda else "cpu"]
        self._transform = standard_transform(self.preprocess)
        if self._transform is not None:  # on the device once: a tensor made per batch would sync the GPU
            self._mean_std = tuple(torch.tensor(v, device=self.device)[:, None, None]
                                   for v in (self._transform.mean, self._transform.std))
        self._copy_stream = torch.cuda.Stream(self.device) if self.cuda else None

    @classmethod
    def from_options(cls, options: ClipOptions) -> "ClipImageEncoder":
        """The encoder ``options`` describe."""
        return cls(options.model, options.pretrained, options.weights, options.device, options.autocast,
                   options.batch_size, options.seed)

    @property
    def input_size(self) -> tuple[int, int]:
        """(H, W) of the model's input."""
        return self.clip.input_size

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

        Square images stay uint8 pixels (N, H, W, 3), normalised on the device by ``model_input``;
        at another size than the model's input they are resized exactly as the transform's PIL
        bicubic resize does: on CUDA there, by ``model_input``; on a CPU by Pillow itself, image by
        image, before staging (its C code is faster there than the tensor arithmetic: 1.1 against
        4.4 ms per 96 -> 224 px image, one thread). Other images, or a model whose transform is
        not open_clip's standard one, go through the model's transform image by image. On CUDA
        the tensor is copied from pinned memory, non-blocking, on the copy stream.
        """
        from PIL import Image

        torch = self._torch
        if not len(images):
            return None, None
        if self._on_device(images):
            size = self._transform.size[0]
            if images.shape[1] != size and not self.cuda:
                images = np.stack([np.asarray(Image.fromarray(im).resize((size, size), Image.BICUBIC)) for im in images])
            batch = torch.from_numpy(np.ascontiguousarray(images))
        else:
            batch = torch.stack([self.preprocess(Image.fromarray(im)) for im in images])
        if not self.cuda:
            return batch, None
        with torch.cuda.stream(self._copy_stream):
            batch = batch.pin_memory().to(self.device, non_blocking=True)
            event = torch.cuda.Event()
            event.record(self._copy_stream)
        return batch, event

    def _on_device(self, images: np.ndarray) -> bool:
        """Whether the batch is preprocessed on the device: the standard transform, square RGB images."""
        return self._transform is not None and images.ndim == 4 and images.shape[1] == images.shape[2] \
            and images.shape[3] == 3

    def model_input(self, batch):
        """The model's input (N, 3, H, W) float32 of a staged batch: uint8 pixels (N, S, S, 3) are resized to the
        input size as the transform's PIL bicubic resize does, then scaled and normalised as its ToTensor and
        Normalize do (the same arithmetic, bit for bit)."""
        from pose2clip.clip.preprocess import pil_bicubic_resize

        torch = self._torch
        if batch.dtype != torch.uint8:
            return batch
        size = self._transform.size[0]
        if batch.shape[1] != size:
            batch = pil_bicubic_resize(batch, size)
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
        info = self.clip.provenance()
        return {"clip_model": info.pop("clip_model"), "clip_pretrained": info.pop("clip_pretrained"),
                "clip_autocast": self.autocast, **info}


def _cpu_flags() -> frozenset[str]:
    """This CPU's flags (see ``machine.this_machine``)."""
    from pose2clip.render.machine import this_machine

    return this_machine().cpu_flags
