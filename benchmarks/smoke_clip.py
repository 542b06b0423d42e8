"""A tiny open_clip model config for benchmarks' ``--smoke`` runs: CLIP's code path at a fraction of its cost.

``tiny_clip_config(folder)`` writes the config JSON and returns its path, which every ``--clip-model``
(``ClipOptions.model``) takes: open_clip registers it under the file's stem.
"""

from __future__ import annotations

import json
from pathlib import Path

TINY_CLIP = {
    "embed_dim": 32,
    "vision_cfg": {"image_size": 64, "layers": 1, "width": 64, "head_width": 32, "patch_size": 16},
    "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1},
}


def tiny_clip_config(folder: str | Path, name: str = "tiny-smoke-clip") -> str:
    """Write the tiny CLIP config as ``folder/<name>.json`` and return its path."""
    path = Path(folder) / f"{name}.json"
    path.write_text(json.dumps(TINY_CLIP))
    return str(path)
