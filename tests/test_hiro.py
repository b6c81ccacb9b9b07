"""hiro.py: HIRO (Nachum et al. 2018) as ziangqin-stu/rl_hiro 40ab566 runs it, the baseline of Fig. 5a: each formula
against values worked out by hand from theirs (hiro.py:file lines cited), its runs, determinism, exact resume and bad
input."""

import copy
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import hiro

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
DIMS = [0, 1, 2]


def run(*flags, kill_at=None, expect=0):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("SPP_KILL_AT_STEP", None)
    if kill_at is not None:
        env["SPP_KILL_AT_STEP"] = str(kill_at)
    done = subprocess.run(
        [sys.executable, str(ROOT / "hiro.py"), *flags], cwd=ROOT, env=env, capture_output=True, text=True, timeout=900
    )
    assert done.returncode == expect, done.stderr[-2000:]
    return done


def make_agent(env_id="Hopper-v4", **overrides):
    """The agent, its online nets then moved off their targets (seeded), so that a formula worked out on the target
    nets fails where the code reads the online ones, and the other way round (the code starts targets as copies)."""
    args = hiro.Args(env=env_id, quiet=True, **overrides)
    env = gym.make(env_id)
    torch.manual_seed(0)
    agent = hiro.HIRO(args, env.observation_space.shape[0], env.action_space, torch.device("cpu"))
    g = torch.Generator().manual_seed(11)
    with torch.no_grad():
        for p in agent.low_params + agent.high_params:
            p.add_(0.05 * torch.randn(p.shape, generator=g))
    assert not any(torch.equal(p, q) for p, q in zip(agent.low_params, agent.low_target_params))
    return agent, env


def frozen(module):
    """A copy of a net as it stands now, to evaluate a formula at the parameters before an update."""
    return copy.deepcopy(module).requires_grad_(False)


def t(*values):
    return torch.tensor(values, dtype=torch.float32)


# ----------------------------------------------------------------------------- the formulas, by hand
def test_the_goal_transition_and_the_intrinsic_reward_by_hand():
    s, g, s2 = t(1.0, 2.0, 3.0, 9.0), t(0.5, -1.0, 0.2), t(1.2, 1.5, 3.1, 7.0)
    # h_function (hiro.py:213-215): s[:3] + g - s'[:3] = (1 + 0.5 - 1.2, 2 - 1 - 1.5, 3 + 0.2 - 3.1)
    torch.testing.assert_close(hiro.goal_transition(s, g, s2, DIMS), t(0.3, -0.5, 0.1))
    # intrinsic_reward_simple (hiro.py:223-225): -sqrt(0.3^2 + 0.5^2 + 0.1^2) = -sqrt(0.35); dim 3 plays no part
    assert hiro.intrinsic_reward(s, g, s2, DIMS).item() == pytest.approx(-math.sqrt(0.35), rel=1e-6)
    # done_judge_low (hiro.py:235-240): ||g|| = sqrt(1.29) = 1.136 <= 1.5, but ||(1, 1, 1)|| = 1.732 is not
    torch.testing.assert_close(hiro.low_done(torch.stack([g, t(1.0, 1.0, 1.0)]), 1.5), t(1.0, 0.0))
    # the goal moved by h keeps pointing at the same place: s + g == s' + h(s, g, s')
    torch.testing.assert_close(s2[:3] + hiro.goal_transition(s, g, s2, DIMS), s[:3] + g)


def test_the_correction_candidates_are_eight_draws_the_change_of_state_and_the_original_goal():
    max_goal, original = t(10.0, 10.0, 0.5), t(1.0, -2.0, 0.1)
    start, end = t(0.0, 0.0, 0.5), t(3.0, 30.0, 0.6)  # s_{t+c} - s_t = (3, 30, 0.1): y beyond the bound
    torch.manual_seed(5)
    z = torch.randn(8, 3)
    torch.manual_seed(5)
    candidates = hiro.candidate_goals(original, start, end, max_goal, 8, 0.5)
    assert candidates.shape == (10, 3)  # hiro.py:258-260: 8 + 1 + 1
    # the draws: N(mean, 0.5 * max_goal) clipped to +-max_goal (hiro.py:256-258)
    mean = t(3.0, 30.0, 0.1)
    expected = torch.minimum(torch.maximum(mean + 0.5 * max_goal * z, -max_goal), max_goal)
    torch.testing.assert_close(candidates[:8], expected)
    assert (candidates[:8, 1] == 10.0).sum() >= 6  # a mean of 30, std 5: nearly every draw clipped at 10
    torch.testing.assert_close(candidates[8], mean)  # hiro.py:259: s_{t+c} - s_t itself, not clipped
    torch.testing.assert_close(candidates[9], original)  # hiro.py:260: the goal the high level set


def segment(agent, goal, k=10, seed=3):
    """k states (the first at 0 on the goal dims, so that s_{t+c} - s_t is exact below) and the actions the low
    level's target actor takes at them under `goal` (moved by h)."""
    g = torch.Generator().manual_seed(seed)
    states = torch.randn(k, 11, generator=g)
    states[0, DIMS] = 0.0
    with torch.no_grad():
        goals = states[0, DIMS] + goal - states[:, DIMS]
        actions = agent.actor_low_target(torch.cat([states, goals], -1))
    return states, actions


def test_the_correction_picks_the_candidate_that_best_explains_the_actions():
    agent, _ = make_agent()
    original = t(0.3, -0.2, 0.1)
    # actions taken under the original goal: it explains them exactly (squared error 0), so it is chosen
    states, actions = segment(agent, original)
    end = states[0] + 5.0  # s_{t+c} - s_t = (5, 5, 5): far from the original goal
    torch.manual_seed(0)
    goal, index = agent.correct_goal(states, actions, original, end)
    assert index.item() == 9 and torch.equal(goal, original)
    # by hand (hiro.py:263-264): each candidate's -mse of the actions under s_0 + candidate - s_i, scored by the
    # low level's target actor (hiro.py:453, actor_target_l); argmax. The online actor differs (make_agent), so
    # under it the original goal would not explain the actions exactly
    torch.manual_seed(0)
    candidates = hiro.candidate_goals(original, states[0, DIMS], end[DIMS], agent.max_goal, 8, 0.5)
    with torch.no_grad():
        scores = [
            -torch.nn.functional.mse_loss(
                agent.actor_low_target(torch.cat([states, states[0, DIMS] + c - states[:, DIMS]], -1)), actions
            ).item()
            for c in candidates
        ]
    assert int(np.argmax(scores)) == 9 and max(scores[:9]) < 0.0
    with torch.no_grad():
        online = agent.actor_low(torch.cat([states, states[0, DIMS] + original - states[:, DIMS]], -1))
    assert torch.nn.functional.mse_loss(online, actions).item() > 1e-4
    # actions taken under the change of state: now the mean candidate (index 8) explains them
    states, actions = segment(agent, t(1.0, 2.0, 0.4))
    goal, index = agent.correct_goal(states, actions, original, states[0] + t(*[1.0, 2.0, 0.4] + [0.0] * 8))
    assert index.item() == 8 and torch.equal(goal, t(1.0, 2.0, 0.4))
    # a tie goes to the first (np.argmax): the original goal equal to the change of state is candidate 8, not 9
    states, actions = segment(agent, original)
    goal, index = agent.correct_goal(states, actions, original, states[0] + t(*[0.3, -0.2, 0.1] + [0.0] * 8))
    assert index.item() == 8


def low_batch(n=16, seed=1):
    g = torch.Generator().manual_seed(seed)
    return hiro.LowBatch(
        torch.randn(n, 11, generator=g),
        torch.randn(n, 3, generator=g),
        torch.rand(n, 3, generator=g) * 2 - 1,
        torch.randn(n, 11, generator=g),
        (torch.rand(n, generator=g) < 0.2).float(),
    )


def test_the_low_level_td3_update_by_hand():
    agent, _ = make_agent()
    b = low_batch()
    before = {k: v.clone() for k, v in agent.critic_low.state_dict().items()}
    targets_before = [p.clone() for p in agent.low_target_params]
    actor_before, critic_before = frozen(agent.actor_low), frozen(agent.critic_low)
    torch.manual_seed(7)
    noise = (torch.randn(3) * 0.2).clamp(-0.5, 0.5)  # one vector for the batch (hiro.py:279-280)
    with torch.no_grad():
        r = -torch.sqrt(((b.obs[:, :3] + b.goals - b.next_obs[:, :3]) ** 2).sum(1))  # hiro.py:225
        g2 = b.obs[:, :3] + b.goals - b.next_obs[:, :3]  # hiro.py:215
        done = torch.maximum((b.goals.norm(dim=1) <= 1.5).float(), b.terminations)  # hiro.py:239
        a2 = (agent.actor_low_target(torch.cat([b.next_obs, g2], 1)) + noise).clamp(-1.0, 1.0)  # hiro.py:281
        q_next = agent.critic_low_target(torch.cat([b.next_obs, g2, a2], 1)).min(0).values
        y = 1.0 * r + (1 - done) * 0.99 * q_next  # hiro.py:285, reward_scal_l 1
        q1, q2 = agent.critic_low(torch.cat([b.obs, b.goals, b.actions], 1))
        loss = torch.nn.functional.mse_loss(q1, y) + torch.nn.functional.mse_loss(q2, y)  # hiro.py:288
    torch.manual_seed(7)
    stats = agent.update_low(b)
    assert stats["losses/low_critic_loss"].item() == pytest.approx(loss.item(), rel=1e-5)
    assert agent.updates == 1 and not torch.equal(before["weights.0"], agent.critic_low.weights[0])
    # the same formula on the online nets in place of the targets is another number (make_agent moved them apart)
    with torch.no_grad():
        a2_online = (actor_before(torch.cat([b.next_obs, g2], 1)) + noise).clamp(-1.0, 1.0)
        y_online = r + (1 - done) * 0.99 * critic_before(torch.cat([b.next_obs, g2, a2_online], 1)).min(0).values
        loss_online = sum(torch.nn.functional.mse_loss(q, y_online) for q in (q1, q2))
    assert abs(loss_online.item() - loss.item()) > 1e-3 * loss.item()
    # policy_freq 1 (hiro.py:294): the actor loss is -mean Q_1(s, g, mu(s, g)) of the critic just updated, at the
    # actor before its step (hiro.py:296), not of the critic before its step
    x = torch.cat([b.obs, b.goals], 1)
    with torch.no_grad():
        actor_loss = -agent.critic_low.q1(torch.cat([x, actor_before(x)], 1)).mean()
        stale = -critic_before.q1(torch.cat([x, actor_before(x)], 1)).mean()
    assert stats["losses/low_actor_loss"].item() == pytest.approx(actor_loss.item(), rel=1e-5, abs=1e-6)
    assert abs(stale.item() - actor_loss.item()) > 1e-4
    assert not all(torch.equal(p, q) for p, q in zip(actor_before.parameters(), agent.actor_low.parameters()))
    # then every low target moves by tau towards its (updated) online net (hiro.py:301-304)
    for target, online, old in zip(agent.low_target_params, agent.low_params, targets_before):
        torch.testing.assert_close(target, old + 0.005 * (online - old))


def test_the_high_level_td3_update_by_hand_and_its_delay():
    agent, _ = make_agent(policy_delay=2)
    g = torch.Generator().manual_seed(2)
    b = hiro.HighBatch(
        torch.randn(16, 11, generator=g),
        torch.randn(16, 3, generator=g),
        torch.randn(16, generator=g) * 10,
        torch.randn(16, 11, generator=g),
        (torch.rand(16, generator=g) < 0.3).float(),
    )
    max_goal = t(10.0, 10.0, 0.5)

    def critic_loss_by_hand(actor_target, critic_target, critic):
        torch.manual_seed(9)
        noise = (torch.randn(3) * 0.2).clamp(-0.5, 0.5)  # hiro.py:317-318
        with torch.no_grad():
            g2 = torch.minimum(torch.maximum(actor_target(b.next_obs) + noise, -max_goal), max_goal)  # hiro.py:319
            q_next = critic_target(torch.cat([b.next_obs, g2], 1)).min(0).values  # hiro.py:321-322
            y = 0.1 * b.rewards + (1 - b.terminations) * 0.99 * q_next  # hiro.py:323, reward_scal_h 0.1
            q1, q2 = critic(torch.cat([b.obs, b.goals], 1))  # hiro.py:325
            return (torch.nn.functional.mse_loss(q1, y) + torch.nn.functional.mse_loss(q2, y)).item()  # :326

    loss = critic_loss_by_hand(agent.actor_high_target, agent.critic_high_target, agent.critic_high)
    wrong = critic_loss_by_hand(agent.actor_high, agent.critic_high, agent.critic_high)  # online nets as targets
    assert abs(wrong - loss) > 1e-3 * loss
    agent.updates = 10  # int(10 / c) % 2 == 1: the critic only (hiro.py:332)
    actor = [p.clone() for p in agent.actor_high.parameters()]
    targets = [p.clone() for p in agent.high_target_params]
    torch.manual_seed(9)
    stats = agent.update_high(b)
    assert stats["losses/high_critic_loss"].item() == pytest.approx(loss, rel=1e-5)
    assert "losses/high_actor_loss" not in stats
    assert all(torch.equal(p, q) for p, q in zip(actor, agent.actor_high.parameters()))
    assert all(torch.equal(p, q) for p, q in zip(targets, agent.high_target_params))
    agent.updates = 20  # int(20 / c) % 2 == 0: the actor and the targets too (hiro.py:332-342)
    loss = critic_loss_by_hand(agent.actor_high_target, agent.critic_high_target, agent.critic_high)
    actor_before, critic_before = frozen(agent.actor_high), frozen(agent.critic_high)
    torch.manual_seed(9)
    stats = agent.update_high(b)
    assert stats["losses/high_critic_loss"].item() == pytest.approx(loss, rel=1e-5)
    # the actor loss: -mean Q_1(s, mu(s)) of the critic just updated, at the actor before its step (hiro.py:334)
    with torch.no_grad():
        actor_loss = -agent.critic_high.q1(torch.cat([b.obs, actor_before(b.obs)], 1)).mean()
        stale = -critic_before.q1(torch.cat([b.obs, actor_before(b.obs)], 1)).mean()
    assert stats["losses/high_actor_loss"].item() == pytest.approx(actor_loss.item(), rel=1e-5, abs=1e-6)
    assert abs(stale.item() - actor_loss.item()) > 1e-4
    assert not all(torch.equal(p, q) for p, q in zip(actor, agent.actor_high.parameters()))
    # and every high target moves by tau towards its updated online net (hiro.py:339-342)
    for target, online, old in zip(agent.high_target_params, agent.high_params, targets):
        torch.testing.assert_close(target, old + 0.005 * (online - old))


def test_exploration_stays_within_the_action_and_goal_bounds():
    agent, env = make_agent(exploration_noise_low=50.0, exploration_noise_high=50.0)
    obs, _ = env.reset(seed=0)
    goal = np.zeros(3, dtype=np.float32)
    actions = np.array([agent.explore_low(obs, goal) for _ in range(100)])
    goals = np.array([agent.explore_high(obs) for _ in range(100)] + [agent.random_goal() for _ in range(100)])
    assert (np.abs(actions) <= 1.0).all() and (np.abs(actions) == 1.0).any()
    assert (np.abs(goals) <= [10.0, 10.0, 0.5]).all() and (np.abs(goals[:, 2]) == 0.5).any()


def test_the_evaluation_sets_a_goal_every_c_steps_and_moves_it_by_h_between():
    agent, env = make_agent(c=3)
    obs = [env.reset(seed=0)[0]]
    agent.begin_episode()
    goals = []
    for _ in range(4):
        action = agent.act(obs[-1])
        goals.append(agent.eval_goal.clone())
        obs.append(env.step(action)[0])
    s = [torch.from_numpy(o).float() for o in obs]
    with torch.no_grad():
        torch.testing.assert_close(goals[0], agent.actor_high(s[0]))
        torch.testing.assert_close(goals[1], hiro.goal_transition(s[0], goals[0], s[1], DIMS))
        torch.testing.assert_close(goals[2], hiro.goal_transition(s[1], goals[1], s[2], DIMS))
        torch.testing.assert_close(goals[3], agent.actor_high(s[3]))  # step 3 = c: a new goal


def test_the_buffer_samples_high_transitions_from_segment_ends_only_and_survives_a_round_trip():
    buffer = hiro.ReplayBuffer(8, 2, 1, 1, torch.device("cpu"))
    for i in range(11):  # a ring of 8: rows 0-2 overwritten
        high = (np.array([i, i]), np.array([-i]), float(i)) if i % 3 == 2 else None
        buffer.add(np.array([i, i]), np.array([0.5]), np.array([0.1]), np.array([i + 1, i + 1]), False, high)
    assert buffer.size == 8 and buffer.high_size == 2  # segment ends 5 and 8 live, 2 overwritten
    b = buffer.sample_high(64)
    assert set(b.rewards.tolist()) == {5.0, 8.0} and torch.equal(b.next_obs[:, 0], b.rewards + 1)
    assert set(buffer.sample_low(256).obs[:, 0].tolist()) == set(range(3, 11))
    copy = hiro.ReplayBuffer(8, 2, 1, 1, torch.device("cpu"))
    copy.load_counters(buffer.counters())
    copy.write_rows(buffer.rows_since(0))
    torch.manual_seed(0)
    a = buffer.sample_high(32)
    torch.manual_seed(0)
    assert torch.equal(copy.sample_high(32).obs, a.obs) and torch.equal(copy.rows, buffer.rows)


# ----------------------------------------------------------------------------- runs
def test_a_run_on_antpush_logs_the_success_rate_and_counts_frames_after_the_random_phase(tmp_path):
    d = tmp_path / "run"
    flags = ["--total-timesteps", "400", "--random-samples", "200", "--frame-budget", "after-pretraining"]
    run("--env", "AntPush-v0", *TINY, *flags, "--run-dir", str(d))
    rows = (d / "eval.csv").read_text().splitlines()
    assert rows[0] == "env_step,return_mean,return_std,success_rate"
    assert [r.split(",")[0] for r in rows[1:]] == ["200", "400"] and all(r.split(",")[3] == "0.0" for r in rows[1:])
    model = torch.load(d / "model.pt", weights_only=True)
    assert set(model) == {
        f"{name}{suffix}"
        for name in ["actor_low", "critic_low", "actor_high", "critic_high"]
        for suffix in ["", "_target"]
    }
    config = json.loads((d / "config.json").read_text())
    assert (
        config["args"]["c"] == 10 and config["args"]["max_goal"] == [10.0, 10.0, 0.5] and config["target_dims"] == DIMS
    )


@pytest.mark.slow  # a long identity or reference run: not in the quick tier
def test_same_seed_same_run_and_a_sigkilled_run_resumes_bit_for_bit(tmp_path):
    # Hopper ends episodes early: segments shorter than c are stored and corrected too
    flags = ["--env", "conftest:KillableHopper-v4", *TINY, "--checkpoint-every", "250"]
    a, b, killed = tmp_path / "a", tmp_path / "b", tmp_path / "killed"
    run(*flags, "--run-dir", str(a))
    run(*flags, "--run-dir", str(b))
    assert (a / "eval.csv").read_bytes() == (b / "eval.csv").read_bytes()
    assert (a / "model.pt").read_bytes() == (b / "model.pt").read_bytes()
    run(*flags, "--run-dir", str(killed), kill_at=433, expect=-signal.SIGKILL)  # after the checkpoint at 250
    assert not (killed / "model.pt").exists()
    run("--resume", str(killed))
    assert (killed / "eval.csv").read_bytes() == (a / "eval.csv").read_bytes()
    assert (killed / "model.pt").read_bytes() == (a / "model.pt").read_bytes()


def test_a_run_whose_buffer_is_its_length_is_not_extended(tmp_path):
    d = tmp_path / "run"
    flags = ["--total-timesteps", "100", "--random-samples", "100", "--frame-budget", "after-pretraining"]
    run("--env", "Pendulum-v1", *TINY, *flags, "--eval-every", "100", "--run-dir", str(d))
    assert json.loads((d / "config.json").read_text())["args"]["buffer_size"] == 200  # frames and random phase
    done = run("--resume", str(d), "--total-timesteps", "200", expect=2)
    assert "its buffer is its length (200 env steps" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--c", "0"], "--c must be positive"),
        (["--goal-dims", "0", "1", "--max-goal", "1"], "must name as many dims"),
        (["--max-goal", "10", "10", "0"], "--max-goal must be positive"),
        (["--goal-dims", "0", "1", "40", "--total-timesteps", "10", "--random-samples", "5"], "observes 32 dims"),
        (["--random-samples", "2000", "--total-timesteps", "1000"], "must be below --total-timesteps"),
        (["--env", "NoSuchEnv-v0"], "cannot make env 'NoSuchEnv-v0'"),
    ],
)
def test_bad_input_is_one_line(tmp_path, flags, message):
    done = run(*flags, "--run-dir", str(tmp_path / "r"), expect=2)
    lines = done.stderr.strip().splitlines()
    assert len([line for line in lines if line.startswith("error:")]) == 1 and message in lines[-1]
    assert "Traceback" not in done.stderr


# ----------------------------------------------------------------------------- Fig. 5a
@pytest.mark.parametrize("protocol", ["paper", "authors"])
def test_the_fig5_suite_runs_spp_td3_and_hiro_counting_the_same_frames(tmp_path, protocol):
    flags = ["--suite", "fig5", "--seeds", "1", "--protocol", protocol, "--out", str(tmp_path), "--dry-run"]
    done = subprocess.run([sys.executable, str(ROOT / "benchmark.py"), *flags], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    lines = {line.split(".py")[0].rsplit("/", 1)[1]: line for line in done.stdout.splitlines()}
    assert sorted(lines) == ["hiro", "spp_td3"]
    authors = protocol == "authors"
    # under --protocol authors both skip their random phase on the x axis and run 2M frames, on AntPush-v1
    assert ("--frame-budget after-pretraining" in lines["hiro"]) == authors and "--protocol" not in lines["hiro"]
    assert ("--protocol authors" in lines["spp_td3"]) == authors
    assert all(("--env AntPush-v1" in line) == authors for line in lines.values())
    assert all(("--total-timesteps 2000000" in line) == authors for line in lines.values())


def fake_run(root, exp_name, seed, success):
    """A run directory as the scripts leave it on AntPush, evaluated every 5000 frames (hiro.py has no --vanilla)."""
    run_dir = Path(root) / f"AntPush-v1__{exp_name}__{seed}"
    run_dir.mkdir(parents=True)
    args = {"env": "AntPush-v1", "exp_name": exp_name, "seed": seed, "eval_episodes": 10, "eval_every": 5000}
    (run_dir / "config.json").write_text(json.dumps({"args": args, "versions": {"git_commit": "0123456789abcdef"}}))
    rows = ["env_step,return_mean,return_std,success_rate"]
    rows += [f"{5000 * (i + 1)},{-900.0 + 100 * s},0.0,{s}" for i, s in enumerate(success)]
    (run_dir / "eval.csv").write_text("\n".join(rows) + "\n")
    (run_dir / "model.pt").write_bytes(b"")


def test_plot_draws_fig5a_hiro_beside_spp_td3_with_the_success_rate_every_5k_frames(tmp_path, monkeypatch):
    import plot

    for seed, (spp, hiro_success) in enumerate(
        [([0.0, 0.2, 1.0], [0.0, 0.0, 0.0]), ([0.0, 0.6, 0.6], [0.0, 0.1, 0.3])]
    ):
        fake_run(tmp_path, "spp_td3", seed + 1, spp)
        fake_run(tmp_path, "hiro", seed + 1, hiro_success)
    (tmp_path / "benchmark.json").write_text(json.dumps({"suite": "fig5", "protocol": "authors", "envs": []}))
    drawn = []
    monkeypatch.setattr(plot, "draw", lambda *a, draw=plot.draw, **k: drawn.append(draw(*a, **k)) or drawn[-1])
    assert plot.main([str(tmp_path)]) == 0
    returns, success = drawn[0].axes
    assert success.get_ylabel() == "eval success rate" and "SPP-TD3" in returns.get_title()
    assert "HIRO" in returns.get_title() and "HIRO's random steps" in success.get_xlabel()
    lines = {line.get_label().split(" (")[0]: line for line in success.get_lines()}
    assert {k: v.get_color() for k, v in lines.items()} == {"SPP-TD3": "tab:blue", "HIRO": "tab:orange"}
    assert list(lines["HIRO"].get_xdata()) == [5000, 10000, 15000]
    np.testing.assert_allclose(lines["HIRO"].get_ydata(), [0.0, 0.05, 0.15])  # the mean over the two seeds
    (row,) = [
        line for line in (tmp_path / "fig5.md").read_text().splitlines() if line.startswith("| AntPush-v1 | HIRO |")
    ]
    assert "| 15000 |" in row and row.endswith("| 0.15 ± 0.15 |")  # the final success rate, mean ± std


# ----------------------------------------------------------------------------- learning check
# Does HIRO's low level learn to reach the goals its high level sets? Reacher-v4 is cheap (a 2-joint arm, 50-step
# episodes, no termination) and observes the fingertip's position relative to a target fixed for the episode (dims
# 8, 9), so a goal there is a move of the fingertip: constant torques move it 0.2-0.4 in c = 10 steps, random
# ones 0.002, so goals of +-0.1 a dim are reachable and are not reached by chance. Every HIRO default is theirs
# (noise in action units included); the env's goal dims and bounds, and a random phase and budget that fit about
# 3 CPU minutes (theirs: 100000 random steps of 3M), are ours. The measure, from the final evaluation's
# trajectories (the deterministic hierarchy, 10 episodes, 50 segments): the distance left to each segment's
# target s_t + g_t at its end, summed, over the distance at its start, summed (||g_t||). 1 is standing still.
# Expectation, fixed before the first run: below 0.5, the low level gets more than halfway on average.
LEARNING_FLAGS = [
    "--env",
    "Reacher-v4",
    "--goal-dims",
    "8",
    "9",
    "--max-goal",
    "0.1",
    "0.1",
    "--random-samples",
    "2000",
    "--total-timesteps",
    "12000",
    "--eval-every",
    "2000",
    "--seed",
    "1",
    "--save-eval-trajectories",
    "--quiet",
]


def distance_left(path, c=10):
    """Sum over the segments of an evaluation of ||s_{t+c} - target|| / the sum of ||s_t - target|| (goal dims)."""
    with np.load(path) as f:
        episode, obs, targets, next_obs, dims = (f[k] for k in ["episode", "obs", "targets", "next_obs", "target_dims"])
    start = end = 0.0
    for e in np.unique(episode):
        rows = np.flatnonzero(episode == e)
        for first in range(0, len(rows), c):
            seg = rows[first : first + c]
            np.testing.assert_allclose(targets[seg], targets[seg[:1]].repeat(len(seg), 0), atol=1e-5)  # h moves g
            start += np.linalg.norm(obs[seg[0], dims] - targets[seg[0]])
            end += np.linalg.norm(next_obs[seg[-1], dims] - targets[seg[0]])
    return end / start


# Measured here, the one run (06:23-06:30 UTC, 2m12s of CPU beside other work; `python -m pytest -m learning
# tests/test_hiro.py -k learns`): distance left 8.99 (the untrained high level's goals are near 0, so any motion
# exceeds them), 0.85, 1.09, 0.91, 1.01, 1.01 at 2000 ... 12000 steps: the low level does not learn to reach the
# goals at their defaults in this budget. Not tuned until it passes: a known failure, reported as XFAIL, and XPASS
# where a machine's numbers come out otherwise.
# The check as set is degenerate, so its failure says little about HIRO: with goal bounds 0.1, ||g|| <= 0.141,
# always within their low-level done distance 1.5 (hiro.py:239, set in ant units, where goals span +-10), so every
# low transition is done and the low critic never bootstraps (y = r); and their exploration std 1 on Reacher's +-1
# torques is about 30 times theirs relative to the action range (std 1 on the ant's +-30). The corrected rerun
# (below, XFAIL too) scales both by the ranges, --low-done-distance 0.015 (1.5 / 10 of the goal bound),
# --exploration-noise-low 0.033 (1 / 30 of the action bound) and --exploration-noise-high 0.01 (1 / 10 of the goal
# bound).
HIRO_MEASURED = (
    "HIRO seed 1 left 1.01 of the distance to its goals (not under 0.5) at 12000 steps, but the check is degenerate:"
    " goals of norm <= 0.141 are always within the low-level done distance 1.5 (in ant units), so the low critic"
    " never bootstraps, and exploration std 1 on +-1 actions is ~30x theirs relative to the range; a rerun with both"
    " scaled (done 0.015, noise 0.033 / 0.01) left 0.90 (HIRO_SCALED_MEASURED)"
)


@pytest.mark.learning
@pytest.mark.xfail(reason=HIRO_MEASURED, strict=False)
def test_the_low_level_learns_to_reach_the_goals_of_the_high_level(tmp_path):
    d = tmp_path / "reacher"
    run(*LEARNING_FLAGS, "--run-dir", str(d))
    left = [distance_left(p) for p in sorted((d / "trajectories").glob("step_*.npz"))]
    print("hiro: distance left at the segments' ends, per evaluation (2000 ... 12000 steps):", left)
    assert left[-1] < 0.5, left


# The same check with HIRO's scales carried over from the ant to Reacher by the ranges (the rerun the XFAIL above
# names): the low-level done distance 1.5 of goals spanning +-10 becomes 0.015 of goals spanning +-0.1; the
# exploration std 1 on the ant's +-30 torques becomes 0.033 on Reacher's +-1; the high level's std 1 on goals of
# +-10 becomes 0.01 on +-0.1. Every other setting and the measure as above. Expectation, fixed and committed before
# its first run: the final evaluation's distance left below 0.5.
SCALED_FLAGS = ["--low-done-distance", "0.015", "--exploration-noise-low", "0.033", "--exploration-noise-high", "0.01"]


# Measured here, its one run (11:01-11:03 UTC, 1m24s of CPU beside one training; `python -m pytest -m learning -s
# tests/test_hiro.py -k scales_carried_over`): distance left 8.99, 1.02, 0.99, 0.89, 1.09, 0.90 at 2000 ... 12000
# steps: with the scales carried over the low level still does not get halfway to its goals in 10000 learning steps.
# Not tuned: XFAIL with these numbers.
HIRO_SCALED_MEASURED = (
    "HIRO seed 1 with done 0.015 and noise 0.033 / 0.01 left 0.90 of the distance to its goals (not under 0.5) at"
    " 12000 steps (8.99, 1.02, 0.99, 0.89, 1.09, 0.90 per evaluation)"
)


@pytest.mark.learning
@pytest.mark.xfail(reason=HIRO_SCALED_MEASURED, strict=False)
def test_the_low_level_learns_to_reach_the_goals_with_the_scales_carried_over(tmp_path):
    d = tmp_path / "reacher-scaled"
    run(*LEARNING_FLAGS, *SCALED_FLAGS, "--run-dir", str(d))
    left = [distance_left(p) for p in sorted((d / "trajectories").glob("step_*.npz"))]
    print("hiro (scaled): distance left at the segments' ends, per evaluation (2000 ... 12000 steps):", left)
    assert left[-1] < 0.5, left
