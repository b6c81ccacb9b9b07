"""Issue 8's flags: the ablations of App. E.1, the shadow agent of Sec. 5.4, saved evaluation trajectories, videos."""

import json
import os
import signal
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch

import harness
import spp_td3
from test_resume import assert_same_run, run
from test_units import SCRIPTS, batch_of, make_agent, make_args

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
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


@pytest.fixture(params=list(SCRIPTS))
def spp(request):
    return SCRIPTS[request.param][0]


# ----------------------------------------------------------------------------- App. E.1
@pytest.mark.parametrize("flags, lam", [({"fixed_lambda": 0.5}, 0.5), ({"no_consistency": True}, 0.0)])
def test_a_fixed_lambda_stays_and_is_not_optimised(spp, flags, lam):
    agent, _ = make_agent(spp, make_args(spp, consistency_threshold=1e-6, lambda_learning_rate=1e-1, **flags))
    agent.normalizer.update(torch.randn(500, 2))
    assert all(agent.lambda_param is not p for g in agent.actor_optimizer.param_groups for p in g["params"])
    p_before = agent.lambda_param.item()
    for _ in range(5):  # the constraint is violated: dual ascent would raise lambda at once
        agent.update_actor_and_lambda(batch_of(spp, 100, 3, 1))
    assert agent.lam.item() == lam and agent.lambda_param.item() == p_before


def test_without_the_consistency_term_the_actor_climbs_q_alone():
    agent, _ = make_agent(spp_td3, make_args(spp_td3, no_consistency=True))
    agent.normalizer.update(torch.randn(500, 2))
    b = batch_of(spp_td3, 100, 3, 1)
    with torch.no_grad():
        q = agent.qf.q1(b.obs, agent.to_action(b.obs, agent.actor(b.obs))).mean()
    assert agent.update_actor_and_lambda(b)["losses/actor_loss"].item() == pytest.approx(-q.item(), rel=1e-6)


def test_without_target_normalisation_u_is_the_raw_target_state(spp):
    agent, _ = make_agent(spp, make_args(spp, no_target_normalization=True))
    agent.normalizer.update(torch.randn(500, 2) * 10)  # would widen the bounds far past [-1, 1]
    u = torch.rand(7, 2) * 2 - 1
    assert torch.equal(agent.normalizer.to_state(u), u) and torch.equal(agent.normalizer.to_unit(u), u)
    assert agent.normalizer.lo.tolist() == [-1.0, -1.0] and agent.normalizer.hi.tolist() == [1.0, 1.0]


def test_the_state_critic_takes_the_plan_and_never_the_cm():
    agent, _ = make_agent(spp_td3, make_args(spp_td3, state_critic=True))
    agent.normalizer.update(torch.randn(500, 2))
    assert agent.qf.weights[0].shape[1] == 3 + 2  # s and the 2 planned dims, not the 1 action dim
    agent.cm = None  # Q(s, s'): the target, the critics' and the actor's steps go without the CM
    b = batch_of(spp_td3, 100, 3, 1)
    target = agent.td_target(b)
    q_next = agent.qf_target(b.next_obs, agent.normalizer.to_state(agent.actor_target(b.next_obs)))
    assert target.shape == (100,) and torch.isfinite(target).all() and q_next.shape == (2, 100)
    agent.update_critics(b)
    agent.update_actor_and_lambda(b)


ABLATIONS = [
    ["--no-consistency"],
    ["--fixed-lambda", "0.5"],
    ["--no-target-normalization"],
    ["--state-critic"],
    ["--random-samples", "100"],
]


@pytest.mark.parametrize("flags", ABLATIONS, ids=[" ".join(f) for f in ABLATIONS])
def test_each_ablation_runs_end_to_end_and_records_its_flag(tmp_path, flags):
    d = tmp_path / "run"
    code, _, err = run("spp_td3.py", "--env", "InvertedPendulum-v5", *TINY, *flags, "--run-dir", str(d))
    assert code == 0, err
    config = json.loads((d / "config.json").read_text())["args"]
    name = flags[0].removeprefix("--").replace("-", "_")
    assert config[name] == (True if len(flags) == 1 else type(config[name])(flags[1]))
    rows = (d / "eval.csv").read_text().splitlines()[1:]
    assert [row.split(",")[0] for row in rows] == ["200", "400", "600"]
    lam = torch.load(d / "model.pt", weights_only=True)["lambda_param"]
    lam = torch.nn.functional.softplus(lam).item()
    assert lam == pytest.approx(0.01, rel=1e-5) if name in ("no_consistency", "fixed_lambda") else lam != 0.01


@pytest.mark.parametrize(
    "flags, message",
    [
        (
            ["--vanilla", "--fixed-lambda", "1"],
            "--fixed-lambda: SPP only (App. E.1's ablations and the like), not with --vanilla",
        ),
        (["--no-consistency", "--fixed-lambda", "1"], "--no-consistency already fixes lambda at 0"),
        (["--fixed-lambda", "-1"], "--fixed-lambda must be >= 0"),
        (["--shadow", "--vanilla"], "--shadow trains SPP-TD3 and TD3 side by side itself"),
        (["--shadow", "--batch-size", "33"], "--batch-size must be even"),
    ],
)
def test_ablation_flags_that_contradict_are_refused(flags, message):
    result = subprocess.run([sys.executable, "spp_td3.py", *flags, "--quiet"], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 2 and result.stderr.count("\n") == 1 and message in result.stderr, result.stderr


# ----------------------------------------------------------------------------- the shadow agent (Sec. 5.4)
def test_the_shadow_draws_half_of_every_minibatch_from_each_buffer():
    buffers = [harness.ReplayBuffer(500, 1, 1, "stop", torch.device("cpu")) for _ in range(2)]
    for reward, buffer in [(1.0, buffers[0]), (2.0, buffers[1])]:
        for k in range(300):
            buffer.add([k], [0.0], reward, [k + 1], False, False)
    batches = spp_td3.HalfAndHalf(*buffers).sample(50 * 100).split(100)
    assert len(batches) == 50
    for b in batches:
        assert (b.rewards == 1.0).sum().item() == 50 and (b.rewards == 2.0).sum().item() == 50
        assert torch.equal(b.next_obs[:, 0], b.obs[:, 0] + 1)  # rows stay whole transitions


@pytest.mark.slow  # a long identity or reference run: not in the quick tier
def test_a_shadow_run_evaluates_three_agents_and_resumes_exactly(tmp_path):
    flags = [
        "--env",
        "conftest:KillablePendulum-v0",
        "--total-timesteps",
        "1000",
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
        "--quiet",
        "--shadow",
    ]
    reference, killed = tmp_path / "reference", tmp_path / "killed"
    code, _, err = run("spp_td3.py", *flags, "--run-dir", str(reference))
    assert code == 0, err
    evals = {name: (reference / f"{name}.csv").read_text() for name in ["eval", "eval_td3", "eval_shadow"]}
    assert all(len(text.splitlines()) == 1 + 4 for text in evals.values())  # 400, 600, 800, 1000
    assert len(set(evals.values())) == 3  # three agents, three different learners
    code, _, _ = run("spp_td3.py", *flags, "--run-dir", str(killed), "--checkpoint-every", "250", kill_at=690)
    assert code == -signal.SIGKILL
    code, _, err = run("spp_td3.py", "--resume", str(killed))
    assert code == 0, err
    assert_same_run(reference, killed)
    for name in ["eval_td3.csv", "eval_shadow.csv"]:
        assert (reference / name).read_bytes() == (killed / name).read_bytes()
    for name in ["model_td3.pt", "model_shadow.pt"]:
        a, b = (torch.load(d / name, weights_only=True) for d in (reference, killed))
        assert all(torch.equal(t, b["actor"][k]) for k, t in a["actor"].items())
    import plot  # Fig. 6's three curves come out of the one run

    runs = {r.label: r for r in plot.read_root(str(reference))}
    assert sorted(runs) == ["SPP-TD3", "TD3", "TD3 shadow"]
    last = {
        label: float(text.splitlines()[-1].split(",")[1])
        for label, text in zip(
            ["SPP-TD3", "TD3", "TD3 shadow"], [evals["eval"], evals["eval_td3"], evals["eval_shadow"]]
        )
    }
    assert all(runs[label].returns[-1] == value for label, value in last.items())


def test_a_shadow_run_has_the_features_of_a_plain_run(tmp_path):
    """One loop for both: the progress bar, charts/SPS and the saved trajectories reach all three learners."""
    d = tmp_path / "run"
    code, _, err = run(
        "spp_td3.py",
        "--env",
        "InvertedPendulum-v5",
        "--total-timesteps",
        "600",
        "--random-samples",
        "300",
        "--eval-every",
        "300",
        "--eval-episodes",
        "1",
        "--batch-size",
        "32",
        "--cm-batch-size",
        "32",
        "--gradient-steps",
        "5",
        "--shadow",
        "--save-eval-trajectories",
        "--run-dir",
        str(d),
    )
    assert code == 0, err
    assert "600/600" in err  # tqdm's bar, which --quiet leaves out
    names = sorted(p.name for p in (d / "trajectories").iterdir())
    assert names == [f"step_000000{s}{suffix}.npz" for s in (300, 600) for suffix in ("", "_shadow", "_td3")]
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags = EventAccumulator(str(d)).Reload().Tags()["scalars"]
    assert {
        "charts/SPS",
        "td3/charts/SPS",
        "shadow/charts/SPS",
        "charts/eval_return",
        "td3/charts/eval_return",
        "shadow/charts/eval_return",
    } <= set(tags)


def test_benchmark_suites_fig6_and_fig7_name_each_variant_and_its_flags(tmp_path):
    result = subprocess.run(
        [
            sys.executable,
            "benchmark.py",
            "--suite",
            "fig7",
            "--seeds",
            "1",
            "--envs",
            "Ant-v4",
            "--out",
            str(tmp_path),
            "--dry-run",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr
    lines = [line for line in result.stdout.splitlines() if "spp_td3.py" in line]
    assert len(lines) == 9  # SPP-TD3, TD3 and the seven ablations of Fig. 7
    assert any("--vanilla" in line and "Ant-v4__td3__1" in line for line in lines)
    assert any("--fixed-lambda 0.1 --exp-name spp_td3_lambda_0.1" in line for line in lines)
    assert any("--state-critic --exp-name spp_td3_state_critic" in line for line in lines)
    result = subprocess.run(
        [sys.executable, "benchmark.py", "--suite", "fig6", "--seeds", "1", "--out", str(tmp_path), "--dry-run"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    lines = [line for line in result.stdout.splitlines() if "spp_td3.py" in line]
    assert len(lines) == 4 and all("--shadow" in line for line in lines)


# ----------------------------------------------------------------------------- trajectories and videos
@pytest.mark.parametrize("mode", [[], ["--vanilla"]])
def test_saved_trajectories_hold_states_and_the_plans_the_actor_made(tmp_path, mode):
    d = tmp_path / "run"
    code, _, err = run(
        "spp_td3.py", "--env", "InvertedPendulum-v5", *TINY, *mode, "--save-eval-trajectories", "--run-dir", str(d)
    )
    assert code == 0, err
    files = sorted(os.listdir(d / "trajectories"))
    assert files == ["step_000000200.npz", "step_000000400.npz", "step_000000600.npz"]
    t = dict(np.load(d / "trajectories" / files[-1]))
    assert t["obs"].shape == t["next_obs"].shape == (len(t["episode"]), 4) and t["target_dims"].tolist() == [0, 1, 2, 3]
    assert set(t["episode"].tolist()) == {0, 1}
    inside = t["episode"][1:] == t["episode"][:-1]
    assert np.array_equal(t["next_obs"][:-1][inside], t["obs"][1:][inside])  # s_{t+1} is the next row's s_t
    if mode:
        assert np.isnan(t["targets"]).all()  # vanilla TD3 plans nothing
        return
    model = torch.load(d / "model.pt", weights_only=True)  # the last evaluation ran the final networks
    actor = spp_td3.Actor(4, 4)
    actor.load_state_dict(model["actor"])
    lo, hi = model["normalizer"]["lo"], model["normalizer"]["hi"]
    with torch.no_grad():
        z = (hi + lo) / 2 + actor(torch.tensor(t["obs"], dtype=torch.float32)) * (hi - lo) / 2
    assert np.allclose(t["targets"], z.numpy(), atol=1e-6)


def test_capture_video_writes_the_first_episode_of_each_evaluation(tmp_path):
    d = tmp_path / "run"
    result = subprocess.run(
        [
            sys.executable,
            "spp_td3.py",
            "--env",
            "InvertedPendulum-v5",
            *TINY,
            "--capture-video",
            "--save-eval-trajectories",
            "--run-dir",
            str(d),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    if "cannot render here" in result.stderr:
        pytest.skip(f"no EGL rendering here: {result.stderr.strip()}")
    assert result.returncode == 0, result.stderr
    assert sorted(os.listdir(d / "videos")) == ["step_000000200.mp4", "step_000000400.mp4", "step_000000600.mp4"]
    import imageio.v2 as imageio

    reader = imageio.get_reader(d / "videos" / "step_000000600.mp4")
    first_episode = (np.load(d / "trajectories" / "step_000000600.npz")["episode"] == 0).sum()
    assert sum(1 for _ in reader) == first_episode + 1  # the reset's frame and one per step
    assert reader.get_meta_data()["fps"] == gym.make("InvertedPendulum-v5").metadata["render_fps"]
    code, _, err = run("spp_td3.py", "--env", "InvertedPendulum-v5", *TINY, "--run-dir", str(tmp_path / "plain"))
    assert code == 0, err  # filming and recording change nothing the run computes
    assert (d / "eval.csv").read_bytes() == (tmp_path / "plain" / "eval.csv").read_bytes()
