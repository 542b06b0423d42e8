"""The Pose2CLIP model configuration, stored as ``config.json`` in every checkpoint."""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

from pose2clip.clip.options import DEFAULT_MODEL
from pose2clip.formats.safetensors_io import CheckpointError
from pose2clip.model.encodings import get_encoding

__all__ = ["ACTIVATIONS", "CONFIG_SCHEMA", "CheckpointError", "Pose2CLIPConfig"]

CONFIG_SCHEMA = "pose2clip.model/1"
#: Fields a config.json may leave out (every other one is written by ``fit`` and required).
OPTIONAL_FIELDS = frozenset({"clip_random_seed", "source"})
ACTIVATIONS = ("gelu", "relu")


@dataclass
class Pose2CLIPConfig:
    """Everything needed to rebuild a Pose2CLIP model besides its weights.

    Attributes:
        encoding: pose encoding name (see pose2clip.model.encodings.ENCODINGS).
        hidden: widths of the hidden layers (the GROVE paper's: 256, 1024).
        output_dim: width of the predicted CLIP image feature (512 for ViT-B-32).
        activation: "gelu" (the paper) or "relu" (the reference code).
        input_mean, input_std: standardisation of the encoding (training-set statistics),
            applied inside the model; None means identity.
        clip_model, clip_pretrained: the open_clip model name and weights tag / path / hash
            whose image features were distilled (copied from the shards' attributes);
            ``clip_random_seed`` the seed of random CLIP weights (smoke runs only).
        target: what was regressed: "features_mean" (mean over views) or "features" (views).
        source: where the weights came from when they were not fitted here (``pose2clip
            import-reference``: file name, SHA-256, format, saved-on devices, converter); None for
            a fit, and then not written.
    """

    encoding: str = "smpl24_euler_height"
    hidden: list[int] = field(default_factory=lambda: [256, 1024])
    output_dim: int = 512
    activation: str = "gelu"
    input_mean: list[float] | None = None
    input_std: list[float] | None = None
    clip_model: str = DEFAULT_MODEL
    clip_pretrained: str = ""
    clip_random_seed: int | None = None
    target: str = "features_mean"
    schema: str = CONFIG_SCHEMA
    source: dict[str, str] | None = None

    @property
    def input_dim(self) -> int:
        """Width of the pose encoding."""
        return get_encoding(self.encoding).dim

    def validate(self, where: str = "config") -> None:
        """Raise CheckpointError naming the field when the configuration is inconsistent."""
        def fail(name: str, expected: str, found: object) -> None:
            raise CheckpointError(f"{where}: field {name!r}: expected {expected}, found {found!r}")

        if self.schema != CONFIG_SCHEMA:
            fail("schema", repr(CONFIG_SCHEMA), self.schema)
        try:
            dim = self.input_dim
        except ValueError as err:
            raise CheckpointError(f"{where}: field 'encoding': {err}") from None
        if not isinstance(self.hidden, list) or not self.hidden or not all(_is_int(w) and w > 0 for w in self.hidden):
            fail("hidden", "a non-empty list of positive integers", self.hidden)
        if not _is_int(self.output_dim) or self.output_dim <= 0:
            fail("output_dim", "a positive integer", self.output_dim)
        if self.activation not in ACTIVATIONS:
            fail("activation", f"one of {ACTIVATIONS}", self.activation)
        for name in ("input_mean", "input_std"):
            value = getattr(self, name)
            if value is None:
                continue
            if not isinstance(value, list) or len(value) != dim:
                fail(name, f"{dim} values (encoding {self.encoding!r})",
                     f"{len(value)} values" if isinstance(value, list) else value)
            if not all(_is_number(v) and math.isfinite(v) for v in value):
                fail(name, "finite numbers", [v for v in value if not (_is_number(v) and math.isfinite(v))][:3])
        if self.input_std is not None and any(s <= 0 for s in self.input_std):
            fail("input_std", "positive values", [s for s in self.input_std if s <= 0][:3])
        if self.source is not None and not (isinstance(self.source, dict) and all(
                isinstance(k, str) and isinstance(v, str) for k, v in self.source.items())):
            fail("source", "a JSON object of strings (the provenance)", self.source)

    def to_json(self) -> str:
        """The configuration as JSON text (``source`` only when set, so fitted checkpoints keep their bytes)."""
        data = asdict(self)
        if data["source"] is None:
            del data["source"]
        return json.dumps(data, indent=1)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Pose2CLIPConfig":
        """Read and validate a config.json; unknown or missing fields raise CheckpointError."""
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise CheckpointError(f"{path}: expected a JSON model configuration, could not parse it ({err})") from None
        if not isinstance(data, dict):
            raise CheckpointError(f"{path}: expected a JSON object (the model configuration), found {type(data).__name__}")
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise CheckpointError(f"{path}: fields {unknown}: expected only {sorted(known)}")
        missing = sorted(known - set(data) - OPTIONAL_FIELDS)
        if missing:  # a checkpoint without its statistics would load and give wrong outputs
            raise CheckpointError(f"{path}: fields {missing}: expected every field a checkpoint is written with, "
                                  "found none")
        if data.get("schema") != CONFIG_SCHEMA:
            raise CheckpointError(f"{path}: field 'schema': expected {CONFIG_SCHEMA!r}, found {data.get('schema')!r}")
        config = cls(**data)
        config.validate(str(path))
        return config


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)
