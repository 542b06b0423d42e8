"""Manifests: TOML files that say which motion files make a pose store and how to thin and split them.

Schema ``pose2clip.manifest/1`` (documented in docs/formats.md)::

    schema = "pose2clip.manifest/1"
    name = "sample"
    description = "..."
    root = "../sample"            # optional data root, relative to this file; --root overrides

    [split]
    val_fraction = 0.2            # share of sequences held out for validation
    seed = 0
    segment_seconds = 0.0         # optional: cut sequences into pieces of this length first

    [sources.cmu]                 # one table per source; the key names the source
    kind = "asf_amc"              # a loader kind of pose2clip.sources.registry
    files = ["cmu/*.amc.gz"]      # globs relative to the data root ("**" recurses)
    exclude = []                  # optional globs to leave out
    rate = 4                      # keep 1 frame of every `rate`
    dedup_deg = 1.0               # drop frames within this joint-rotation distance of the last kept
    expected_frames = 688         # optional: frames after `rate`, before de-duplication
    expected_files = 1            # optional
    options = {}                  # optional loader keyword options (only those the loader takes)
    paths = { skeleton = "cmu/test.asf" }  # optional loader options naming files, relative to the root

A file that the globs of two sources both match is an error naming both (it would be stored twice).
"""

from __future__ import annotations

import inspect
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from pose2clip.formats.errors import PoseDataError
from pose2clip.sources.registry import LOADERS, get_loader

SCHEMA = "pose2clip.manifest/1"
_TOP_KEYS = {"schema", "name", "description", "root", "split", "sources"}
_SPLIT_KEYS = {"val_fraction", "seed", "segment_seconds"}
_SOURCE_KEYS = {
    "kind", "files", "exclude", "rate", "dedup_deg", "expected_frames", "expected_files", "options", "paths",
}
# Loader options the build sets itself.
RESERVED_OPTIONS = {"step"}


@dataclass(frozen=True)
class SplitRule:
    """How sequences are assigned to train and validation (see ``pose2clip.dataset.split``)."""

    val_fraction: float = 0.1
    seed: int = 0
    segment_seconds: float = 0.0


@dataclass(frozen=True)
class SourceSpec:
    """One source of a manifest: which files, which loader, how to thin them, what to expect."""

    name: str
    kind: str
    files: tuple[str, ...]
    exclude: tuple[str, ...] = ()
    rate: int = 1
    dedup_deg: float = 0.0
    expected_frames: int | None = None
    expected_files: int | None = None
    options: dict = field(default_factory=dict)
    paths: dict = field(default_factory=dict)

    def loader_options(self, root: Path) -> dict:
        """Keyword options for the loader, with path-valued options resolved against ``root``."""
        return dict(self.options) | {key: str(root / value) for key, value in self.paths.items()}


@dataclass(frozen=True)
class Manifest:
    """A parsed manifest file."""

    path: Path
    name: str
    description: str
    root: Path | None
    sources: tuple[SourceSpec, ...]
    split: SplitRule

    def resolve_root(self, override: str | os.PathLike | None = None) -> Path:
        """The data root: ``override`` (``--root``) if given, else the manifest's own ``root``."""
        if override is not None:
            return Path(override)
        if self.root is None:
            raise PoseDataError(str(self.path), "root", "a data root in the manifest or --root DIR", "neither")
        return self.root


def load_manifest(path: str | os.PathLike) -> Manifest:
    """Parse and check a manifest; raise PoseDataError naming the file and the offending key."""
    path = Path(path)
    where = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PoseDataError(where, "file", "a manifest TOML file", "no such file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise PoseDataError(where, "file", "valid TOML", f"a syntax error ({exc})") from exc
    _no_unknown_keys(where, "", data, _TOP_KEYS)
    if data.get("schema") != SCHEMA:
        raise PoseDataError(where, "schema", repr(SCHEMA), repr(data.get("schema")))
    root = data.get("root")
    if root is not None:
        _expect(where, "root", isinstance(root, str) and root, "a directory path string", root)
        root = (path.parent / root).resolve()
    sources = data.get("sources")
    _expect(where, "sources", isinstance(sources, dict) and sources, "a table of at least one [sources.NAME]", sources)
    return Manifest(
        path=path,
        name=str(data.get("name", path.stem)),
        description=str(data.get("description", "")),
        root=root,
        sources=tuple(_source(where, name, table) for name, table in sources.items()),
        split=_split(where, data.get("split", {})),
    )


def _split(where: str, table: object) -> SplitRule:
    _expect(where, "split", isinstance(table, dict), "a [split] table", table)
    _no_unknown_keys(where, "split.", table, _SPLIT_KEYS)
    rule = SplitRule(**table)
    _expect(where, "split.val_fraction", _is_number(rule.val_fraction) and 0 <= rule.val_fraction < 1,
            "a number in [0, 1)", rule.val_fraction)
    _expect(where, "split.seed", _is_int(rule.seed), "an integer", rule.seed)
    _expect(where, "split.segment_seconds", _is_number(rule.segment_seconds) and rule.segment_seconds >= 0,
            "a number >= 0 (0: whole sequences)", rule.segment_seconds)
    return rule


def _source(where: str, name: str, table: object) -> SourceSpec:
    key = f"sources.{name}"
    _expect(where, key, isinstance(table, dict), "a table", table)
    _no_unknown_keys(where, key + ".", table, _SOURCE_KEYS)
    kind = table.get("kind")
    _expect(where, f"{key}.kind", kind in LOADERS, f"one of {sorted(LOADERS)}", kind)
    files = table.get("files")
    _expect(where, f"{key}.files", _is_globs(files) and files, "a non-empty list of globs relative to the root", files)
    exclude = table.get("exclude", [])
    _expect(where, f"{key}.exclude", _is_globs(exclude), "a list of globs relative to the root", exclude)
    rate = table.get("rate", 1)
    _expect(where, f"{key}.rate", _is_int(rate) and rate >= 1, "a positive integer (keep 1 of every `rate` frames)", rate)
    dedup = table.get("dedup_deg", 0.0)
    _expect(where, f"{key}.dedup_deg", _is_number(dedup) and dedup >= 0, "a number of degrees >= 0", dedup)
    for count in ("expected_frames", "expected_files"):
        value = table.get(count)
        _expect(where, f"{key}.{count}", value is None or (_is_int(value) and value >= 0), "an integer >= 0", value)
    options = table.get("options", {})
    _expect(where, f"{key}.options", isinstance(options, dict), "a table of loader options", options)
    reserved = RESERVED_OPTIONS & set(options)
    _expect(where, f"{key}.options", not reserved, "no 'step' option (the build sets it from `rate`)", sorted(reserved))
    paths = table.get("paths", {})
    _expect(where, f"{key}.paths", isinstance(paths, dict) and all(_is_relative(v) for v in paths.values()),
            "a table of file paths relative to the root", paths)
    allowed = loader_options(kind)
    for table_name, given in (("options", options), ("paths", paths)):
        unknown = [] if allowed is None else sorted(set(given) - set(allowed))
        _expect(where, f"{key}.{table_name}.{unknown[0] if unknown else ''}", not unknown,
                f"an option of the {kind!r} loader, one of {allowed}", "an unknown option")
    return SourceSpec(
        name=name, kind=kind, files=tuple(files), exclude=tuple(exclude), rate=rate, dedup_deg=float(dedup),
        expected_frames=table.get("expected_frames"), expected_files=table.get("expected_files"),
        options=dict(options), paths=dict(paths),
    )


def loader_options(kind: str) -> list[str] | None:
    """The keyword options a source kind's loader takes from a manifest (its parameters but the path and ``step``).

    None for a loader that takes any keyword (``**options``).
    """
    parameters = inspect.signature(get_loader(kind)).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
        return None
    return sorted(name for name in list(parameters)[1:] if name not in RESERVED_OPTIONS)


def find_source_files(spec: SourceSpec, root: Path) -> tuple[list[Path], list[str]]:
    """Files of a source under ``root``, sorted by relative path, and the globs that matched nothing.

    Dangling symbolic links are kept, so that the build reports them as bad files.
    """
    found: dict[str, Path] = {}
    unmatched = []
    for pattern in spec.files:
        matches = [p for p in root.glob(pattern) if p.is_file() or (p.is_symlink() and not p.exists())]
        if not matches:
            unmatched.append(pattern)
        for p in matches:
            found[p.relative_to(root).as_posix()] = p
    excluded = {p.relative_to(root).as_posix() for pattern in spec.exclude for p in root.glob(pattern)}
    return [found[rel] for rel in sorted(found) if rel not in excluded], unmatched


def _no_unknown_keys(where: str, prefix: str, table: dict, allowed: set[str]) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise PoseDataError(where, prefix + unknown[0], f"one of the keys {sorted(allowed)}", "an unknown key")


def _expect(where: str, key: str, ok: object, expected: str, found: object) -> None:
    if not ok:
        raise PoseDataError(where, key, expected, repr(found))


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_relative(value: object) -> bool:
    return isinstance(value, str) and bool(value) and not Path(value).is_absolute()


def _is_globs(value: object) -> bool:
    return isinstance(value, list) and all(_is_relative(v) for v in value)
