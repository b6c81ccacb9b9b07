"""The three SPP scripts end to end with tiny sizes: seeding, non-finite observations, a refused device, an occupied
run directory, the planned dims in config.json (what a run writes is test_smoke.py's)."""

import json
import os

import pytest
import torch

from test_smoke import SCRIPTS, read_eval, run_script
from test_smoke import TINY as SMOKE_TINY

TINY = SMOKE_TINY["spp_td3.py"]  # the smoke test's SPP flags: 600 env steps, three evaluations (the same for all three)


@pytest.mark.parametrize("mode", [[], ["--vanilla"]])
@pytest.mark.parametrize("script", list(SCRIPTS))
@pytest.mark.slow  # a long identity or reference run: not in the quick tier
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


def toy_args(spp, tmp_path, env, total_timesteps, eval_every):
    """A script's resolved Args for an in-process run of conftest's ToyPoint envs (100 random steps)."""
    flags = dict(random_samples=100, eval_episodes=1, batch_size=32, cm_batch_size=32, gradient_steps=5, quiet=True)
    args = spp.Args(
        env=env, total_timesteps=total_timesteps, eval_every=eval_every, run_dir=str(tmp_path / "run"), **flags
    )
    return spp.resolve_args(args)


@pytest.mark.parametrize("script", list(SCRIPTS))
def test_non_finite_observation_stops_the_run_naming_the_step_and_keeps_its_data(tmp_path, capsys, script):
    spp = SCRIPTS[script]
    args = toy_args(spp, tmp_path, "ToyPointNaN-v0", total_timesteps=1000, eval_every=100)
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
    args = toy_args(spp, tmp_path, "ToyPoint-v0", total_timesteps=400, eval_every=200)
    spp.train(args)
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["target_dims"] == [0, 1] and config["obs_dim"] == 3
    model = torch.load(tmp_path / "run" / "model.pt", weights_only=True)
    assert model["actor"]["net.4.weight"].shape[0] == (4 if script == "spp_sac.py" else 2)  # SAC: mean and log std
    # the goal is not planned: the normaliser covers the two planned dims only
    assert model["normalizer"]["lo"].shape == (2,)


def test_a_copied_script_runs_from_any_folder_and_computes_what_the_original_does(tmp_path):
    """The research use: copy spp_td3.py out of the repository and change it. harness.py and envs/ come from the
    installed project (pyproject.toml; README's install line), not from the script's folder."""
    import shutil
    import subprocess
    import sys

    from test_smoke import HERE

    copy = tmp_path / "elsewhere" / "my_spp_td3.py"
    copy.parent.mkdir()
    shutil.copy(os.path.join(HERE, "spp_td3.py"), copy)
    flags = ["--env", "InvertedPendulum-v5", *TINY, "--quiet"]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    copied = subprocess.run(
        [sys.executable, str(copy), *flags, "--run-dir", str(tmp_path / "copied")],
        cwd=copy.parent,
        env=env,
        capture_output=True,
        text=True,
    )
    assert copied.returncode == 0, copied.stderr[-2000:]
    original = run_script("spp_td3.py", *flags, "--run-dir", str(tmp_path / "original"))
    assert original.returncode == 0, original.stderr
    assert (tmp_path / "copied" / "eval.csv").read_bytes() == (tmp_path / "original" / "eval.csv").read_bytes()
