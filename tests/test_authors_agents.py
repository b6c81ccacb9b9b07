"""The authors' released agents: analysis/authors_pkl.py reads their .pkl files without running pickle code.

CI has no copy of their models (github MIMUW-RL/spp-rl at 939f56b, models/*.pkl), so every file here is built in
the test: by torch.save in the legacy format, by pickle.dumps of tensors (how their rl.py RL.save wrote theirs),
or by hand, to carry a payload.
"""

import builtins
import collections
import contextlib
import io
import json
import os
import pickle
import warnings

import pytest
import torch

from analysis import authors_agents, authors_pkl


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


# ----------------------------------------------------------------------------- what a crafted file must not do
class Reduce:
    """Pickles as `func(*args)`, followed by BUILD with `state` when one is given."""

    def __init__(self, func, args, state=None):
        self.func, self.args, self.state = func, args, state

    def __reduce__(self):
        return (self.func, self.args) if self.state is None else (self.func, self.args, self.state)


def float_storage_blob(numel=4) -> bytes:
    """What their files hold for each storage: a legacy torch.save of a torch.FloatStorage."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # TypedStorage is deprecated
        return legacy_blob(torch.zeros(numel).storage())


def a_storage(state=None, numel=4):
    return Reduce(torch.storage._load_from_bytes, (float_storage_blob(numel),), state)


def a_tensor(storage, size, stride, state=None):
    return Reduce(torch._utils._rebuild_tensor_v2, (storage, 0, size, stride, False, collections.OrderedDict()), state)


def legacy_head() -> bytes:
    return b"".join(
        pickle.dumps(x, protocol=2)
        for x in (authors_pkl.MAGIC_NUMBER, authors_pkl.PROTOCOL_VERSION, {"little_endian": True})
    )


def count_storage_bytes(monkeypatch) -> list:
    """The bytes of every Storage the reader allocates, appended to the list returned."""
    allocated, init = [], authors_pkl.Storage.__init__

    def counting(self, dtype, numel):
        allocated.append(numel * dtype.itemsize)
        init(self, dtype, numel)

    monkeypatch.setattr(authors_pkl.Storage, "__init__", counting)
    return allocated


def test_storages_declared_past_the_files_length_are_refused_before_they_are_allocated(monkeypatch):
    allocated = count_storage_bytes(monkeypatch)
    # A legacy file of 64 KiB naming 50 storages of almost 64 KiB each, with none of their bytes.
    size = 1 << 16

    class Id:
        def __init__(self, key):
            self.key = key

    buffer = io.BytesIO()
    buffer.write(legacy_head())
    pickler = pickle.Pickler(buffer, protocol=2)
    pickler.persistent_id = lambda o: (
        ("storage", torch.FloatStorage, str(o.key), "cpu", size // 4 - 64, None) if isinstance(o, Id) else None
    )
    pickler.dump([Id(k) for k in range(50)])
    legacy = buffer.getvalue().ljust(size, b"\0")
    # A pickle like theirs whose one 16 KiB storage blob is named 40 times (pickle's memo: the blob is in it once).
    blob = float_storage_blob(4096)
    repeated = pickle.dumps([Reduce(torch.storage._load_from_bytes, (blob,)) for _ in range(40)], protocol=4)
    assert len(repeated) < 2 * len(blob)
    for data in (legacy, repeated):
        allocated.clear()
        with pytest.raises(authors_pkl.PklError, match="bytes left in the file|left to declare"):
            authors_pkl.loads(data)
        assert sum(allocated) <= len(data)


@pytest.mark.parametrize("target", ["storage numel", "tensor setstate", "storage type", "rebuild defaults"])
def test_build_is_refused_except_a_state_dicts_metadata(target):
    defaults = authors_pkl.rebuild_tensor.__defaults__
    if target == "storage numel":  # raise a storage's numel after its bounds check, then a tensor over it
        data = pickle.dumps({"w": a_tensor(a_storage({"numel": 1 << 16}), (1 << 16,), (1,))}, protocol=4)
    elif target == "tensor setstate":  # Tensor.__setstate__((storage, offset, size, stride)) is an unchecked set_
        source = a_tensor(a_storage(), (4,), (1,))
        data = pickle.dumps({"w": a_tensor(a_storage(), (4,), (1,), (source, 0, (1 << 16,), (1,)))}, protocol=4)
    elif target == "storage type":  # the module's shared torch.FloatStorage, its __dict__ updated
        data = b"\x80\x02ctorch\nFloatStorage\n}X\x05\x00\x00\x00dtypeX\x06\x00\x00\x00poisonsb."
    else:  # the allowed rebuild function, its __defaults__ set through BUILD's slot state
        data = b"\x80\x02ctorch._utils\n_rebuild_tensor_v2\nN}X\x0c\x00\x00\x00__defaults__K\x01\x85s\x86b."
    with pytest.raises(authors_pkl.PklError, match="^refused BUILD of "):
        authors_pkl.loads(data)
    assert authors_pkl.rebuild_tensor.__defaults__ == defaults
    assert all(t.dtype == authors_pkl.STORAGE_DTYPES[t.name] for t in authors_pkl.STORAGE_TYPES.values())
    assert torch.equal(authors_pkl.loads(pickle.dumps({"w": torch.ones(3)}, protocol=4))["w"], torch.ones(3))
    # The opcodes are overridden in the reader's own copy of the pure-Python unpickler's table, not in pickle's.
    for opcode, name in [(pickle.BUILD, "load_build"), (pickle.EXT1, "load_ext1"), (pickle.EXT4, "load_ext4")]:
        assert pickle._Unpickler.dispatch[opcode[0]] is getattr(pickle._Unpickler, name)
        assert authors_pkl.RestrictedUnpickler.dispatch[opcode[0]] is not getattr(pickle._Unpickler, name)


def test_an_extension_code_is_refused_even_when_copyregs_cache_has_it(tmp_path):
    import copyreg

    code = next(c for c in range(240, 256) if c not in copyreg._inverted_registry)
    copyreg.add_extension("posix", "system", code)
    try:
        assert pickle.loads(b"\x80\x02\x82" + bytes([code]) + b".") is os.system  # now in copyreg's cache
        target = tmp_path / "created"
        data = b"\x80\x02\x82" + bytes([code]) + pickle.dumps((f"touch {target}",), protocol=2)[2:-1] + b"R."
        with pytest.raises(authors_pkl.PklError, match="^refused an extension code"):
            authors_pkl.loads(data)
        assert not target.exists()
    finally:
        copyreg.remove_extension("posix", "system", code)


@pytest.mark.parametrize("where", ["in a nested blob", "in a legacy file"])
def test_blobs_do_not_nest(where):
    inner = Reduce(torch.storage._load_from_bytes, (float_storage_blob(),))
    if where == "in a nested blob":
        data = pickle.dumps({"w": Reduce(torch.storage._load_from_bytes, (smuggled_blob(inner),))}, protocol=4)
    else:
        data = legacy_head() + pickle.dumps({"w": inner}, protocol=2) + pickle.dumps([], protocol=2)
    with pytest.raises(authors_pkl.PklError, match="^refused global torch.storage._load_from_bytes "):
        authors_pkl.loads(data)


@pytest.mark.parametrize("size, stride", [((10**9, 10**9), (0, 0)), ((4, 3), (1, 0)), ((2, 3), (1, 1)), ((2,), (4,))])
def test_a_tensor_needs_a_storage_as_big_as_it(size, stride):
    data = pickle.dumps({"w": a_tensor(a_storage(numel=4), size, stride)}, protocol=4)
    with pytest.raises(authors_pkl.PklError, match="^a tensor (with a stride of 0|of 6 elements|reaching)"):
        authors_pkl.loads(data)


def test_a_message_quotes_the_file_cut_short():
    data = b"".join(
        pickle.dumps(x, protocol=2)
        for x in (authors_pkl.MAGIC_NUMBER, authors_pkl.PROTOCOL_VERSION, {"little_endian": False, "x": "A\n" * 10**5})
    )
    with pytest.raises(authors_pkl.PklError, match="^a big-endian") as error:
        authors_pkl.loads(data)
    assert len(str(error.value)) < 300 and "\n" not in str(error.value)


# ----------------------------------------------------------------------------- analysis/authors_agents.py
def fake_agent(path, obs_dim=111, plan_dim=111, action_dim=8, algo="td3", seed=0):
    """A file shaped like their models/*.pkl (rl.py RL.save: pickle.dump of collect_params_dict), random weights."""
    torch.manual_seed(seed)
    actor = (authors_agents.SACActor if algo == "sac" else authors_agents.Actor)(obs_dim, plan_dim)
    cm = authors_agents.BasicAcM(obs_dim + plan_dim, action_dim)
    with torch.no_grad():
        cm.t.fill_(0.7)
        cm.t1.uniform_(0.5, 1.5)
    lo = -torch.rand(obs_dim)
    lo[-5:] = 0.0  # constant dims, min == max, as their zero contact forces
    hi = lo + torch.rand(obs_dim) * (torch.arange(obs_dim) < obs_dim - 5)
    params = {"actor": actor.state_dict(), "critic_1": {}, "obs_mean": torch.zeros(obs_dim)}
    params.update(obs_std=torch.ones(obs_dim), min_obs=lo, max_obs=hi, acm=cm.state_dict())
    path.write_bytes(pickle.dumps(params, protocol=4))
    return params


def test_their_cm_is_our_cm_arch_authors():
    import numpy as np

    import spp_td3

    torch.manual_seed(1)
    theirs = authors_agents.BasicAcM(9 + 4, 3)
    with torch.no_grad():
        theirs.t.fill_(0.3)
        theirs.t1.copy_(torch.tensor([0.5, 2.0, 1.5]))
    ours = spp_td3.ControlModel(9, 4, -np.ones(3), np.ones(3), arch="authors")
    names = {"fc1": "fc1", "fc2": "fc2", "fc21": "skip", "fc3": "out", "t": "skip_gain", "t1": "out_scale"}
    ours.load_state_dict(
        {k.replace(k.split(".")[0], names[k.split(".")[0]], 1): v for k, v in theirs.state_dict().items()}
    )
    s, z = torch.randn(6, 9), torch.randn(6, 4)
    assert torch.allclose(theirs(torch.cat([s, z], 1)), ours(s, z), atol=1e-6)


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_the_agent_acts_as_their_test_path_computes_by_hand(tmp_path, algo):
    path = tmp_path / f"Ant_spp-{algo}_model.pkl"
    p = fake_agent(path, algo=algo)
    params, sizes = authors_agents.read_agent(str(path), algo)
    agent = authors_agents.build(params, algo, sizes, list(range(111)))
    obs = torch.randn(111, dtype=torch.float64).numpy()
    z, action = agent.plan_and_act(obs)
    a, c = p["actor"], p["acm"]
    s = torch.tensor(obs, dtype=torch.float32)
    head = "fc_prob" if algo == "sac" else "fc3"
    h = torch.relu(a["fc2.weight"] @ torch.relu(a["fc1.weight"] @ s + a["fc1.bias"]) + a["fc2.bias"])
    u = torch.tanh(a[f"{head}.weight"] @ h + a[f"{head}.bias"])
    expected_z = (p["max_obs"] + p["min_obs"]) / 2 + u * (p["max_obs"] - p["min_obs"]) / 2  # memory.py denormalize
    x = torch.cat([s, expected_z])
    h1 = torch.tanh(c["fc1.weight"] @ x + c["fc1.bias"])
    h2 = torch.tanh(c["fc2.weight"] @ h1 + c["fc2.bias"] + c["t"] * (c["fc21.weight"] @ x + c["fc21.bias"]))
    expected_a = c["t1"] * torch.tanh(c["fc3.weight"] @ h2 + c["fc3.bias"])
    assert torch.allclose(torch.from_numpy(z), expected_z, atol=1e-5)
    assert torch.allclose(torch.from_numpy(action), expected_a, atol=1e-5)
    assert (z[-5:] == p["min_obs"][-5:].numpy()).all()  # a constant dim is planned at its constant


def test_command_runs_episodes_and_writes_what_paths_reads(tmp_path, capsys):
    from analysis import paths

    path = tmp_path / "Ant_spp-td3_model.pkl"
    fake_agent(path)
    out, summary_path = tmp_path / "out", tmp_path / "summary.json"
    argv = [str(path), "--episodes", "1", "--seed", "3", "--save-trajectories", "--out", str(out)]
    summary = authors_agents.main(argv + ["--json", str(summary_path)])
    printed = capsys.readouterr().out
    assert "env AntZeroContacts-v1: observation 111, action 8" in printed and "early ends" in printed
    assert summary == json.loads(summary_path.read_text())
    assert len(summary["returns"]) == 1 and summary["env"] == "AntZeroContacts-v1"
    assert summary["early_ends"] == [n < 1000 for n in summary["lengths"]]
    t = paths.read_trajectory(str(out / "trajectories" / "step_000000000.npz"))
    assert len(t["obs"]) == sum(summary["lengths"]) and list(t["target_dims"]) == list(range(111))
    assert paths.read_env_id(str(out)) == "AntZeroContacts-v1"
    again = authors_agents.main(argv)  # seeded: the same episodes again
    assert again["returns"] == summary["returns"]


@pytest.mark.parametrize("case", ["missing", "not a pkl", "refused global", "size mismatch", "wrong name"])
def test_command_bad_input_is_one_line(tmp_path, capsys, case):
    path = tmp_path / "Ant_spp-td3_model.pkl"
    if case == "not a pkl":
        path.write_text("not a pickle at all")
    elif case == "refused global":
        path.write_bytes(payload_pickle("system", tmp_path / "created")[0])
    elif case == "size mismatch":
        fake_agent(path, obs_dim=27, plan_dim=27)  # gymnasium Ant-v4's 27 dims, not the authors' 111
    elif case == "wrong name":
        path = tmp_path / "Walker_spp-td3_model.pkl"
        fake_agent(path)
    with pytest.raises(SystemExit) as exit_info:
        authors_agents.main([str(path), "--episodes", "1"])
    err = capsys.readouterr().err
    assert exit_info.value.code not in (0, None)
    assert len(err.strip().splitlines()) == 1 and err.startswith("error: ") and "Traceback" not in err, err
    assert not (tmp_path / "created").exists()
