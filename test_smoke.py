"""The three scripts end to end with tiny sizes: what a run writes, seeding, and the answers to bad input."""

import csv
import json
import math
import os
import subprocess
import sys

import pytest
import torch

import spp_ddpg
import spp_sac
import spp_td3

SCRIPTS = {"spp_td3.py": spp_td3, "spp_ddpg.py": spp_ddpg, "spp_sac.py": spp_sac}
HERE = os.path.dirname(os.path.abspath(__file__))
TINY = [
    "--total-timesteps",
    "600",
    "--random-samples",
    "200",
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
    "--quiet",
]


def run_script(script, *flags, cwd=HERE):
    return subprocess.run(
        [sys.executable, os.path.join(HERE, script), *flags], cwd=cwd, capture_output=True, text=True, timeout=600
    )


def read_eval(run_dir):
    with open(os.path.join(run_dir, "eval.csv")) as f:
        return list(csv.reader(f))


def scalar_tags(run_dir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(run_dir)
    acc.Reload()
    return set(acc.Tags()["scalars"])


@pytest.mark.parametrize("mode", ["spp", "vanilla"])
@pytest.mark.parametrize("script", list(SCRIPTS))
def test_run_writes_config_eval_scalars_and_a_loadable_model(tmp_path, script, mode):
    spp = SCRIPTS[script]
    run_dir = tmp_path / "run"
    flags = ["--env", "InvertedPendulum-v5", "--run-dir", str(run_dir), *TINY] + (
        ["--vanilla"] if mode == "vanilla" else []
    )
    result = run_script(script, *flags)
    assert result.returncode == 0, result.stderr

    config = json.loads((run_dir / "config.json").read_text())
    assert config["args"]["env"] == "InvertedPendulum-v5" and config["args"]["vanilla"] == (mode == "vanilla")
    table_lr = {"spp_td3.py": 1e-4, "spp_ddpg.py": 5e-4, "spp_sac.py": 1e-3}[script]  # Tables 3, 2, 6
    assert config["args"]["learning_rate"] == table_lr
    assert set(config["versions"]) >= {"python", "torch", "gymnasium", "mujoco", "numpy", "git_commit"}

    rows = read_eval(run_dir)
    assert rows[0] == ["env_step", "return_mean", "return_std", "success_rate"]
    assert [int(r[0]) for r in rows[1:]] == [200, 400, 600]
    for r in rows[1:]:
        assert math.isfinite(float(r[1])) and float(r[1]) > 0 and math.isfinite(float(r[2]))
        assert r[3] == ""  # InvertedPendulum reports no success

    tags = scalar_tags(str(run_dir))
    critic_tags = {"losses/qf_loss"} if script == "spp_ddpg.py" else {"losses/qf1_loss", "losses/qf2_loss"}
    assert {"charts/episodic_return", "charts/SPS", "charts/eval_return", "losses/actor_loss"} | critic_tags <= tags
    if script == "spp_sac.py":
        assert {"losses/alpha", "losses/alpha_loss"} <= tags
    spp_tags = {"spp/lambda", "spp/consistency_distance", "losses/cm_loss"}
    assert spp_tags <= tags if mode == "spp" else not (spp_tags & tags)

    model = torch.load(run_dir / "model.pt", weights_only=True)
    import gymnasium as gym

    env = gym.make("InvertedPendulum-v5")
    plan_dim = 1 if mode == "vanilla" else 4
    actor = spp.Actor(4, plan_dim)
    actor.load_state_dict(model["actor"])
    critics = [k for k in model if k.startswith("qf")]
    assert sorted(critics) == ["qf", "qf_target"]  # DDPG's critic, or TD3's and SAC's batched twins
    for name in critics:
        (spp.QNetwork if script == "spp_ddpg.py" else spp.TwinQNetwork)(4, 1).load_state_dict(model[name])
    if mode == "spp":
        cm = spp.ControlModel(4, 4, env.action_space.low, env.action_space.high)
        cm.load_state_dict(model["cm"])
        assert (
            torch.isfinite(model["normalizer"]["lo"]).all()
            and (model["normalizer"]["hi"] >= model["normalizer"]["lo"]).all()
        )
        assert torch.isfinite(model["lambda_param"])
        u = actor(torch.zeros(1, 4))
        u = u[0] if isinstance(u, tuple) else u  # SAC's actor also gives log pi
        action = cm(torch.zeros(1, 4), u)
        assert action.shape == (1, 1) and torch.isfinite(action).all()


@pytest.mark.parametrize("mode", [[], ["--vanilla"]])
@pytest.mark.parametrize("script", list(SCRIPTS))
def test_same_seed_gives_identical_eval_csv_and_model(tmp_path, script, mode):
    dirs = [tmp_path / "a", tmp_path / "b"]
    for d in dirs:
        result = run_script(script, "--env", "InvertedPendulum-v5", "--seed", "3", "--run-dir", str(d), *TINY, *mode)
        assert result.returncode == 0, result.stderr
    a, b = ((d / "eval.csv").read_bytes() for d in dirs)
    assert a == b and len(read_eval(dirs[0])) == 4
    ma, mb = (torch.load(d / "model.pt", weights_only=True) for d in dirs)
    for key in ma:
        if not isinstance(ma[key], dict):
            assert torch.equal(ma[key], mb[key]) if torch.is_tensor(ma[key]) else ma[key] == mb[key], key
            continue
        for name, tensor in ma[key].items():
            assert torch.equal(tensor, mb[key][name]), (key, name)


@pytest.mark.parametrize("script", list(SCRIPTS))
def test_another_seed_gives_other_numbers(tmp_path, script):
    evals = []
    for seed in ["1", "2"]:
        d = tmp_path / seed
        assert (
            run_script(script, "--env", "InvertedPendulum-v5", "--seed", seed, "--run-dir", str(d), *TINY).returncode
            == 0
        )
        evals.append(torch.load(d / "model.pt", weights_only=True)["actor"]["net.0.weight"])
    assert not torch.equal(*evals)


# Inputs tried, and the one line each gets. {tmp} is the test's own directory, {file} a regular file in it.
BAD_INPUTS = [
    (["--env", "Antt-v4"], "close ids: Ant-v4"),  # bad env ids
    (["--env", "CartPole-v1"], "needs a flat Box"),
    (["--env", "no_such_module:Thing-v0"], "cannot make env 'no_such_module:Thing-v0'"),
    (["--env="], "cannot make env '': Malformed environment ID"),
    (["--total-timesteps", "-5"], "--total-timesteps must be positive"),  # bad numbers
    (["--total-timesteps", "abc"], "Error parsing --total-timesteps: invalid literal for int()"),
    (["--seed", "1.5"], "Error parsing --seed"),
    (["--checkpoint-every", "0"], "--checkpoint-every must be positive"),
    (["--tau", "nan"], "--tau must be > 0, got nan"),
    (["--buffer-size", "100", "--random-samples", "200"], "smaller than the random phase"),
    (["--batch-size", "500", "--random-samples", "200", "--total-timesteps", "1000"], "cannot exceed"),
    (["--random-samples", "5000", "--total-timesteps", "1000"], "would never train"),
    (["--learning-rate", "0"], "--learning-rate must be > 0"),
    (["--gamma", "1.5"], "--gamma and --tau must lie in [0, 1]"),
    (["--buffer-mode", "ring"], "invalid choice 'ring' for argument '--buffer-mode'"),
    (["--no-such-flag", "3"], "Unrecognized options: --no-such-flag"),
    (["--env", "InvertedPendulum-v5", "--run-dir", "{file}/run"], "cannot write the run directory"),  # bad paths
    (["--env", "InvertedPendulum-v5", "--run-dir", "/proc/spp-run"], "cannot write the run directory /proc/spp-run"),
    (["--resume", "{tmp}/no-such-run"], "no such run directory"),
    (["--resume", "{tmp}"], "no run there (it has no config.json)"),
    (["--resume"], "Missing value for argument '--resume'"),
]


@pytest.mark.parametrize("flags, message", BAD_INPUTS, ids=[" ".join(f) for f, _ in BAD_INPUTS])
@pytest.mark.parametrize("script", list(SCRIPTS))
def test_bad_input_gets_one_line_and_a_nonzero_exit(tmp_path, script, flags, message):
    (tmp_path / "file").write_text("")
    flags = [f.format(tmp=tmp_path, file=tmp_path / "file") for f in flags]
    common = ["--quiet"] if flags[0] == "--resume" else ["--run-dir", str(tmp_path / "run"), "--quiet"]
    result = run_script(script, *common, *flags)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode != 0
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "run" / "eval.csv").exists()  # refused before any training


@pytest.mark.parametrize("script", list(SCRIPTS))
def test_non_finite_observations_from_a_wrapped_env_are_one_line_in_a_real_process(tmp_path, script):
    result = run_script(
        script,
        "--env",
        "conftest:ToyPointNaN-v0",
        "--total-timesteps",
        "1000",
        "--random-samples",
        "100",
        "--eval-every",
        "100",
        "--eval-episodes",
        "1",
        "--batch-size",
        "32",
        "--cm-batch-size",
        "32",
        "--gradient-steps",
        "5",
        "--run-dir",
        str(tmp_path / "run"),
        "--quiet",
    )
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 1 and len(lines) == 1 and "Traceback" not in result.stderr
    assert lines[0].startswith("error: non-finite observation or reward from the env at env step 300")


@pytest.mark.skipif(torch.cuda.is_available(), reason="a CUDA device exists here")
@pytest.mark.parametrize("script", list(SCRIPTS))
def test_cuda_without_a_gpu_is_refused(tmp_path, script):
    result = run_script(script, "--device", "cuda", "--quiet")
    assert result.returncode == 2 and result.stderr.startswith("error: --device cuda")


@pytest.mark.parametrize("script", list(SCRIPTS))
def test_an_occupied_run_directory_is_never_overwritten(tmp_path, script):
    (tmp_path / "eval.csv").write_text("precious\n")
    result = run_script(script, "--env", "InvertedPendulum-v5", "--run-dir", str(tmp_path), *TINY)
    assert result.returncode == 2 and "already holds a run (eval.csv); continue it with --resume" in result.stderr
    assert (tmp_path / "eval.csv").read_text() == "precious\n"


@pytest.mark.parametrize("script", list(SCRIPTS))
def test_non_finite_observation_stops_the_run_naming_the_step_and_keeps_its_data(tmp_path, capsys, script):
    spp = SCRIPTS[script]
    args = spp.resolve_args(
        spp.Args(
            env="ToyPointNaN-v0",
            total_timesteps=1000,
            random_samples=100,
            eval_every=100,
            eval_episodes=1,
            batch_size=32,
            cm_batch_size=32,
            gradient_steps=5,
            run_dir=str(tmp_path / "run"),
            quiet=True,
        )
    )
    with pytest.raises(SystemExit) as exit_info:
        spp.train(args)
    assert exit_info.value.code == 1
    err = capsys.readouterr().err
    assert "non-finite observation" in err and "env step 300" in err and str(tmp_path / "run") in err
    rows = read_eval(tmp_path / "run")
    assert [int(r[0]) for r in rows[1:]] == [100, 200]  # the evaluations before the fault stay readable
    assert json.loads((tmp_path / "run" / "config.json").read_text())["args"]["env"] == "ToyPointNaN-v0"


@pytest.mark.parametrize("script", list(SCRIPTS))
def test_declared_target_dims_reach_the_run_config(tmp_path, script):
    spp = SCRIPTS[script]
    args = spp.resolve_args(
        spp.Args(
            env="ToyPoint-v0",
            total_timesteps=400,
            random_samples=100,
            eval_every=200,
            eval_episodes=1,
            batch_size=32,
            cm_batch_size=32,
            gradient_steps=5,
            run_dir=str(tmp_path / "run"),
            quiet=True,
        )
    )
    spp.train(args)
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["target_dims"] == [0, 1] and config["obs_dim"] == 3
    model = torch.load(tmp_path / "run" / "model.pt", weights_only=True)
    assert model["actor"]["net.4.weight"].shape[0] == (4 if script == "spp_sac.py" else 2)  # SAC: mean and log std
    # the goal is not planned: the normaliser covers the two planned dims only
    assert model["normalizer"]["lo"].shape == (2,)
