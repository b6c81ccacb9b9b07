"""The smoke test: in about a minute on two cores, that nothing is broken. Add it to your own CI.

- each script (the three SPP scripts, their `--vanilla`, d3g.py and hiro.py) trains a few hundred env steps on
  InvertedPendulum-v5 and writes its run directory: config.json, eval.csv, TensorBoard scalars and a model.pt that
  loads into the script's own networks;
- one bad input per script gets a clear one-line error and a non-zero exit, and no run is written;
- a run stopped by SIGINT and continued with `--resume` writes the eval.csv and model.pt of the uninterrupted run.

Everything else (every bad input, seeding, resume at every kind of stop, the protocols, the envs, the learning
checks) is in tests/: `python -m pytest -m quick -n 2` runs the quick tier, README.md names the rest.
"""

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time

import gymnasium as gym
import pytest
import torch

import spp_ddpg
import spp_sac
import spp_td3

SCRIPTS = {"spp_td3.py": spp_td3, "spp_ddpg.py": spp_ddpg, "spp_sac.py": spp_sac}
HERE = os.path.dirname(os.path.abspath(__file__))
ENV = ["--env", "InvertedPendulum-v5"]
# three evaluations (200, 400, 600), training from step 200; d3g.py and hiro.py take the flags they share
COMMON = ["--total-timesteps", "600", "--random-samples", "200", "--eval-every", "200", "--eval-episodes", "2"]
COMMON += ["--batch-size", "32", "--quiet"]
SPP = ["--cm-batch-size", "32", "--gradient-steps", "10", "--cm-update-every", "100", "--cm-update-batches", "5"]
TINY = {"d3g.py": COMMON + ["--log-every", "100"], "hiro.py": COMMON + ["--log-every", "100"]}
TINY.update({script: COMMON + SPP for script in SCRIPTS})


def run_script(script, *flags):
    return subprocess.run(
        [sys.executable, os.path.join(HERE, script), *flags], cwd=HERE, capture_output=True, text=True, timeout=600
    )


def read_eval(run_dir):
    with open(os.path.join(run_dir, "eval.csv")) as f:
        return list(csv.reader(f))


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """One uninterrupted run per script and mode, made on first use and shared by the tests below."""
    made = {}

    def finished_run(script, mode="spp"):
        if (script, mode) not in made:
            run_dir = tmp_path_factory.mktemp("run") / f"{script}-{mode}"
            vanilla = ["--vanilla"] if mode == "vanilla" else []
            result = run_script(script, *ENV, *TINY[script], *vanilla, "--run-dir", str(run_dir))
            assert result.returncode == 0, result.stderr
            made[script, mode] = run_dir
        return made[script, mode]

    return finished_run


@pytest.mark.parametrize("mode", ["spp", "vanilla"])
@pytest.mark.parametrize("script", list(SCRIPTS))
def test_run_writes_config_eval_scalars_and_a_loadable_model(finished, script, mode):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    spp = SCRIPTS[script]
    run_dir = finished(script, mode)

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

    acc = EventAccumulator(str(run_dir))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    critic_tags = {"losses/qf_loss"} if script == "spp_ddpg.py" else {"losses/qf1_loss", "losses/qf2_loss"}
    assert {"charts/episodic_return", "charts/SPS", "charts/eval_return", "losses/actor_loss"} | critic_tags <= tags
    if script == "spp_sac.py":
        assert {"losses/alpha", "losses/alpha_loss"} <= tags
    spp_tags = {"spp/lambda", "spp/consistency_distance", "losses/cm_loss"}
    assert spp_tags <= tags if mode == "spp" else not (spp_tags & tags)

    model = torch.load(run_dir / "model.pt", weights_only=True)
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


# the baselines' run directories: their own networks (docs/baselines.md), the same eval.csv and config.json
BASELINE_MODELS = {
    "d3g.py": {"qf", "qf_target", "model", "model_target", "inverse", "forward_model"},
    "hiro.py": {f"{n}{s}" for n in ["actor_low", "critic_low", "actor_high", "critic_high"] for s in ["", "_target"]},
}


@pytest.mark.parametrize("script", list(BASELINE_MODELS))
def test_a_baseline_run_writes_config_eval_and_its_model(finished, script):
    run_dir = finished(script)
    config = json.loads((run_dir / "config.json").read_text())
    assert config["args"]["env"] == "InvertedPendulum-v5" and "git_commit" in config["versions"]
    rows = read_eval(run_dir)
    assert rows[0] == ["env_step", "return_mean", "return_std", "success_rate"]
    assert [int(r[0]) for r in rows[1:]] == [200, 400, 600]
    assert all(math.isfinite(float(r[1])) and float(r[1]) > 0 for r in rows[1:])
    model = torch.load(run_dir / "model.pt", weights_only=True)
    assert set(model) == BASELINE_MODELS[script]
    assert all(torch.isfinite(t).all() for net in model.values() for t in net.values())


# One bad input per script and the start of its one line; tests/test_bad_inputs.py tries 21 per SPP script.
BAD_INPUT = {
    "spp_td3.py": (["--env", "Antt-v4"], "close ids: Ant-v4"),
    "spp_ddpg.py": (["--random-samples", "5000", "--total-timesteps", "1000"], "would never train"),
    "spp_sac.py": (["--resume", "{tmp}/no-such-run"], "no such run directory"),
    "d3g.py": (["--batch-size", "0"], "--batch-size must be positive"),
    "hiro.py": (["--env", "InvertedPendulum-v5", "--goal-dims", "0", "1", "--max-goal", "1"], "must name as many dims"),
}


@pytest.mark.parametrize("script", list(BAD_INPUT))
def test_bad_input_gets_one_line_and_a_nonzero_exit(tmp_path, script):
    flags, message = BAD_INPUT[script]
    flags = [f.format(tmp=tmp_path) for f in flags]
    common = ["--quiet"] if flags[0] == "--resume" else ["--run-dir", str(tmp_path / "run"), "--quiet"]
    result = run_script(script, *common, *flags)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode != 0
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "run" / "eval.csv").exists()  # refused before any training


def test_sigint_then_resume_gives_the_uninterrupted_eval_csv_and_model(tmp_path, finished):
    run_dir = tmp_path / "run"
    command = [sys.executable, os.path.join(HERE, "spp_td3.py"), *ENV, *TINY["spp_td3.py"], "--run-dir", str(run_dir)]
    process = subprocess.Popen(command, cwd=HERE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while len(read_eval(run_dir) if (run_dir / "eval.csv").exists() else []) < 2:  # the first evaluation is written
        assert process.poll() is None and time.time() < deadline, "the run ended before the signal"
        time.sleep(0.01)
    process.send_signal(signal.SIGINT)  # Ctrl-C, at whatever step the run is in
    _, err = process.communicate(timeout=300)
    assert process.returncode == 128 + signal.SIGINT, err
    assert f"--resume {run_dir}" in err and not (run_dir / "model.pt").exists()
    result = run_script("spp_td3.py", "--resume", str(run_dir))
    assert result.returncode == 0, result.stderr
    reference = finished("spp_td3.py")
    assert (run_dir / "eval.csv").read_bytes() == (reference / "eval.csv").read_bytes()
    ours, theirs = (torch.load(d / "model.pt", weights_only=True) for d in (run_dir, reference))
    assert ours.keys() == theirs.keys()
    for key, value in ours.items():
        if isinstance(value, dict):
            assert all(torch.equal(tensor, theirs[key][name]) for name, tensor in value.items()), key
        else:
            assert torch.equal(value, theirs[key]) if torch.is_tensor(value) else value == theirs[key], key
