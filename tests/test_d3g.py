"""d3g.py: D3G (Edwards et al. 2020), the paper's third baseline: its updates, runs, determinism and exact resume."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest
import torch

import d3g
import harness

ROOT = Path(__file__).resolve().parent.parent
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
    "--log-every",
    "100",
    "--quiet",
]


def run(*flags, kill_at=None, expect=0):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("SPP_KILL_AT_STEP", None)
    if kill_at is not None:
        env["SPP_KILL_AT_STEP"] = str(kill_at)
    done = subprocess.run(
        [sys.executable, str(ROOT / "d3g.py"), *flags], cwd=ROOT, env=env, capture_output=True, text=True, timeout=900
    )
    assert done.returncode == expect, done.stderr[-2000:]
    return done


def make_agent(env_id="Pendulum-v1", **overrides):
    args = d3g.Args(env=env_id, quiet=True, **overrides)
    env = gym.make(env_id)
    torch.manual_seed(0)
    return d3g.D3G(args, env.observation_space.shape[0], env.action_space, torch.device("cpu")), env


def batch(obs_dim, action_dim, n=16):
    g = torch.Generator().manual_seed(1)
    return harness.Batch(
        torch.randn(n, obs_dim, generator=g),
        torch.rand(n, action_dim, generator=g) * 4 - 2,
        torch.randn(n, generator=g),
        torch.randn(n, obs_dim, generator=g),
        (torch.rand(n, generator=g) < 0.3).float(),
    )


def test_the_critic_target_cycles_the_proposal_through_the_inverse_and_forward_models():
    agent, env = make_agent()
    b = batch(3, 1)
    s2 = b.next_obs
    proposal = s2 + agent.model_target(s2)  # D3G.py:164
    cycled = s2 + agent.forward_model(s2, agent.inverse(s2, proposal))  # D3G.py:165-166
    q1, q2 = agent.qf_target(s2, cycled)
    expected = b.rewards + 0.99 * (1 - b.terminations) * torch.minimum(q1, q2)
    torch.testing.assert_close(agent.td_target(b), expected.detach())


def test_the_model_update_moves_only_m_and_the_others_move_on_their_own_losses():
    agent, env = make_agent()
    b = batch(3, 1)
    before = {name: [p.clone() for p in getattr(agent, name).parameters()] for name in ["model", "qf", "inverse"]}
    agent.update_model(b)
    for name, params in before.items():
        moved = any(not torch.equal(p, q) for p, q in zip(params, getattr(agent, name).parameters()))
        assert moved == (name == "model"), name
    inverse_before = agent.inverse(b.obs, b.next_obs).detach()
    loss = agent.update_inverse(b)["losses/inverse_loss"]
    assert loss == pytest.approx(torch.nn.functional.mse_loss(inverse_before, b.actions).item())


def test_a_block_updates_m_and_the_targets_every_policy_delay_updates():
    agent, env = make_agent(policy_delay=2, batch_size=8)
    buffer = harness.ReplayBuffer(100, 3, 1, "fifo", torch.device("cpu"))
    obs, _ = env.reset(seed=0)
    for t in range(40):
        obs, _, _ = d3g.env_step(env, buffer, obs, env.action_space.sample(), t)
    args = agent.args
    target = [p.clone() for p in agent.model_target.parameters()]
    stats = d3g.update_block(agent, buffer, args)
    assert "losses/model_loss" not in stats and all(
        torch.equal(p, q) for p, q in zip(target, agent.model_target.parameters())
    )
    stats = d3g.update_block(agent, buffer, args)
    assert "losses/model_loss" in stats and agent.updates == 2
    assert not all(torch.equal(p, q) for p, q in zip(target, agent.model_target.parameters()))


def test_exploration_stays_within_the_action_bounds():
    agent, env = make_agent(exploration_noise=5.0)
    obs, _ = env.reset(seed=0)
    actions = [agent.explore(obs) for _ in range(200)]
    assert all((a >= env.action_space.low).all() and (a <= env.action_space.high).all() for a in actions)
    assert agent.act(obs).shape == (1,) and agent.planned_state(obs).shape == (3,)


@pytest.mark.parametrize("env_id", ["Hopper-v4", "PointGoal-v0"])
def test_a_run_on_a_mujoco_and_a_safety_task_writes_its_evaluations_and_model(tmp_path, env_id):
    d = tmp_path / "run"
    run("--env", env_id, *TINY, "--run-dir", str(d))
    rows = (d / "eval.csv").read_text().splitlines()
    assert rows[0] == "env_step,return_mean,return_std,success_rate" and [r.split(",")[0] for r in rows[1:]] == [
        "200",
        "400",
        "600",
    ]
    model = torch.load(d / "model.pt", weights_only=True)
    assert set(model) == {"qf", "qf_target", "model", "model_target", "inverse", "forward_model"}
    config = json.loads((d / "config.json").read_text())
    assert config["args"]["learning_rate"] == 3e-4 and config["target_dims"] == list(range(config["obs_dim"]))


@pytest.mark.slow  # a long identity or reference run: not in the quick tier
def test_same_seed_same_run_and_a_sigkilled_run_resumes_bit_for_bit(tmp_path):
    flags = ["--env", "conftest:KillableHopper-v4", *TINY, "--checkpoint-every", "250"]
    a, b, killed = tmp_path / "a", tmp_path / "b", tmp_path / "killed"
    run(*flags, "--run-dir", str(a))
    run(*flags, "--run-dir", str(b))
    assert (a / "eval.csv").read_bytes() == (b / "eval.csv").read_bytes()
    assert (a / "model.pt").read_bytes() == (b / "model.pt").read_bytes()
    run(*flags, "--run-dir", str(killed), kill_at=430, expect=-signal.SIGKILL)  # after the checkpoint at 250
    assert not (killed / "model.pt").exists()
    run("--resume", str(killed))
    assert (killed / "eval.csv").read_bytes() == (a / "eval.csv").read_bytes()
    assert (killed / "model.pt").read_bytes() == (a / "model.pt").read_bytes()


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--batch-size", "0"], "--batch-size must be positive"),
        (["--random-samples", "2000", "--total-timesteps", "1000"], "must be below --total-timesteps"),
        (["--env", "NoSuchEnv-v0"], "cannot make env 'NoSuchEnv-v0'"),
    ],
)
def test_bad_input_is_one_line(tmp_path, flags, message):
    done = run(*flags, "--run-dir", str(tmp_path / "r"), expect=2)
    lines = done.stderr.strip().splitlines()
    assert len([line for line in lines if line.startswith("error:")]) == 1 and message in lines[-1]
    assert "Traceback" not in done.stderr
