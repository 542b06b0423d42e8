"""Read a ``torch.save`` zip archive of a pickled module without running any of its code.

A ``torch.save`` file is a zip (stored, not compressed) of one folder ``P/``: ``P/data.pkl``
(the pickle), ``P/data/<key>`` (one raw little-endian storage per key), and small records
(``P/byteorder``, ``P/version``, ``P/.format_version``, ``P/.storage_alignment``,
``P/.data/version``, ``P/.data/serialization_id``). ``torch.load`` runs whatever the pickle
names; ``torch.load(weights_only=True)`` refuses whole modules. :func:`read_pickled_module`
unpickles with :class:`RestrictedUnpickler`, which resolves only the globals it is given
(anything else is refused, naming it) and gives every class a :class:`PickledObject`
stand-in that records the state the pickle gives it and runs nothing; tensors are rebuilt
here from the archive's bytes on the CPU, whatever device the file was saved from.

Everything else that could hide something is refused: a second pickle or any member not in
the layout above, compressed or duplicated members, trailing bytes after the pickle's STOP,
storages no tensor uses, sizes that do not match, views outside their storage, hooks.
"""

from __future__ import annotations

import io
import pickle
import re
import zipfile
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

#: Largest ``data.pkl`` and largest total of storage bytes read (the GROVE models: 2.3 kB and 3.2 MB).
MAX_PICKLE_BYTES = 1 << 20
MAX_STORAGE_BYTES = 256 << 20
_RECORDS = frozenset({"byteorder", "version", ".format_version", ".storage_alignment", ".data/version",
                      ".data/serialization_id"})
_STORAGE = re.compile(r"^data/(\d+)$")
_DEVICE = re.compile(r"^[a-z_]{1,16}(:\d{1,4})?$")  # a torch device string: "cpu", "cuda:3", ...
_STORAGE_DTYPES = {"FloatStorage": np.float32}


class PickledModuleError(ValueError):
    """A file that is not a module archive this reader accepts: names the file, the part and what was expected."""


class PickledObject:
    """Stand-in for an object of a pickled class: its ``qualname`` and the ``state`` the pickle built it with."""

    qualname = "?"

    def __init__(self) -> None:
        self.state: dict[str, Any] = {}

    def __setstate__(self, state: Any) -> None:
        if not isinstance(state, dict):
            raise pickle.UnpicklingError(f"{self.qualname}: expected a dict of attributes as its state, "
                                         f"found {type(state).__name__}")
        self.state = state

    def __repr__(self) -> str:
        return f"<pickled {self.qualname}>"


def stand_in(qualname: str) -> type[PickledObject]:
    """A fresh :class:`PickledObject` subclass standing in for the class ``module.name``."""
    return type(qualname.rsplit(".", 1)[-1], (PickledObject,), {"qualname": qualname})


@dataclass(frozen=True)
class StorageMarker:
    """What ``torch.FloatStorage`` and kin become: the element dtype of a storage."""

    name: str

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(_STORAGE_DTYPES[self.name])


@dataclass
class PickledModule:
    """What :func:`read_pickled_module` read: the root object and facts about the archive."""

    root: Any
    """the unpickled root (stand-ins for classes, CPU tensors for tensors)"""
    locations: list[str] = field(default_factory=list)
    """the device strings the storages were saved from, in order of first use (``"cuda:3"``)"""
    prefix: str = ""
    """the archive's folder name"""


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler that resolves only the given globals and reads storages from a torch zip archive.

    Args:
        data: the pickle bytes.
        where: the file name, for messages.
        allowed: ``{"module.name": object}``: the only globals the pickle may name; a class
            maps to its stand-in, a function to the function the unpickler calls instead.
        read_storage: ``key -> bytes`` of the archive's ``data/<key>`` member.
    """

    def __init__(self, data: bytes, where: str, allowed: Mapping[str, Any], read_storage) -> None:
        self._stream = io.BytesIO(data)
        super().__init__(self._stream)
        self._where, self._allowed, self._read_storage = where, allowed, read_storage
        self.storages: dict[str, torch.Tensor] = {}
        self.locations: list[str] = []

    def find_class(self, module: str, name: str) -> Any:
        qualname = f"{module}.{name}"
        if qualname not in self._allowed:
            raise PickledModuleError(f"{self._where}: data.pkl: refusing the global {qualname!r}; expected only "
                                     f"{sorted(self._allowed)}")
        return self._allowed[qualname]

    def persistent_load(self, pid: Any) -> torch.Tensor:
        ok = isinstance(pid, tuple) and len(pid) == 5 and pid[0] == "storage" and isinstance(pid[1], StorageMarker) \
            and isinstance(pid[2], str) and pid[2].isdigit() and isinstance(pid[3], str) and _is_count(pid[4])
        if not ok:
            raise PickledModuleError(f"{self._where}: data.pkl: expected storage references ('storage', type, key, "
                                     f"device, count), found {pid!r}"[:300])
        _, marker, key, location, count = pid
        if not _DEVICE.match(location):
            raise PickledModuleError(f"{self._where}: data.pkl: storage {key}: expected a device string such as "
                                     f"'cpu' or 'cuda:3', found {location[:40]!r}")
        if key not in self.storages:
            raw = self._read_storage(key)
            if len(raw) != count * marker.dtype.itemsize:
                raise PickledModuleError(f"{self._where}: data/{key}: expected {count} {marker.name} elements "
                                         f"({count * marker.dtype.itemsize} bytes), found {len(raw)} bytes")
            values = np.frombuffer(raw, marker.dtype.newbyteorder("<")).astype(marker.dtype)  # a writable copy
            self.storages[key] = torch.from_numpy(values)
            if location not in self.locations:
                self.locations.append(location)
        elif self.storages[key].numel() != count:
            raise PickledModuleError(f"{self._where}: data/{key}: referenced with {count} elements and with "
                                     f"{self.storages[key].numel()}")
        return self.storages[key]

    def load_all(self) -> Any:
        """Unpickle, then refuse any bytes after the pickle's end (a second pickle hidden behind it)."""
        root = self.load()
        rest = len(self._stream.getbuffer()) - self._stream.tell()
        if rest:
            raise PickledModuleError(f"{self._where}: data.pkl: expected one pickle, found {rest} more bytes after it")
        return root


def _is_count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _rebuild_tensor(storage: Any, offset: Any, size: Any, stride: Any, requires_grad: Any = False,
                    backward_hooks: Any = None, metadata: Any = None) -> torch.Tensor:
    """``torch._utils._rebuild_tensor_v2``'s arguments -> a contiguous CPU copy of the view, bounds checked."""
    ok = isinstance(storage, torch.Tensor) and _is_count(offset) and isinstance(size, tuple) \
        and isinstance(stride, tuple) and len(size) == len(stride) and all(_is_count(v) for v in size + stride) \
        and isinstance(requires_grad, bool) and metadata is None
    if not ok:
        raise pickle.UnpicklingError(f"tensor: expected (storage, offset, size, stride, requires_grad, hooks), "
                                     f"found offset {offset!r}, size {size!r}, stride {stride!r}"[:300])
    _no_hooks(backward_hooks)
    count = 1
    for n in size:
        count *= n
    if count > storage.numel():  # a parameter never repeats its storage's elements (stride 0 would, hugely)
        raise pickle.UnpicklingError(f"tensor: a view of size {size} has more elements than its storage's "
                                     f"{storage.numel()}")
    if count == 0:
        return storage.new_zeros(size)
    last = offset + sum((n - 1) * s for n, s in zip(size, stride))
    if last >= storage.numel():
        raise pickle.UnpicklingError(f"tensor: a view of size {size}, stride {stride}, offset {offset} reaches "
                                     f"element {last} of a storage of {storage.numel()}")
    return torch.as_strided(storage, size, stride, offset).clone(memory_format=torch.contiguous_format)


def _rebuild_parameter(data: Any, requires_grad: Any, backward_hooks: Any) -> torch.Tensor:
    """``torch._utils._rebuild_parameter``'s arguments -> the tensor itself (a parameter's value)."""
    if not isinstance(data, torch.Tensor) or not isinstance(requires_grad, bool):
        raise pickle.UnpicklingError(f"parameter: expected (tensor, requires_grad, hooks), found {type(data).__name__}")
    _no_hooks(backward_hooks)
    return data


def _no_hooks(hooks: Any) -> None:
    if hooks is not None and not (isinstance(hooks, OrderedDict) and not hooks):
        raise pickle.UnpicklingError(f"tensor: expected no backward hooks, found {hooks!r}"[:200])


#: The tensor machinery every torch.save file of float32 parameters names.
TENSOR_GLOBALS: dict[str, Any] = {
    "collections.OrderedDict": OrderedDict,
    "torch._utils._rebuild_tensor_v2": _rebuild_tensor,
    "torch._utils._rebuild_parameter": _rebuild_parameter,
    "torch.FloatStorage": StorageMarker("FloatStorage"),
}


def _archive_members(path: Path, archive: zipfile.ZipFile) -> tuple[str, dict[str, zipfile.ZipInfo]]:
    """The archive's folder and its members by name below it, after the layout checks (module docstring)."""
    infos = archive.infolist()
    names = [i.filename for i in infos]
    if len(set(names)) != len(names):
        duplicate = next(n for n in names if names.count(n) > 1)
        raise PickledModuleError(f"{path}: member {duplicate!r}: expected each member once, found it twice")
    prefixes = {n.split("/", 1)[0] for n in names}
    if len(prefixes) != 1 or any("/" not in n for n in names):
        raise PickledModuleError(f"{path}: expected the members of one folder (torch.save's layout), found "
                                 f"{sorted(prefixes)[:5]}")
    prefix = prefixes.pop()
    members = {}
    for info in infos:
        name = info.filename[len(prefix) + 1:]
        if name != "data.pkl" and name not in _RECORDS and not _STORAGE.match(name):
            raise PickledModuleError(f"{path}: member {info.filename!r}: expected only {prefix}/data.pkl, "
                                     f"{prefix}/data/<n> and torch.save's records")
        if info.compress_type != zipfile.ZIP_STORED:
            raise PickledModuleError(f"{path}: member {info.filename!r}: expected it stored uncompressed "
                                     "(as torch.save writes), found it compressed")
        members[name] = info
    if "data.pkl" not in members:
        raise PickledModuleError(f"{path}: member {prefix}/data.pkl: expected the pickle, found none")
    if members["data.pkl"].file_size > MAX_PICKLE_BYTES:
        raise PickledModuleError(f"{path}: member {prefix}/data.pkl: expected at most {MAX_PICKLE_BYTES} bytes, "
                                 f"found {members['data.pkl'].file_size}")
    storage_bytes = sum(i.file_size for n, i in members.items() if _STORAGE.match(n))
    if storage_bytes > MAX_STORAGE_BYTES:
        raise PickledModuleError(f"{path}: storages: expected at most {MAX_STORAGE_BYTES} bytes, found {storage_bytes}")
    if "byteorder" in members and archive.read(members["byteorder"]) != b"little":
        raise PickledModuleError(f"{path}: member {prefix}/byteorder: expected 'little', "
                                 f"found {archive.read(members['byteorder'])[:20]!r}")
    return prefix, members


def read_pickled_module(path: str | Path, classes: Mapping[str, type[PickledObject]]) -> PickledModule:
    """Unpickle the ``torch.save`` archive ``path`` with only ``classes`` (qualname -> stand-in) and the tensor globals.

    Nothing of the file runs: classes become their stand-ins, tensors float32 CPU tensors.
    Raises :class:`PickledModuleError` naming the file, the part and what was expected.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    if not zipfile.is_zipfile(path):
        raise PickledModuleError(f"{path}: expected a torch.save zip archive, found another kind of file")
    allowed = {**TENSOR_GLOBALS, "__builtin__.set": set, **classes}
    try:
        with zipfile.ZipFile(path) as archive:
            prefix, members = _archive_members(path, archive)

            def read_storage(key: str) -> bytes:
                info = members.get(f"data/{key}")
                if info is None:
                    raise PickledModuleError(f"{path}: member {prefix}/data/{key}: expected the storage the pickle "
                                             "names, found none")
                return archive.read(info)

            unpickler = RestrictedUnpickler(archive.read(members["data.pkl"]), str(path), allowed, read_storage)
            root = unpickler.load_all()
    except PickledModuleError:
        raise
    except (pickle.UnpicklingError, zipfile.BadZipFile, EOFError, TypeError, AttributeError, IndexError,
            KeyError, ValueError) as err:
        raise PickledModuleError(f"{path}: data.pkl: could not be read as a pickled module ({err})"[:500]) from None
    unused = sorted(n for n in members if _STORAGE.match(n) and n[5:] not in unpickler.storages)
    if unused:
        raise PickledModuleError(f"{path}: members {[f'{prefix}/{n}' for n in unused]}: expected only storages "
                                 "the pickle uses")
    return PickledModule(root, unpickler.locations, prefix)


__all__ = ["PickledModule", "PickledModuleError", "PickledObject", "RestrictedUnpickler", "read_pickled_module",
           "stand_in"]
