"""The authors' released agents: analysis/authors_pkl.py reads their .pkl files without running pickle code.

CI has no copy of their models (github MIMUW-RL/spp-rl at 939f56b, models/*.pkl), so every file here is built in
the test: by torch.save in the legacy format, by pickle.dumps of tensors (how their rl.py RL.save wrote theirs),
or by hand, to carry a payload.
"""

import builtins
import collections
import contextlib
import io
import os
import pickle

import pytest
import torch

from analysis import authors_pkl


class Payload:
    """Pickles as a call of `func(*args)`: unpickled with plain pickle, it would run."""

    def __init__(self, func, *args):
        self.func, self.args = func, args

    def __reduce__(self):
        return self.func, self.args


def legacy_blob(obj) -> bytes:
    buffer = io.BytesIO()
    torch.save(obj, buffer, _use_new_zipfile_serialization=False)
    return buffer.getvalue()


def smuggled_blob(payload) -> bytes:
    """A nested legacy file whose object pickle (the 4th) is `payload`, with a genuine magic, version and sys_info."""
    head = b"".join(
        pickle.dumps(x, protocol=2)
        for x in (authors_pkl.MAGIC_NUMBER, authors_pkl.PROTOCOL_VERSION, {"little_endian": True})
    )
    return head + pickle.dumps(payload, protocol=2) + pickle.dumps([], protocol=2)


def payload_pickle(case: str, target) -> tuple[bytes, str]:
    """A pickle that, unpickled by pickle itself, creates `target`; and the global the reader must refuse."""
    if case == "open":
        func, args = builtins.open, (str(target), "w")
    else:
        func, args = os.system, (f"touch {target}",)
    payload = Payload(func, *args)
    named = f"{func.__module__}.{func.__name__}"  # io.open, posix.system
    if case == "smuggled-in-load-from-bytes":  # their files' own route: a storage through _load_from_bytes
        payload = Payload(torch.storage._load_from_bytes, smuggled_blob(payload))
    return pickle.dumps({"obs_mean": payload}, protocol=4), named


@pytest.mark.parametrize("case", ["open", "system", "smuggled-in-load-from-bytes"])
def test_a_pkl_whose_payload_would_create_a_file_is_refused_and_the_file_is_not_created(tmp_path, case):
    proof = tmp_path / "proof"  # the payload is live: plain pickle runs it
    with contextlib.suppress(Exception):  # whatever comes after the payload has run
        pickle.loads(payload_pickle(case, proof)[0])
    assert proof.exists()
    target = tmp_path / "created"
    data, named = payload_pickle(case, target)
    path = tmp_path / "model.pkl"
    path.write_bytes(data)
    with pytest.raises(authors_pkl.PklError) as error:
        authors_pkl.load(str(path))
    message = str(error.value)
    assert "\n" not in message and f"refused global {named} " in message, message
    assert not target.exists()


def state_like_theirs() -> dict:
    """A dict like their models/*.pkl: state dicts (with _metadata), tensors of several dtypes, a strided view."""
    torch.manual_seed(0)
    actor = torch.nn.Sequential(torch.nn.Linear(5, 4), torch.nn.Tanh(), torch.nn.Linear(4, 3))
    base = torch.randn(4, 6, dtype=torch.float64)
    return {
        "actor": actor.state_dict(),
        "obs_mean": torch.randn(5),
        "min_obs": torch.zeros(5),
        "steps": torch.arange(7, dtype=torch.int64),
        "mask": torch.tensor([True, False, True]),
        "transposed": base.T,
        "column": base[1:, 2],
        "empty": torch.zeros(0, 3),
    }


def assert_same(ours, reference, where=""):
    assert type(ours) is type(reference), where
    if isinstance(reference, dict):
        assert list(ours) == list(reference), where
        assert getattr(ours, "_metadata", None) == getattr(reference, "_metadata", None), where
        for key in reference:
            assert_same(ours[key], reference[key], f"{where}/{key}")
    elif isinstance(reference, torch.Tensor):
        assert (ours.dtype, ours.shape, ours.stride()) == (reference.dtype, reference.shape, reference.stride()), where
        assert torch.equal(ours, reference), where
    else:
        assert ours == reference, where


def forbid_code_execution(monkeypatch):
    """From here on every route by which pickle or torch would run a file's code raises."""

    def refuse(*args, **kwargs):
        raise AssertionError("the reader ran pickle's or torch's own loading code")

    def no_import(name, *args, **kwargs):  # pickle's own find_class imports the global's module
        raise AssertionError(f"import of {name} while reading")

    for owner, name in [
        (torch, "load"),
        (torch.storage, "_load_from_bytes"),
        (torch._utils, "_rebuild_tensor_v2"),
        (torch.serialization, "_legacy_load"),
        (pickle, "load"),
        (pickle, "loads"),
    ]:
        monkeypatch.setattr(owner, name, refuse)
    monkeypatch.setattr(builtins, "__import__", no_import)  # undone by the caller before anything else runs


@pytest.mark.parametrize("form", ["torch.save legacy", "pickled like their files"])
def test_a_valid_legacy_file_loads_to_what_torch_gives_with_pickles_code_execution_patched_to_raise(
    tmp_path, monkeypatch, form
):
    obj = state_like_theirs()
    if form == "torch.save legacy":
        data = legacy_blob(obj)
        reference = torch.load(io.BytesIO(data), weights_only=True)
    else:  # rl.py RL.save: pickle.dump of the dict; each storage a torch.storage._load_from_bytes blob
        data = pickle.dumps(obj, protocol=4)
        assert b"_load_from_bytes" in data and b"_rebuild_tensor_v2" in data
        reference = pickle.loads(data)  # our own bytes: the reference, made before the patch
    assert_same(reference, obj)
    path = tmp_path / "model.pkl"
    path.write_bytes(data)
    forbid_code_execution(monkeypatch)
    try:
        ours = authors_pkl.load(str(path))
    finally:
        monkeypatch.undo()
    assert_same(ours, reference)
    assert isinstance(ours["actor"], collections.OrderedDict)
