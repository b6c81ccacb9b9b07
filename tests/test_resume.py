"""Long runs survive: a run killed at any point and resumed writes what the uninterrupted run writes, byte for byte.

The kills come from inside the env (conftest.SelfKilling: SIGKILL in env step $SPP_KILL_AT_STEP), so the
scripts cannot prepare for them. The runs are CPU, one torch thread, the fifo buffer smaller than the run, so
the ring overwrites rows, final states and checkpoint chunks.
"""

import errno
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

import harness
import spp_ddpg
import spp_sac
import spp_td3

SCRIPTS = {"spp_td3.py": spp_td3, "spp_ddpg.py": spp_ddpg, "spp_sac.py": spp_sac}
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV = "conftest:KillablePendulum-v0"  # Pendulum-v1: episodes of exactly 200 steps, so boundaries are known
RUN = [
    "--env",
    ENV,
    "--total-timesteps",
    "1200",
    "--random-samples",
    "300",
    "--eval-every",
    "200",
    "--eval-episodes",
    "2",
    "--batch-size",
    "32",
    "--cm-batch-size",
    "32",
    "--gradient-steps",
    "10",
    "--cm-update-every",
    "100",
    "--cm-update-batches",
    "5",
    "--buffer-mode",
    "fifo",
    "--buffer-size",
    "320",
    "--quiet",
]
MODES = {"spp": [], "vanilla": ["--vanilla"]}


def start(script, *flags, kill_at=None):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("SPP_KILL_AT_STEP", None)
    if kill_at is not None:
        env["SPP_KILL_AT_STEP"] = str(kill_at)
    return subprocess.Popen(
        [sys.executable, os.path.join(ROOT, script), *flags],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def run(script, *flags, kill_at=None):
    process = start(script, *flags, kill_at=kill_at)
    out, err = process.communicate(timeout=600)
    return process.returncode, out, err


def assert_same_run(a, b):
    """Byte-identical eval.csv and the same final networks, optimiser-free model.pt compared tensor by tensor."""
    assert (a / "eval.csv").read_bytes() == (b / "eval.csv").read_bytes()
    ma, mb = (torch.load(d / "model.pt", weights_only=True) for d in (a, b))
    assert ma.keys() == mb.keys()
    for key, value in ma.items():
        if isinstance(value, dict):
            for name, tensor in value.items():
                assert torch.equal(tensor, mb[key][name]), (key, name)
        else:
            assert torch.equal(value, mb[key]) if torch.is_tensor(value) else value == mb[key], key


@pytest.fixture(scope="module")
def references(tmp_path_factory):
    """One uninterrupted run per script and mode, made on first use."""
    made = {}

    def reference(script, mode):
        if (script, mode) not in made:
            d = tmp_path_factory.mktemp("reference") / f"{script}-{mode}"
            code, _, err = run(script, *RUN, *MODES[mode], "--run-dir", str(d))
            assert code == 0, err
            made[script, mode] = d
        return made[script, mode]

    return reference


# (kill step, checkpoint every): 690 lies inside an episode and resumes from the checkpoint at 500, 100 steps
# into an episode (its actions replayed); 800 is the step that ends the fourth episode, before its reset, and
# resumes from the checkpoint at 600, taken at an episode boundary.
KILLS = {"inside an episode": (690, 250), "at an episode boundary": (800, 200)}


@pytest.mark.parametrize("where", list(KILLS))
@pytest.mark.parametrize("mode", list(MODES))
@pytest.mark.parametrize("script", list(SCRIPTS))
@pytest.mark.slow  # a long identity or reference run: not in the quick tier
def test_sigkill_then_resume_gives_the_uninterrupted_eval_csv(tmp_path, references, script, mode, where):
    kill_at, every = KILLS[where]
    d = tmp_path / "run"
    code, _, _ = run(script, *RUN, *MODES[mode], "--run-dir", str(d), "--checkpoint-every", str(every), kill_at=kill_at)
    assert code == -signal.SIGKILL
    assert not (d / "model.pt").exists()
    evaluated = [line.split(",")[0] for line in (d / "eval.csv").read_text().splitlines()[1:]]
    assert evaluated == [str(s) for s in range(400, kill_at, 200)]  # the killed run got this far, no further
    code, _, err = run(script, "--resume", str(d))
    assert code == 0, err
    assert_same_run(references(script, mode), d)


@pytest.mark.parametrize(
    "script, sig", [("spp_td3.py", signal.SIGTERM), ("spp_ddpg.py", signal.SIGUSR1), ("spp_sac.py", signal.SIGINT)]
)
def test_a_signal_checkpoints_and_stops_with_how_to_resume(tmp_path, references, script, sig):
    d = tmp_path / "run"
    process = start(script, *RUN, "--run-dir", str(d))
    deadline = time.time() + 300
    while len((d / "eval.csv").read_text().splitlines() if (d / "eval.csv").exists() else []) < 2:
        assert process.poll() is None and time.time() < deadline, "the run ended before the signal"
        time.sleep(0.02)
    process.send_signal(sig)  # after the first evaluation, at whatever step the run is in
    _, err = process.communicate(timeout=300)
    assert process.returncode == 128 + sig, err
    assert f"stopped by {sig.name} at env step" in err and f"--resume {d}" in err
    assert (d / "checkpoint" / "state.pt").exists() and not (d / "model.pt").exists()
    code, _, err = run(script, "--resume", str(d))
    assert code == 0, err
    assert_same_run(references(script, "spp"), d)


def test_resume_before_the_first_checkpoint_starts_again_and_matches(tmp_path, references):
    d = tmp_path / "run"
    code, _, _ = run("spp_td3.py", *RUN, "--run-dir", str(d), kill_at=350)  # first checkpoint due at 10000
    assert code == -signal.SIGKILL and not (d / "checkpoint").exists()
    code, _, err = run("spp_td3.py", "--resume", str(d))
    assert code == 0 and "no checkpoint yet" in err, err
    assert_same_run(references("spp_td3.py", "spp"), d)


def test_resuming_a_finished_run_changes_nothing(references, tmp_path):
    d = tmp_path / "run"
    shutil.copytree(references("spp_td3.py", "spp"), d)
    before = {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()}
    code, out, _ = run("spp_td3.py", "--resume", str(d))
    assert code == 0 and "finished at env step 1200" in out
    assert {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()} == before


def test_contradicting_flags_are_refused_with_every_differing_field(references, tmp_path):
    d = tmp_path / "run"
    shutil.copytree(references("spp_td3.py", "spp"), d)
    code, _, err = run("spp_td3.py", "--resume", str(d), "--seed", "9", "--learning-rate", "0.5", "--quiet")
    assert code == 2 and err.count("\n") == 1
    assert (
        "flags contradict the run's config: --seed (run: 1, given: 9), --learning-rate (run: 0.0001, given: 0.5)" in err
    )
    code, _, err = run("spp_td3.py", "--resume", str(d), "--env", ENV, "--total-timesteps", "1200", "--quiet")
    assert code == 0, err  # flags that agree with the config are fine


@pytest.mark.parametrize("damage", ["truncated", "garbage", "missing chunk"])
def test_a_damaged_checkpoint_is_one_line_and_kept(references, tmp_path, damage):
    d = tmp_path / "run"
    shutil.copytree(references("spp_td3.py", "spp"), d)
    state = d / "checkpoint" / "state.pt"
    if damage == "truncated":
        state.write_bytes(state.read_bytes()[:5000])
    elif damage == "garbage":
        state.write_bytes(b"not a checkpoint")
    else:
        for chunk in (d / "checkpoint" / "buffer").iterdir():
            chunk.unlink()
    kept = state.read_bytes()
    code, _, err = run("spp_td3.py", "--resume", str(d))
    refused = "is unreadable" if damage != "missing chunk" else "is not one this version of spp_td3.py resumes"
    assert code == 1 and err.count("\n") == 1 and err.startswith(f"error: checkpoint {state} {refused}"), err
    assert "Traceback" not in err and state.read_bytes() == kept


def test_overwrite_replaces_only_the_earlier_run_files(references, tmp_path):
    d = tmp_path / "run"
    shutil.copytree(references("spp_td3.py", "spp"), d)
    (d / "launcher.log").write_text("mine\n")
    code, _, err = run("spp_td3.py", *RUN, "--run-dir", str(d), "--seed", "2")
    assert code == 2 and "already holds a run" in err and f"--resume {d}" in err
    code, _, err = run("spp_td3.py", *RUN, "--run-dir", str(d), "--seed", "2", "--overwrite")
    assert code == 0, err
    assert (d / "launcher.log").read_text() == "mine\n"
    assert (d / "eval.csv").read_bytes() != (references("spp_td3.py", "spp") / "eval.csv").read_bytes()
    assert len(list(d.glob("events.out.tfevents.*"))) == 1  # the earlier run's scalars went with it


@pytest.mark.parametrize("script", list(SCRIPTS))
def test_a_full_disk_stops_with_one_line_and_the_last_checkpoint_resumes(
    tmp_path, capsys, monkeypatch, references, script
):
    spp, d = SCRIPTS[script], tmp_path / "run"
    args = spp.parse_args([*RUN, "--run-dir", str(d), "--checkpoint-every", "250"])
    real_fsync, calls = os.fsync, []

    def fsync_fills_up(fd):  # the disk fills during the third checkpoint (at env step 750)
        calls.append(fd)
        if os.path.realpath(f"/proc/self/fd/{fd}").startswith(str(d / "checkpoint" / "buffer" / "replay-000000000500")):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync_fills_up)
    with pytest.raises(SystemExit) as exit_info:
        spp.train(args)
    monkeypatch.undo()
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert exit_info.value.code == 1 and len(err) == 1
    assert "No space left on device" in err[0] and "the last checkpoint is at env step 500" in err[0]
    code, _, err = run(script, "--resume", str(d))
    assert code == 0, err
    assert_same_run(references(script, "spp"), d)


def test_a_read_only_run_directory_is_one_line_and_loses_nothing(tmp_path, capsys, monkeypatch):
    d = tmp_path / "run"
    code, _, _ = run("spp_td3.py", *RUN, "--run-dir", str(d), "--checkpoint-every", "250", kill_at=690)
    assert code == -signal.SIGKILL
    kept = {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()}
    real_open = open

    def read_only(path, mode="r", *args, **kwargs):  # root ignores chmod: refuse writes as a ro mount would
        if str(path).startswith(str(d)) and any(c in mode for c in "wax+"):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        return real_open(path, mode, *args, **kwargs)

    monkeypatch.setattr("builtins.open", read_only)
    with pytest.raises(SystemExit) as exit_info:
        spp_td3.train(spp_td3.parse_args(["--resume", str(d)]))
    monkeypatch.undo()
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert exit_info.value.code == 1 and len(err) == 1 and "Read-only file system" in err[0], err
    assert {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()} == kept


@pytest.mark.slow  # a long identity or reference run: not in the quick tier
def test_fault_injection_survives_random_kills(tmp_path):
    """benchmarks/fault_injection.py: SIGKILL at random moments (checkpoint writes included), resume, compare."""
    result = subprocess.run(
        [
            sys.executable,
            os.path.join(ROOT, "benchmarks", "fault_injection.py"),
            "--scripts",
            "spp_td3.py",
            "--kills",
            "4",
            "--out",
            str(tmp_path),
            "--seed",
            "3",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "spp_td3.py" in result.stdout and "identical" in result.stdout


@pytest.mark.parametrize("script", list(SCRIPTS))
@pytest.mark.slow  # a long identity or reference run: not in the quick tier
def test_sigkill_then_resume_under_the_authors_protocol(tmp_path, script):
    # Their schedule: 300 pre-training steps on top of 1200 frames, epochs ending at episode ends (every 200 env
    # steps here), collection stopping at the episode start where D holds 1000, then train-only frames.
    flags = [
        *RUN,
        "--protocol",
        "authors",
        "--buffer-mode",
        "stop",
        "--buffer-size",
        "1000",
        "--normalize-every",
        "200",
    ]
    reference, d = tmp_path / "reference", tmp_path / "run"
    code, _, err = run(script, *flags, "--run-dir", str(reference))
    assert code == 0, err
    frames = [int(line.split(",")[0]) for line in (reference / "eval.csv").read_text().splitlines()[1:]]
    assert frames == [300, 500, 700, 900, 1100, 1300]  # epoch ends: episode ends, then every 200 train-only frames
    code, _, _ = run(script, *flags, "--run-dir", str(d), "--checkpoint-every", "250", kill_at=690)
    assert code == -signal.SIGKILL
    code, _, err = run(script, "--resume", str(d))
    assert code == 0, err
    assert_same_run(reference, d)


# ----------------------------------------------------------------------------- what a resume trusts
class CreatesAFile:
    """Unpickling it would create `path`: what a crafted checkpoint does to a reader that unpickles objects."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def snapshot(d):
    """Every file under d, by relative path, with its bytes."""
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    """Per script, an SPP run SIGKILLed at env step 690 with its checkpoint at 500: a run waiting to be resumed."""
    made = {}

    def killed_run(script):
        if script not in made:
            d = tmp_path_factory.mktemp("killed") / script
            code, _, err = run(script, *RUN, "--run-dir", str(d), "--checkpoint-every", "250", kill_at=690)
            assert code == -signal.SIGKILL, err
            made[script] = d
        return made[script]

    return killed_run


def refused(script, d):
    """Resume d: (exit code, its stderr), checking that it said one line and that d was left as it was."""
    before = snapshot(d)
    code, _, err = run(script, "--resume", str(d))
    assert snapshot(d) == before
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return code, err


@pytest.mark.parametrize("script", list(SCRIPTS))
def test_a_crafted_checkpoint_is_refused_and_nothing_in_it_runs(tmp_path, killed, script):
    d, marker = tmp_path / "run", tmp_path / "created-by-the-checkpoint"
    shutil.copytree(killed(script), d)
    torch.save(
        {
            "format": torch.load(d / "checkpoint" / "state.pt", weights_only=True)["format"],
            "loop": CreatesAFile(marker),
        },
        d / "checkpoint" / "state.pt",
    )
    code, err = refused(script, d)
    assert code == 1 and "holds objects beyond tensors and plain values" in err and "nothing in it was run" in err
    assert not marker.exists()


def damage_state(d, change):
    state = torch.load(d / "checkpoint" / "state.pt", weights_only=True)
    change(state)
    torch.save(state, d / "checkpoint" / "state.pt")


def agent_of(state):
    return next(iter(state["learners"].values()))["agent"]


def first_weight(state):
    return next(iter(agent_of(state)["modules"]["actor"]))


def damage_chunk(d, change):
    chunk = sorted((d / "checkpoint" / "buffer").iterdir())[0]
    with np.load(chunk) as data:
        arrays = dict(data)
    change(arrays)
    with open(chunk, "wb") as f:
        np.savez(f, **arrays)


DAMAGES = {
    "a wrong shape": lambda d: damage_state(
        d, lambda s: agent_of(s)["modules"]["actor"].__setitem__(first_weight(s), torch.zeros(3, 3))
    ),
    "a wrong dtype": lambda d: damage_state(
        d,
        lambda s: agent_of(s)["modules"]["actor"].__setitem__(
            first_weight(s), agent_of(s)["modules"]["actor"][first_weight(s)].double()
        ),
    ),
    "a missing key": lambda d: damage_state(d, lambda s: s.pop("rng")),
    "an unknown key": lambda d: damage_state(d, lambda s: s.__setitem__("extra", 1)),
    "another version's format": lambda d: damage_state(d, lambda s: s["format"].__setitem__("version", 1)),
    "an optimiser moment of the wrong shape": lambda d: damage_state(
        d,
        lambda s: next(iter(next(iter(agent_of(s)["optimizers"].values()))["state"].values())).__setitem__(
            "exp_avg", torch.zeros(2)
        ),
    ),
    "a chunk name outside the checkpoint": lambda d: damage_state(
        d, lambda s: s["chunks"].__setitem__("replay", [("../../eval.csv", 500)])
    ),
    "a chunk of another dtype": lambda d: damage_chunk(
        d, lambda a: a.__setitem__("rows", a["rows"].astype(np.float64))
    ),
    "a chunk of another width": lambda d: damage_chunk(d, lambda a: a.__setitem__("rows", a["rows"][:, :-1])),
    "buffer counters beyond the buffer": lambda d: damage_state(
        d, lambda s: s["buffers"]["replay"].__setitem__("ptr", 10**6)
    ),
}


@pytest.mark.parametrize("damage", list(DAMAGES))
def test_a_malformed_checkpoint_is_refused_in_one_line_and_the_run_kept(tmp_path, killed, damage):
    d = tmp_path / "run"
    shutil.copytree(killed("spp_td3.py"), d)
    DAMAGES[damage](d)
    code, err = refused("spp_td3.py", d)
    assert code == 1 and err.startswith(
        f"error: checkpoint {d / 'checkpoint' / 'state.pt'} is not one this version of spp_td3.py resumes"
    ), err


def test_another_scripts_checkpoint_and_the_old_format_are_refused(tmp_path, killed):
    d = tmp_path / "run"
    shutil.copytree(killed("spp_td3.py"), d)
    shutil.copy(killed("spp_sac.py") / "checkpoint" / "state.pt", d / "checkpoint" / "state.pt")
    code, err = refused("spp_td3.py", d)
    assert code == 1 and "'algorithm': 'spp_sac'" in err and "another script's checkpoint" in err
    # the format before this one pickled numpy arrays (the observation, numpy's RNG state)
    damage_state(d, lambda s: None)
    state = torch.load(killed("spp_td3.py") / "checkpoint" / "state.pt", weights_only=True)
    learner = next(iter(state["learners"].values()))
    learner["obs"] = learner["obs"]["numpy"].numpy()
    torch.save(state, d / "checkpoint" / "state.pt")
    code, err = refused("spp_td3.py", d)
    assert code == 1 and "an older version of this script" in err


def test_the_undamaged_copy_resumes_to_the_uninterrupted_run(tmp_path, killed, references):
    """The control of the tests above: what they refuse is the damage, not the copy."""
    d = tmp_path / "run"
    shutil.copytree(killed("spp_td3.py"), d)
    code, _, err = run("spp_td3.py", "--resume", str(d))
    assert code == 0, err
    assert_same_run(references("spp_td3.py", "spp"), d)


def test_buffer_distribution_refuses_a_crafted_checkpoint(tmp_path, killed):
    d, marker = tmp_path / "run", tmp_path / "created-by-the-checkpoint"
    shutil.copytree(killed("spp_td3.py"), d)
    torch.save({"buffers": CreatesAFile(marker)}, d / "checkpoint" / "state.pt")
    result = subprocess.run(
        [
            sys.executable,
            os.path.join(ROOT, "analysis", "buffer_distribution.py"),
            str(d),
            str(d),
            "--out",
            str(tmp_path / "out"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode != 0 and result.stderr.count("\n") == 1, result.stderr
    assert "cannot read its replay buffer" in result.stderr and "beyond tensors" in result.stderr
    assert not marker.exists()


def test_readers_of_model_pt_refuse_a_crafted_one(tmp_path, references):
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import fault_injection

    d, marker = tmp_path / "run", tmp_path / "created-by-the-model"
    shutil.copytree(references("spp_td3.py", "spp"), d)
    torch.save({"actor": CreatesAFile(marker)}, d / "model.pt")
    with pytest.raises(pickle.UnpicklingError):
        fault_injection.same_models(str(d), str(references("spp_td3.py", "spp")))
    with pytest.raises(pickle.UnpicklingError):
        torch.load(d / "model.pt", weights_only=True)  # README's way of reading a model
    assert not marker.exists()


def test_a_second_process_on_a_run_directory_refuses_until_the_first_is_gone(tmp_path, references):
    d = tmp_path / "run"
    first = start("spp_td3.py", *RUN, "--run-dir", str(d), "--checkpoint-every", "250")
    deadline = time.time() + 120
    while not (d / "checkpoint" / "state.pt").exists() and first.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    os.kill(first.pid, signal.SIGSTOP)  # it keeps its lock, and holds still while the others try
    try:
        assert first.poll() is None, "the first run ended before it could be held"
        for flags in (["--resume", str(d)], [*RUN, "--run-dir", str(d), "--overwrite"]):
            before = snapshot(d)
            code, _, err = run("spp_td3.py", *flags)
            assert code == 1 and err.count("\n") == 1, err
            assert f"run directory {d} is in use by another run (pid {first.pid})" in err
            assert snapshot(d) == before
    finally:
        os.kill(first.pid, signal.SIGKILL)
        first.communicate()
    code, _, err = run("spp_td3.py", "--resume", str(d))
    assert code == 0, err
    assert_same_run(references("spp_td3.py", "spp"), d)


@pytest.mark.parametrize("script", list(SCRIPTS))
def test_a_module_added_to_the_agent_is_checkpointed_without_being_named(script, tmp_path):
    """The checkpoint finds modules, optimisers and learnable tensors by type: a network added to the agent is
    restored on resume (not silently left at its fresh initialisation), and a checkpoint without it is refused."""
    spp = SCRIPTS[script]
    args = spp.resolve_args(spp.Args(env="Pendulum-v1", total_timesteps=1000, random_samples=300))
    env = harness.make_env(args.env)

    def agent_with_extra(seed):
        torch.manual_seed(seed)
        agent = getattr(spp, {"spp_td3.py": "SPPTD3", "spp_ddpg.py": "SPPDDPG", "spp_sac.py": "SPPSAC"}[script])(
            args, 3, env.action_space, spp.planning_target_dims(env), torch.device("cpu")
        )
        agent.extra = torch.nn.Linear(3, 4)
        agent.extra_optimizer = torch.optim.Adam(agent.extra.parameters())
        agent.extra_scale = torch.ones(4, requires_grad=True)
        agent.extra_steps = 7 * seed
        return agent

    trained = agent_with_extra(1)
    trained.extra(torch.ones(3)).sum().backward()
    trained.extra_optimizer.step()
    with torch.no_grad():
        trained.extra_scale.mul_(3)
    path = tmp_path / "agent.pt"
    torch.save(harness.to_plain(harness.agent_state(trained)), path)
    fresh = agent_with_extra(2)
    assert not torch.equal(fresh.extra.weight, trained.extra.weight)
    saved = torch.load(path, weights_only=True)
    harness.check_like(saved, harness.to_plain(harness.agent_state(fresh)), "state.agent")
    harness.load_agent_state(fresh, harness.from_plain(saved))
    assert torch.equal(fresh.extra.weight, trained.extra.weight) and torch.equal(fresh.extra_scale, trained.extra_scale)
    assert fresh.extra_steps == 7 and fresh.extra_optimizer.state_dict()["state"][0]["step"] == 1
    without = agent_with_extra(3)
    del without.extra, without.extra_optimizer
    with pytest.raises(harness.BadCheckpoint, match="unknown entry 'extra'"):
        harness.check_like(saved, harness.to_plain(harness.agent_state(without)), "state.agent")
