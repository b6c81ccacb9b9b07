"""Read the authors' released agents (github MIMUW-RL/spp-rl at 939f56b, `models/*.pkl`) without running pickle code.

    from analysis.authors_pkl import load
    params = load("Ant_spp-td3_model.pkl")   # {"actor": OrderedDict of tensors, ..., "max_obs": tensor, "acm": ...}

Their `rltoolkit/rltoolkit/rl.py:290-299` (`RL.save`) writes `pickle.dump(params_dict)`: a dict of state dicts and
tensors (`collect_params_dict`, rl.py:272-280, ddpg.py:359-367 and the subclasses'). A tensor pickled that way
comes back through `torch._utils._rebuild_tensor_v2(storage, offset, size, stride, requires_grad, hooks)`, and its
storage through `torch.storage._load_from_bytes(blob)`, where the blob is a whole `torch.save(storage,
_use_new_zipfile_serialization=False)` file. torch 2.13's `_load_from_bytes` is `torch.load(..., weights_only=False)`:
an unrestricted unpickle, so `pickle.load` of such a file (what their notebook does) runs whatever the file says.

Here nothing in a file is run. The unpickler is pickle's pure-Python one (`pickle._Unpickler`, so that its opcodes
can be overridden in a copy of its dispatch table). Its `find_class` maps the few globals these files use to our own
reconstructors and refuses every other global, in one line that names it:

| global in the file | what it becomes here |
|---|---|
| `collections.OrderedDict` | `collections.OrderedDict` (a state dict's `_metadata` is set on it as an attribute) |
| `torch._utils._rebuild_tensor_v2` | `rebuild_tensor`: a tensor of that size, stride, offset on a storage read here |
| `torch.storage._load_from_bytes` | `storage_from_bytes`: the nested legacy file parsed here, never `torch.load` |
| `torch.FloatStorage` and the other typed storages | a dtype tag (only inside a legacy file's storage ids) |

`_load_from_bytes` is allowed only in a top-level pickle (their models/*.pkl): a legacy file's object may name the
other globals (a nested blob's, only the typed storages), so blobs never nest. BUILD is taken only as a state dict
pickles it (an OrderedDict given `{"_metadata": dict}`), the extension codes EXT1/2/4 are refused, and every storage
is allocated only once the bytes it declares are known to be in the file: the storages of one top-level file, its
nested blobs' included, may declare at most its length. Messages quote what the file holds cut short (reprlib).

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
import math
import pickle
import reprlib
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


# Every storage a file declares costs its bytes plus this much (its Python objects); all the storages one top-level
# file declares, nested blobs' included, may cost at most the file's length (`Budget`).
STORAGE_OVERHEAD = 16
SHORT = reprlib.Repr()
SHORT.maxstring = SHORT.maxother = 60
SHORT.maxlist, SHORT.maxtuple, SHORT.maxdict, SHORT.maxlevel = 6, 6, 4, 2


def short(obj) -> str:
    """A short one-line repr of whatever a file holds, for a message (reprlib: long strings and lists cut)."""
    return SHORT.repr(obj)


def short_name(text: str) -> str:
    """A global's name as the file spells it: as is when short and printable, else a short repr."""
    return text if len(text) <= 100 and text.isprintable() else short(text)


class Budget:
    """The bytes of storage a top-level file may still declare, shared by every legacy blob nested in it, so that
    however the blobs are repeated (pickle's memo) the storages' sum stays under the file's length."""

    def __init__(self, nbytes: int):
        self.left = nbytes

    def take(self, nbytes: int, key: str) -> None:
        if nbytes > self.left:
            raise PklError(f"storage {short(key)}: {nbytes} bytes, past the {self.left} the file has left to declare")
        self.left -= nbytes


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
    geometry = f"offset {short(offset)}, size {short(size)}, stride {short(stride)}"
    if not (isinstance(size, tuple) and isinstance(stride, tuple) and len(size) == len(stride)):
        raise PklError(f"a tensor with bad geometry ({geometry})")
    ints = [offset, *size, *stride]
    if not all(type(i) is int and i >= 0 for i in ints):
        raise PklError(f"a tensor with bad geometry ({geometry})")
    if any(s == 0 and n > 1 for n, s in zip(size, stride)):
        raise PklError(f"a tensor with a stride of 0 on a dim of more than one element ({geometry})")
    numel = math.prod(size)
    if numel > storage.numel:
        raise PklError(f"a tensor of {numel} elements over a storage of {storage.numel} ({geometry})")
    last = offset + sum((n - 1) * s for n, s in zip(size, stride)) if numel else offset - 1
    if last >= storage.numel:
        raise PklError(f"a tensor reaching element {last} of a storage of {storage.numel}")
    if backward_hooks or metadata:
        raise PklError("a tensor with backward hooks or python metadata (not part of a state dict)")
    tensor = torch.empty(0, dtype=storage.dtype).set_(storage.flat.untyped_storage(), offset, size, stride)
    tensor.requires_grad = bool(requires_grad)
    return tensor


class RestrictedUnpickler(pickle._Unpickler):
    """pickle's pure-Python unpickler whose globals come only from `allowed` ("module.name" -> object), whose
    persistent ids go to `persistent` (None: refused), and which refuses the opcodes no state dict needs.

    BUILD (`__setstate__` or a `__dict__` update of the object below it) is taken only in the one shape a state dict
    pickles: an OrderedDict given `{"_metadata": dict}`. The extension codes EXT1/EXT2/EXT4 (copyreg's registry, which
    bypasses find_class) are refused. The opcodes are changed in this class's own copy of the dispatch table; pickle's
    `_Unpickler.dispatch` is left as it is.
    """

    dispatch = dict(pickle._Unpickler.dispatch)

    def __init__(self, file, allowed: dict[str, Any], persistent=None):
        super().__init__(file)
        self.allowed, self.persistent = allowed, persistent

    def find_class(self, module: str, name: str):
        key = f"{module}.{name}"
        if key not in self.allowed:
            raise PklError(f"refused global {short_name(key)} (not one of the {len(self.allowed)} this reader allows)")
        return self.allowed[key]

    def persistent_load(self, pid):
        if self.persistent is None:
            raise PklError("refused a persistent id outside a torch legacy file's object")
        return self.persistent(pid)

    def load_build(self):
        state = self.stack.pop()
        inst = self.stack[-1]
        metadata = state.get("_metadata") if type(state) is dict and list(state) == ["_metadata"] else None
        if type(inst) is not collections.OrderedDict or not isinstance(metadata, dict):
            raise PklError(f"refused BUILD of {type(inst).__name__} (only a state dict's OrderedDict and _metadata)")
        inst._metadata = metadata

    def refuse_extension(self):
        raise PklError("refused an extension code (EXT1/EXT2/EXT4: copyreg's registry, not a named global)")

    dispatch[pickle.BUILD[0]] = load_build
    for _opcode in (pickle.EXT1, pickle.EXT2, pickle.EXT4):
        dispatch[_opcode[0]] = refuse_extension
    del _opcode


STORAGE_TYPES = {f"torch.{name}": StorageType(name, dtype) for name, dtype in STORAGE_DTYPES.items()}
# A legacy file's object: state dicts and tensors over its storages (never a nested blob: torch.save writes none).
LEGACY_ALLOWED = {
    "collections.OrderedDict": collections.OrderedDict,
    "torch._utils._rebuild_tensor_v2": rebuild_tensor,
    **STORAGE_TYPES,
}


def storage_from_bytes(blob, budget: Budget) -> Storage:
    """torch.storage._load_from_bytes's job: the storage inside a nested legacy file, parsed by `read_legacy`.
    Its object may name only the typed storages: a blob in a blob is refused."""
    if not isinstance(blob, bytes):
        raise PklError(f"_load_from_bytes of {type(blob).__name__}, not bytes")
    storage = read_legacy(io.BytesIO(blob), len(blob), STORAGE_TYPES, budget)
    if not isinstance(storage, Storage):
        raise PklError(f"a nested torch blob holding {type(storage).__name__}, not a storage")
    return storage


def allowed(budget: Budget) -> dict[str, Any]:
    """The globals of a top-level pickle: LEGACY_ALLOWED and _load_from_bytes, its storages charged to `budget`."""
    return {**LEGACY_ALLOWED, "torch.storage._load_from_bytes": lambda blob: storage_from_bytes(blob, budget)}


def read_legacy(f: io.BytesIO, size: int, objects: dict[str, Any], budget: Budget):
    """The object of a legacy torch.save file (format in the module docstring) of `size` bytes, its storages filled
    from the file; its object pickle may name the globals in `objects`.

    A storage is allocated only once the file is known to have its bytes: the storages declared so far, with their
    8-byte headers, must fit in what is left of the file after the object pickle's read position, and in `budget`.
    """
    plain = {}  # the magic number, version, sys_info and keys need no global
    if RestrictedUnpickler(f, plain).load() != MAGIC_NUMBER:
        raise PklError("not a torch legacy file (no magic number)")
    version = RestrictedUnpickler(f, plain).load()
    if version != PROTOCOL_VERSION:
        raise PklError(f"torch legacy protocol version {short(version)}, not {PROTOCOL_VERSION}")
    sys_info = RestrictedUnpickler(f, plain).load()
    if not isinstance(sys_info, dict) or sys_info.get("little_endian") is not True:
        raise PklError(f"a big-endian or unmarked torch legacy file (sys_info {short(sys_info)})")
    storages: dict[str, Storage] = {}
    declared = 0  # the bytes the storages named so far take in the file: an 8-byte header and their elements each

    def storage_of(pid) -> Storage:
        nonlocal declared
        if not (isinstance(pid, tuple) and len(pid) == 6 and pid[0] == "storage"):
            kind = pid[0] if isinstance(pid, tuple) and pid else type(pid).__name__
            raise PklError(f"refused persistent id {short(kind)} (only storages are read)")
        _, storage_type, key, _location, numel, view = pid  # location: every storage is read onto the CPU
        if not isinstance(storage_type, StorageType) or not isinstance(key, str) or type(numel) is not int:
            raise PklError(f"a malformed storage id ({short(storage_type)}, {short(key)}, {short(numel)})")
        if view is not None:
            raise PklError("a storage view of the old legacy format (not written by torch >= 1.0's state dicts)")
        if key in storages:
            if storages[key].numel != numel or storages[key].dtype != storage_type.dtype:
                raise PklError(f"storage {short(key)} named twice with different sizes or dtypes")
            return storages[key]
        nbytes = numel * storage_type.dtype.itemsize
        left = size - f.tell()
        if numel < 0 or declared + 8 + nbytes > left:
            raise PklError(
                f"storage {short(key)} of {numel} elements: the storages named so far need more than the "
                f"{left} bytes left in the file"
            )
        budget.take(nbytes + STORAGE_OVERHEAD, key)
        declared += 8 + nbytes
        storages[key] = Storage(storage_type.dtype, numel)
        return storages[key]

    result = RestrictedUnpickler(f, objects, storage_of).load()
    keys = RestrictedUnpickler(f, plain).load()
    if not isinstance(keys, list) or sorted(keys) != sorted(storages) or len(set(keys)) != len(keys):
        raise PklError(
            f"storage keys {short(keys)} do not match the storages the object names ({short(sorted(storages))})"
        )
    for key in keys:
        storage = storages[key]
        header = f.read(8)
        count = int.from_bytes(header, "little", signed=True) if len(header) == 8 else None
        if count != storage.numel:
            raise PklError(f"storage {short(key)}: {count} elements in its header, {storage.numel} in its id")
        raw = f.read(count * storage.dtype.itemsize)
        if len(raw) != count * storage.dtype.itemsize:
            raise PklError(f"storage {short(key)}: the file ends inside its bytes (truncated)")
        storage.fill(raw)
    return result


def loads(data: bytes):
    """The object of `data`: a pickle of state dicts and tensors (their models/*.pkl) or a legacy torch.save file."""
    budget = Budget(len(data))
    try:
        try:
            legacy = RestrictedUnpickler(io.BytesIO(data), {}).load() == MAGIC_NUMBER
        except PklError:  # the first pickle names a global: not a legacy file's magic number
            legacy = False
        if legacy:
            return read_legacy(io.BytesIO(data), len(data), LEGACY_ALLOWED, budget)
        return RestrictedUnpickler(io.BytesIO(data), allowed(budget)).load()
    except PklError:
        raise
    except Exception as error:  # whatever a malformed pickle makes the unpickler raise: one line
        text = short((str(error).splitlines() or [""])[0])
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
