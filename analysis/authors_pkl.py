"""Read the authors' released agents (github MIMUW-RL/spp-rl at 939f56b, `models/*.pkl`) without running pickle code.

    from analysis.authors_pkl import load
    params = load("Ant_spp-td3_model.pkl")   # {"actor": OrderedDict of tensors, ..., "max_obs": tensor, "acm": ...}

Their `rltoolkit/rltoolkit/rl.py:290-299` (`RL.save`) writes `pickle.dump(params_dict)`: a dict of state dicts and
tensors (`collect_params_dict`, rl.py:272-280, ddpg.py:359-367 and the subclasses'). A tensor pickled that way
comes back through `torch._utils._rebuild_tensor_v2(storage, offset, size, stride, requires_grad, hooks)`, and its
storage through `torch.storage._load_from_bytes(blob)`, where the blob is a whole `torch.save(storage,
_use_new_zipfile_serialization=False)` file. torch 2.13's `_load_from_bytes` is `torch.load(..., weights_only=False)`:
an unrestricted unpickle, so `pickle.load` of such a file (what their notebook does) runs whatever the file says.

Here nothing in a file is run. The unpickler's `find_class` maps the few globals these files use to our own
reconstructors and refuses every other global, in one line that names it:

| global in the file | what it becomes here |
|---|---|
| `collections.OrderedDict` | `collections.OrderedDict` (a state dict's `_metadata` is set on it as an attribute) |
| `torch._utils._rebuild_tensor_v2` | `rebuild_tensor`: a tensor of that size, stride, offset on a storage read here |
| `torch.storage._load_from_bytes` | `storage_from_bytes`: the nested legacy file parsed here, never `torch.load` |
| `torch.FloatStorage` and the other typed storages | a dtype tag (only inside a legacy file's storage ids) |

The legacy file format (torch/serialization.py `_legacy_save`, read back by `_legacy_load`) is parsed by hand:
five pickles in a row, each read with the same allow-list (the first three with no global allowed at all), then
the raw bytes:
1. the magic number 0x1950a86a20f9469cfc6c, 2. the protocol version 1001, 3. sys_info (`little_endian`,
`type_sizes`), 4. the object itself, whose storages are persistent ids `("storage", torch.FloatStorage, key,
location, numel, None)`, 5. the list of storage keys in the order their bytes follow; then, per key, an int64
little-endian element count (which must equal the id's numel) and that many elements' bytes.

The same parser reads a whole `torch.save(obj, f, _use_new_zipfile_serialization=False)` file, so `load` takes
either form. Not read (refused in one line): the zip format of today's torch.save, big-endian files, the older
storage views (a non-None view in a storage id), nn.Module pickles (persistent ids of type "module").
"""

from __future__ import annotations

import collections
import io
import pickle
from dataclasses import dataclass
from typing import Any

import torch

MAGIC_NUMBER = 0x1950A86A20F9469CFC6C  # torch/serialization.py MAGIC_NUMBER
PROTOCOL_VERSION = 1001  # torch/serialization.py PROTOCOL_VERSION

# The legacy typed storages (torch.<Name>) a legacy file names, and the dtype each holds.
STORAGE_DTYPES = {
    "DoubleStorage": torch.float64,
    "FloatStorage": torch.float32,
    "HalfStorage": torch.float16,
    "BFloat16Storage": torch.bfloat16,
    "LongStorage": torch.int64,
    "IntStorage": torch.int32,
    "ShortStorage": torch.int16,
    "CharStorage": torch.int8,
    "ByteStorage": torch.uint8,
    "BoolStorage": torch.bool,
}


class PklError(ValueError):
    """A file this reader will not or cannot read; the message is one line."""


@dataclass(frozen=True)
class StorageType:
    """What a legacy file's `torch.FloatStorage` (or another typed storage) stands for here: only its dtype."""

    name: str
    dtype: torch.dtype


class Storage:
    """A storage of `numel` elements of `dtype`; its bytes are copied in once they are read (tensors view it)."""

    def __init__(self, dtype: torch.dtype, numel: int):
        self.dtype, self.numel, self.filled = dtype, numel, False
        self.flat = torch.zeros(numel, dtype=dtype)

    def fill(self, raw: bytes) -> None:
        if self.numel:
            self.flat.copy_(torch.frombuffer(bytearray(raw), dtype=self.dtype))
        self.filled = True


def rebuild_tensor(storage, offset, size, stride, requires_grad, backward_hooks, metadata=None) -> torch.Tensor:
    """torch._utils._rebuild_tensor_v2's job, on a Storage read here: the tensor of that size, stride and offset."""
    if not isinstance(storage, Storage):
        raise PklError(f"a tensor over {type(storage).__name__}, not over a storage read from the file")
    ints = [offset, *size, *stride]
    if not all(type(i) is int and i >= 0 for i in ints) or len(size) != len(stride):
        raise PklError(f"a tensor with bad geometry (offset {offset!r}, size {size!r}, stride {stride!r})")
    if backward_hooks or metadata:
        raise PklError("a tensor with backward hooks or python metadata (not part of a state dict)")
    last = offset + sum((n - 1) * s for n, s in zip(size, stride)) if all(size) else offset - 1
    if last >= storage.numel:
        raise PklError(f"a tensor reaching element {last} of a storage of {storage.numel}")
    tensor = torch.empty(0, dtype=storage.dtype).set_(
        storage.flat.untyped_storage(), offset, tuple(size), tuple(stride)
    )
    tensor.requires_grad = bool(requires_grad)
    return tensor


class RestrictedUnpickler(pickle.Unpickler):
    """pickle.Unpickler whose globals come only from `allowed` ("module.name" -> object) and whose persistent ids
    go to `persistent` (None: refused)."""

    def __init__(self, file, allowed: dict[str, Any], persistent=None):
        super().__init__(file)
        self.allowed, self.persistent = allowed, persistent

    def find_class(self, module: str, name: str):
        key = f"{module}.{name}"
        if key not in self.allowed:
            raise PklError(f"refused global {key} (not one of the {len(self.allowed)} this reader allows)")
        return self.allowed[key]

    def persistent_load(self, pid):
        if self.persistent is None:
            raise PklError("refused a persistent id outside a torch legacy file's object")
        return self.persistent(pid)


def storage_from_bytes(blob) -> Storage:
    """torch.storage._load_from_bytes's job: the storage inside a nested legacy file, parsed by `read_legacy`."""
    if not isinstance(blob, bytes):
        raise PklError(f"_load_from_bytes of {type(blob).__name__}, not bytes")
    storage = read_legacy(io.BytesIO(blob), len(blob))
    if not isinstance(storage, Storage):
        raise PklError(f"a nested torch blob holding {type(storage).__name__}, not a storage")
    return storage


ALLOWED = {
    "collections.OrderedDict": collections.OrderedDict,
    "torch._utils._rebuild_tensor_v2": rebuild_tensor,
    "torch.storage._load_from_bytes": storage_from_bytes,
    **{f"torch.{name}": StorageType(name, dtype) for name, dtype in STORAGE_DTYPES.items()},
}


def read_legacy(f: io.BytesIO, size: int):
    """The object of a legacy torch.save file (format in the module docstring), its storages filled from the file."""
    plain = {}  # the magic number, version, sys_info and keys need no global
    if RestrictedUnpickler(f, plain).load() != MAGIC_NUMBER:
        raise PklError("not a torch legacy file (no magic number)")
    version = RestrictedUnpickler(f, plain).load()
    if version != PROTOCOL_VERSION:
        raise PklError(f"torch legacy protocol version {version!r}, not {PROTOCOL_VERSION}")
    sys_info = RestrictedUnpickler(f, plain).load()
    if not isinstance(sys_info, dict) or sys_info.get("little_endian") is not True:
        raise PklError(f"a big-endian or unmarked torch legacy file (sys_info {sys_info!r})")
    storages: dict[str, Storage] = {}

    def storage_of(pid) -> Storage:
        if not (isinstance(pid, tuple) and len(pid) == 6 and pid[0] == "storage"):
            kind = pid[0] if isinstance(pid, tuple) and pid else type(pid).__name__
            raise PklError(f"refused persistent id {kind!r} (only storages are read)")
        _, storage_type, key, _location, numel, view = pid  # location: every storage is read onto the CPU
        if not isinstance(storage_type, StorageType) or not isinstance(key, str) or type(numel) is not int:
            raise PklError(f"a malformed storage id ({storage_type!r}, {key!r}, {numel!r})")
        if view is not None:
            raise PklError("a storage view of the old legacy format (not written by torch >= 1.0's state dicts)")
        if numel < 0 or numel * storage_type.dtype.itemsize > size:
            raise PklError(f"storage {key} of {numel} elements, more than the file's {size} bytes hold")
        if key not in storages:
            storages[key] = Storage(storage_type.dtype, numel)
        elif storages[key].numel != numel or storages[key].dtype != storage_type.dtype:
            raise PklError(f"storage {key} named twice with different sizes or dtypes")
        return storages[key]

    result = RestrictedUnpickler(f, ALLOWED, storage_of).load()
    keys = RestrictedUnpickler(f, plain).load()
    if not isinstance(keys, list) or sorted(keys) != sorted(storages) or len(set(keys)) != len(keys):
        raise PklError(f"storage keys {keys!r} do not match the storages the object names ({sorted(storages)})")
    for key in keys:
        storage = storages[key]
        header = f.read(8)
        count = int.from_bytes(header, "little", signed=True) if len(header) == 8 else None
        if count != storage.numel:
            raise PklError(f"storage {key}: {count} elements in its header, {storage.numel} in its id")
        raw = f.read(count * storage.dtype.itemsize)
        if len(raw) != count * storage.dtype.itemsize:
            raise PklError(f"storage {key}: the file ends inside its bytes (truncated)")
        storage.fill(raw)
    return result


def loads(data: bytes):
    """The object of `data`: a pickle of state dicts and tensors (their models/*.pkl) or a legacy torch.save file."""
    try:
        try:
            legacy = RestrictedUnpickler(io.BytesIO(data), {}).load() == MAGIC_NUMBER
        except PklError:  # the first pickle names a global: not a legacy file's magic number
            legacy = False
        if legacy:
            return read_legacy(io.BytesIO(data), len(data))
        return RestrictedUnpickler(io.BytesIO(data), ALLOWED).load()
    except PklError:
        raise
    except Exception as error:  # whatever a malformed pickle makes the unpickler raise: one line
        text = (str(error).splitlines() or [""])[0]
        raise PklError(f"not a readable pickle ({type(error).__name__}: {text})") from None


def load(path: str):
    """`loads` of a file; a missing or unreadable file is a PklError too."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as error:
        raise PklError(f"{path}: {error.strerror or error}") from None
    if data[:2] == b"PK":
        raise PklError(f"{path}: a zip archive (today's torch.save format), not the authors' pickle")
    try:
        return loads(data)
    except PklError as error:
        raise PklError(f"{path}: {error}") from None
