"""Long runs survive: a run killed at any point and resumed writes what the uninterrupted run writes, byte for byte.

The kills come from inside the env (conftest.SelfKilling: SIGKILL in env step $SPP_KILL_AT_STEP), so the
scripts cannot prepare for them. The runs are CPU, one torch thread, the fifo buffer smaller than the run, so
the ring overwrites rows, final states and checkpoint chunks.
"""

import errno
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
import torch

import spp_ddpg
import spp_sac
import spp_td3

SCRIPTS = {"spp_td3.py": spp_td3, "spp_ddpg.py": spp_ddpg, "spp_sac.py": spp_sac}
HERE = os.path.dirname(os.path.abspath(__file__))
ENV = "conftest:KillablePendulum-v0"  # Pendulum-v1: episodes of exactly 200 steps, so boundaries are known
RUN = ["--env", ENV, "--total-timesteps", "1200", "--random-samples", "300", "--eval-every", "200",
       "--eval-episodes", "2", "--batch-size", "32", "--cm-batch-size", "32", "--gradient-steps", "10",
       "--cm-update-every", "100", "--cm-update-batches", "5", "--buffer-mode", "fifo", "--buffer-size", "320",
       "--quiet"]
MODES = {"spp": [], "vanilla": ["--vanilla"]}


def start(script, *flags, kill_at=None):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("SPP_KILL_AT_STEP", None)
    if kill_at is not None:
        env["SPP_KILL_AT_STEP"] = str(kill_at)
    return subprocess.Popen([sys.executable, os.path.join(HERE, script), *flags], cwd=HERE, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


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


@pytest.mark.parametrize("script, sig", [("spp_td3.py", signal.SIGTERM), ("spp_ddpg.py", signal.SIGUSR1),
                                         ("spp_sac.py", signal.SIGINT)])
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
    assert "flags contradict the run's config: --seed (run: 1, given: 9), --learning-rate (run: 0.0001, given: 0.5)" in err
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
    assert code == 1 and err.count("\n") == 1 and err.startswith(f"error: checkpoint {d / 'checkpoint'} is unreadable")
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
def test_a_full_disk_stops_with_one_line_and_the_last_checkpoint_resumes(tmp_path, capsys, monkeypatch, references,
                                                                         script):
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


def test_fault_injection_survives_random_kills(tmp_path):
    """benchmarks/fault_injection.py: SIGKILL at random moments (checkpoint writes included), resume, compare."""
    result = subprocess.run([sys.executable, os.path.join(HERE, "benchmarks", "fault_injection.py"), "--scripts",
                             "spp_td3.py", "--kills", "4", "--out", str(tmp_path), "--seed", "3"],
                            cwd=HERE, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "spp_td3.py" in result.stdout and "identical" in result.stdout


@pytest.mark.parametrize("script", list(SCRIPTS))
def test_sigkill_then_resume_under_the_authors_protocol(tmp_path, script):
    # Their schedule: 300 pre-training steps on top of 1200 frames, epochs ending at episode ends (every 200 env
    # steps here), collection stopping at the episode start where D holds 1000, then train-only frames.
    flags = [*RUN, "--protocol", "authors", "--buffer-mode", "stop", "--buffer-size", "1000", "--normalize-every", "200"]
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
