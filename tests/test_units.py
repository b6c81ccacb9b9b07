"""Unit tests of the pieces of the three scripts that are easy to get wrong, each set up by hand.

The scripts share nothing, so every common piece is tested in each of them (the `spp` fixture);
algorithm-specific tests follow at the end.
"""

import dataclasses
import os

import gymnasium as gym
import numpy as np
import pytest
import torch

import harness
import spp_ddpg
import spp_sac
import spp_td3

SCRIPTS = {"spp_td3": (spp_td3, "SPPTD3"), "spp_ddpg": (spp_ddpg, "SPPDDPG"), "spp_sac": (spp_sac, "SPPSAC")}


@pytest.fixture(params=list(SCRIPTS))
def spp(request):
    return SCRIPTS[request.param][0]


def make_args(spp, **overrides):
    base = dict(env="ToyPoint-v0", total_timesteps=1000, random_samples=200, quiet=True)
    return spp.resolve_args(spp.Args(**{**base, **overrides}))


def make_agent(spp, args, env_id: str = "ToyPoint-v0"):
    env = gym.make(env_id)
    dims = spp.planning_target_dims(env)
    agent_class = getattr(spp, SCRIPTS[spp.__name__][1])
    return agent_class(args, env.observation_space.shape[0], env.action_space, dims, torch.device("cpu")), env


def critics(agent):
    return [getattr(agent, name) for name in ["qf", "qf1", "qf2"] if hasattr(agent, name)]


def batch_of(spp, n: int, obs_dim: int, action_dim: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return harness.Batch(
        torch.randn(n, obs_dim, generator=g),
        torch.rand(n, action_dim, generator=g) * 4 - 2,
        torch.randn(n, generator=g),
        torch.randn(n, obs_dim, generator=g),
        torch.zeros(n),
    )


# ----------------------------------------------------------------------------- normaliser
def test_normalizer_maps_unit_cube_onto_bounds_and_back(spp):
    norm = spp.TargetNormalizer(2, torch.device("cpu"))
    norm.lo, norm.hi = torch.tensor([-1.0, 2.0]), torch.tensor([3.0, 10.0])
    norm.update_map()
    u = torch.tensor([[-1.0, -1.0], [1.0, 1.0], [0.0, 0.5]])
    z = norm.to_state(u)
    assert torch.allclose(z, torch.tensor([[-1.0, 2.0], [3.0, 10.0], [1.0, 8.0]]))
    assert torch.allclose(norm.to_unit(z), u)


def test_normalizer_bounds_are_buffer_percentiles_and_only_widen(spp):
    norm = spp.TargetNormalizer(1, torch.device("cpu"))
    norm.update(torch.arange(101, dtype=torch.float32).unsqueeze(1))  # 0..100: 1st pct 1, 99th pct 99
    assert norm.lo.item() == 1.0 and norm.hi.item() == 99.0
    norm.update(torch.full((50, 1), 50.0))  # a narrower buffer must not shrink the range
    assert norm.lo.item() == 1.0 and norm.hi.item() == 99.0
    norm.update(torch.linspace(-200, 0, 101).unsqueeze(1))
    assert norm.lo.item() == -198.0 and norm.hi.item() == 99.0


def test_normalizer_bounds_are_the_sorted_values_at_the_1st_and_99th_percentile_ranks(spp):
    g = torch.Generator().manual_seed(0)
    states = torch.randn(10_007, 3, generator=g) * torch.tensor([1.0, 5.0, 0.1])
    norm = spp.TargetNormalizer(3, torch.device("cpu"))
    norm.update(states)
    ranked = states.sort(0).values
    assert torch.equal(norm.lo, ranked[round(0.01 * 10_006)]) and torch.equal(norm.hi, ranked[round(0.99 * 10_006)])


def widened_sorted_percentiles(buffer, lo, hi):
    """What the normaliser must give, by a sort: lo, hi (None at first) widened to the 1st and 99th percentiles
    of the s_{t+1} that the buffer holds."""
    ranked = buffer.get(torch.arange(buffer.size)).next_obs.sort(0).values
    n = len(ranked)
    p_lo, p_hi = ranked[round(0.01 * (n - 1))], ranked[round(0.99 * (n - 1))]
    return (p_lo, p_hi) if lo is None else (torch.minimum(lo, p_lo), torch.maximum(hi, p_hi))


def test_normalizer_reading_a_buffer_in_chunks_gives_the_bounds_a_full_sort_would(spp):
    """Seven recomputations while a fifo buffer fills, wraps and drifts, each reading only the transitions stored
    since the one before, 500 at a time; and each what a normaliser holding only the bounds gets from all of D."""
    buffer = harness.ReplayBuffer(3000, 4, 1, "fifo", torch.device("cpu"))
    norm = spp.TargetNormalizer(4, torch.device("cpu"))
    rng = np.random.default_rng(0)
    obs, lo, hi, moved = rng.standard_normal(4), None, None, []
    for t in range(7000):
        next_obs = rng.standard_normal(4) * (1 + t / 2000) + t / 1000 * np.array([1, -1, 0, 0])  # drifts, widens
        ended = t % 97 == 96
        buffer.add(obs, [0.0], 0.0, next_obs, ended, False)
        obs = rng.standard_normal(4) if ended else next_obs
        if t % 1000 == 999:
            before = (norm.lo.clone(), norm.hi.clone())
            norm.update(
                buffer.next_states(since=norm.seen, rows=500), stored=range(buffer.added - buffer.size, buffer.added)
            )
            rebuilt = spp.TargetNormalizer(4, torch.device("cpu"))  # a resume: the bounds, none of what was seen
            rebuilt.lo, rebuilt.hi = before
            rebuilt.update(buffer.next_states(rows=777), stored=range(buffer.added - buffer.size, buffer.added))
            assert torch.equal(rebuilt.lo, norm.lo) and torch.equal(rebuilt.hi, norm.hi), t
            kept = sum(len(v) for end in norm.beyond for ((_, v),) in end)
            assert kept <= 4 * 2 * (0.01 * buffer.size + 1), t  # about 1% of D per dim and end, not D
            lo, hi = widened_sorted_percentiles(buffer, lo, hi)
            assert torch.equal(norm.lo, lo) and torch.equal(norm.hi, hi), t
            if t > 999:
                moved += [torch.equal(a[d], b[d]) for a, b in zip(before, (norm.lo, norm.hi)) for d in range(4)]
    assert any(moved) and not all(moved)  # after the first, some recomputations widened a bound and some kept it


def test_normalizer_with_many_ties_matches_the_sort_update_after_update(spp):
    """Values from a handful of levels (a contact force: mostly 0), read 64 rows at a time into a fifo ring:
    ties at the percentile and at a pruned dim's limit give the bounds the sort gives."""
    buffer = harness.ReplayBuffer(900, 3, 1, "fifo", torch.device("cpu"))
    norm = spp.TargetNormalizer(3, torch.device("cpu"))
    rng = np.random.default_rng(1)
    lo = hi = None
    for t in range(2500):
        next_obs = [rng.choice([0.0, 0.0, 0.0, 1.0, -2.0]), float(rng.integers(-3, 4)), float(t // 500)]
        buffer.add([0.0, 0.0, 0.0], [0.0], 0.0, next_obs, t % 50 == 49, False)
        if t % 300 == 299:
            norm.update(
                buffer.next_states(since=norm.seen, rows=64), stored=range(buffer.added - buffer.size, buffer.added)
            )
            lo, hi = widened_sorted_percentiles(buffer, lo, hi)
            assert torch.equal(norm.lo, lo) and torch.equal(norm.hi, hi), t


def test_consistency_distance_masks_constant_dims(spp):
    norm = spp.TargetNormalizer(3, torch.device("cpu"))
    norm.update(torch.tensor([[0.0, 0.0, 7.0], [2.0, 4.0, 7.0]]).repeat(50, 1))  # dim 2 constant: hi == lo
    assert norm.mask.tolist() == [1.0, 1.0, 0.0]
    u = torch.tensor([[0.5, -1.0, 0.9]])
    next_state = torch.tensor([[1.0, 4.0, 123.0]])  # normalised: (0, 1, masked)
    # mean over the 2 unmasked dims of (0.5 - 0)^2 and (-1 - 1)^2
    assert norm.consistency_distance(u, next_state).item() == pytest.approx((0.25 + 4.0) / 2)


# ----------------------------------------------------------------------------- Lagrange multiplier
@pytest.mark.parametrize("threshold, grows", [(1e-6, True), (100.0, False)])
def test_lambda_grows_while_constraint_violated_and_shrinks_while_met(spp, threshold, grows):
    agent, _ = make_agent(spp, make_args(spp, consistency_threshold=threshold, lambda_learning_rate=1e-2))
    agent.normalizer.update(torch.randn(500, 2))
    b = batch_of(spp, 100, 3, 1)
    before = agent.lam.item()
    for _ in range(5):
        dist = agent.update_actor_and_lambda(b)["spp/consistency_distance"]
    assert 0 < dist.item() < 100
    after = agent.lam.item()
    assert (after > before) if grows else (after < before), (before, after)
    assert after > 0  # softplus keeps lambda positive


def test_lambda_starts_at_lambda_init(spp):
    agent, _ = make_agent(spp, make_args(spp, lambda_init=0.01))
    assert agent.lam.item() == pytest.approx(0.01, rel=1e-5)


def test_actor_step_moves_only_the_actor(spp):
    agent, _ = make_agent(
        spp,
        make_args(
            spp,
        ),
    )
    agent.normalizer.update(torch.randn(500, 2))
    frozen = {i: [p.clone() for p in m.parameters()] for i, m in enumerate([*critics(agent), agent.cm])}
    actor_before = [p.clone() for p in agent.actor.parameters()]
    agent.update_actor_and_lambda(batch_of(spp, 100, 3, 1))
    for i, module in enumerate([*critics(agent), agent.cm]):
        assert all(torch.equal(a, b) for a, b in zip(frozen[i], module.parameters())), module
        assert all(p.grad is None for p in module.parameters()), f"{module} got gradients"
    assert not all(torch.equal(a, b) for a, b in zip(actor_before, agent.actor.parameters()))


# ----------------------------------------------------------------------------- optimiser
def test_fused_adam_steps_exactly_as_torch_fused_adam_and_shares_its_checkpoints(spp):
    """Two groups with their own learning rates, a parameter without a gradient, a state_dict round trip."""
    g = torch.Generator().manual_seed(0)
    shapes = [(2, 5, 7), (2, 1, 7), (3,), ()]

    def params():
        return [
            torch.nn.Parameter(torch.randn(s, generator=torch.Generator().manual_seed(i))) for i, s in enumerate(shapes)
        ]

    ours, theirs = params(), params()

    def groups(p):
        return [{"params": p[:3], "lr": 1e-3}, {"params": p[3:], "lr": 0.1}]

    ours_opt = harness.FusedAdam(groups(ours), 1e-3)
    theirs_opt = torch.optim.Adam(groups(theirs), lr=1e-3, fused=True)
    for step in range(6):
        grads = [torch.randn(s, generator=g) for s in shapes]
        for p, q, grad in zip(ours, theirs, grads):
            no_grad = step == 2 and p.dim() == 1  # a parameter left out of one step keeps its moments and step
            p.grad = None if no_grad else grad.clone()
            q.grad = None if no_grad else grad.clone()
        ours_opt.step()
        theirs_opt.step()
        assert all(torch.equal(p, q) for p, q in zip(ours, theirs)), step
        if step == 3:  # a checkpoint of ours goes on in torch's optimiser and the other way round
            ours_state, theirs_state = ours_opt.state_dict(), theirs_opt.state_dict()
            ours_opt.load_state_dict(theirs_state)
            theirs_opt.load_state_dict(ours_state)
    assert all(
        torch.equal(ours_opt.state[p]["exp_avg_sq"], theirs_opt.state[q]["exp_avg_sq"])
        and torch.equal(ours_opt.state[p]["step"], theirs_opt.state[q]["step"])
        for p, q in zip(ours, theirs)
    )
    assert ours_opt.state[ours[2]]["step"].item() == 5


# ----------------------------------------------------------------------------- control model
def test_control_model_learns_a_known_inverse_model(spp):
    torch.manual_seed(0)
    agent, _ = make_agent(spp, make_args(spp, cm_learning_rate=3e-3))

    # s' = s + 0.3 * a on the two planned dims: CM(s, s') must recover a = (s'_0 - s_0) / 0.3
    def sample(n):
        s = torch.randn(n, 3)
        a = torch.rand(n, 1) * 4 - 2
        s_next = s.clone()
        s_next[:, :2] += 0.3 * a
        return harness.Batch(s, a, torch.zeros(n), s_next, torch.zeros(n))

    test = sample(1000)
    before = torch.nn.functional.mse_loss(agent.cm(test.obs, test.next_obs[:, :2]), test.actions).item()
    for _ in range(3000):
        agent.update_cm(sample(128))
    with torch.no_grad():
        after = torch.nn.functional.mse_loss(agent.cm(test.obs, test.next_obs[:, :2]), test.actions).item()
    assert after < 0.02 < before, (before, after)  # the actions' own variance is 4/3


def test_control_model_output_stays_within_action_bounds(spp):
    agent, _ = make_agent(
        spp,
        make_args(
            spp,
        ),
    )
    a = agent.cm(torch.randn(1000, 3) * 100, torch.randn(1000, 2) * 100)
    assert a.min().item() >= -2.0 and a.max().item() <= 2.0


# ----------------------------------------------------------------------------- truncation versus termination
def test_td_target_bootstraps_on_truncation_but_not_on_termination(spp):
    agent, _ = make_agent(
        spp,
        make_args(
            spp,
        ),
    )
    agent.normalizer.update(torch.randn(500, 2))
    b = batch_of(spp, 8, 3, 1)
    terminal = b._replace(terminations=torch.ones(8))
    assert torch.equal(agent.td_target(terminal), terminal.rewards)
    torch.manual_seed(0)
    y = agent.td_target(b)  # terminations 0: a time limit, the future still counts
    assert not torch.allclose(y, b.rewards)


class LastStepObs(gym.Wrapper):
    """Remembers the observation of the last env.step, which the reset that follows hides."""

    def step(self, action):
        out = super().step(action)
        self.last = np.array(out[0], dtype=np.float32)
        return out


@pytest.mark.parametrize("env_id, terminal", [("ToyPoint-v0", False), ("ToyPointTerminating-v0", True)])
def test_env_step_stores_the_real_last_state_and_marks_only_termination(spp, env_id, terminal):
    env = LastStepObs(gym.make(env_id))
    buffer = harness.ReplayBuffer(100, 3, 1, "stop", torch.device("cpu"))
    obs, _ = env.reset(seed=0)
    action = np.array([2.0], dtype=np.float32)
    for step in range(1, 100):
        obs, _, done = spp.env_step(env, buffer, obs, action, step)
        if done:
            break
    stored = buffer.get(torch.arange(buffer.size))  # newest first
    assert not np.allclose(obs, env.last)  # what comes back is the reset state ...
    assert torch.equal(stored.next_obs[0], torch.from_numpy(env.last))  # ... what is stored is the state it ended in
    assert stored.terminations[0].item() == float(terminal)
    assert stored.terminations[1:].sum().item() == 0.0
    assert buffer.size == (3 if terminal else 25)  # |x| > 1 after 3 pushes; else the time limit truncates


# ----------------------------------------------------------------------------- replay buffer
def test_buffer_stop_mode_fills_then_reports_full_and_fifo_overwrites_oldest(spp):
    for mode in ["stop", "fifo"]:
        buffer = harness.ReplayBuffer(3, 1, 1, mode, torch.device("cpu"))
        for i in range(5 if mode == "fifo" else 3):
            buffer.add([i], [0.0], float(i), [i + 1], False, False)
        assert buffer.size == 3
        assert buffer.full == (mode == "stop")
    assert sorted(buffer.get(torch.arange(3)).rewards.tolist()) == [2.0, 3.0, 4.0]


def test_buffer_samples_only_stored_transitions(spp):
    buffer = harness.ReplayBuffer(1000, 1, 1, "stop", torch.device("cpu"))
    for i in range(10):
        buffer.add([i], [0.0], float(i + 1), [i + 1], False, False)  # rewards 1..10; empty slots hold 0
    assert set(buffer.sample(5000).rewards.tolist()) == {float(r) for r in range(1, 11)}


def fill_episodes(buffer, n: int, episode_length: int) -> None:
    """Transition k: s = k, r = k; s' = k + 1 inside an episode, the final state k + 0.5 where one ends."""
    for k in range(n):
        ended = k % episode_length == episode_length - 1
        buffer.add([k], [0.0], float(k), [k + 0.5 if ended else k + 1], ended, ended and k % 2 == 0)


@pytest.mark.parametrize(
    "mode, capacity, n, episode_length",
    [("stop", 10, 10, 3), ("fifo", 10, 25, 3), ("fifo", 7, 40, 1), ("stop", 3000, 2500, 1)],
)
def test_buffer_stores_each_state_once_and_gives_every_transition_its_own_next_state(
    spp, mode, capacity, n, episode_length
):
    buffer = harness.ReplayBuffer(capacity, 1, 1, mode, torch.device("cpu"))
    fill_episodes(buffer, n, episode_length)  # 2500 one-step episodes: the side table of final states grows
    stored = buffer.get(torch.arange(buffer.size))
    k = stored.rewards
    assert k.tolist() == [float(n - 1 - age) for age in range(min(n, capacity))]  # the newest transitions, all
    ended = (k % episode_length) == episode_length - 1
    assert torch.equal(stored.obs[:, 0], k)
    assert torch.equal(stored.next_obs[:, 0], torch.where(ended, k + 0.5, k + 1))
    assert torch.equal(stored.terminations, (ended & (k % 2 == 0)).float())
    assert buffer.rows.shape[0] == capacity + 1  # s and s' share the rows: one state per transition, plus one
    chunks = list(buffer.next_states(rows=7))
    assert [first for first, _ in chunks] == list(range(buffer.added - buffer.size, buffer.added, 7))
    assert torch.equal(torch.cat([states for _, states in chunks]), stored.next_obs.flip(0))  # oldest first
    assert torch.equal(
        torch.cat([states for _, states in buffer.next_states(since=n - 3)]), stored.next_obs[:3].flip(0)
    )


def test_buffer_newest_next_state_is_there_before_the_next_step(spp):
    buffer = harness.ReplayBuffer(5, 2, 1, "fifo", torch.device("cpu"))
    for k in range(7):
        buffer.add([k, 0], [0.0], 0.0, [k + 1, 0], False, False)
        assert buffer.get(torch.tensor([0])).next_obs[0, 0].item() == k + 1  # an update may run right now
        assert set(buffer.sample(200).obs[:, 0].tolist()) == set(range(max(0, k - 4), k + 1))


@pytest.mark.parametrize("mode, capacity, episode_length", [("fifo", 50, 7), ("fifo", 40, 1), ("stop", 200, 3)])
def test_checkpointed_buffer_comes_back_exactly_from_its_chunks(spp, tmp_path, mode, capacity, episode_length):
    """Checkpoints at irregular intervals while a ring wraps (side table grown, slots freed and reused); each
    rebuilt buffer equals the live one, row for row and in its bookkeeping, and old chunks are dropped."""
    buffer = harness.ReplayBuffer(capacity, 2, 1, mode, torch.device("cpu"))
    checkpoints = harness.Checkpoints(str(tmp_path), spp.__name__)
    rng = np.random.default_rng(0)
    k = 0
    for interval in [1, 13, 40, 3, 90, 27, 5, 60]:
        for _ in range(interval):
            if buffer.full:
                break
            ended = k % episode_length == episode_length - 1
            buffer.add([k, -k], [rng.normal()], float(k), [k + 0.5 if ended else k + 1, 0.0], ended, False)
            k += 1
        checkpoints.save({"step": k}, {"replay": buffer})
        rebuilt = harness.ReplayBuffer(capacity, 2, 1, mode, torch.device("cpu"))
        assert harness.Checkpoints(str(tmp_path), spp.__name__).load({"replay": rebuilt})["step"] == k
        assert rebuilt.counters() == buffer.counters()
        assert torch.equal(rebuilt.rows, buffer.rows) and np.array_equal(rebuilt.final_host, buffer.final_host)
        assert torch.equal(rebuilt.final_of, buffer.final_of)
        age = torch.arange(buffer.size)
        assert all(torch.equal(x, y) for x, y in zip(rebuilt.get(age), buffer.get(age)))
        chunks = os.listdir(tmp_path / "checkpoint" / "buffer")
        assert sorted(chunks) == sorted(name for name, _ in checkpoints.chunks["replay"])  # no stale file left
        rows_on_disk = sum(len(np.load(tmp_path / "checkpoint" / "buffer" / c)["rows"]) for c in chunks)
        assert rows_on_disk <= capacity + 1 + 2 * 90  # about one buffer's worth: replaced chunks are deleted


def test_episode_recorder_replays_an_episode_to_the_same_state(spp):
    """MuJoCo's warm start and the time limit's counter come back with the replay, so the steps after it agree."""
    envs = [harness.EpisodeRecorder(gym.make("Hopper-v4")) for _ in range(2)]
    envs[0].reset(seed=4)
    envs[0].action_space.seed(0)
    for _ in range(2):  # the second episode starts from the env's own RNG stream, not a seed
        for _ in range(30):
            if envs[0].step(envs[0].action_space.sample().astype(np.float64))[2]:
                break
        envs[0].reset()
    for _ in range(17):
        obs = envs[0].step(envs[0].action_space.sample())[0]
    state = envs[0].state()
    assert len(state["actions"]) == 17 and state["reset_seed"] is None
    assert np.array_equal(envs[1].replay(state), obs)
    assert envs[1].env._elapsed_steps == envs[0].env._elapsed_steps == 17
    for _ in range(200):
        action = envs[0].action_space.sample()
        a, b = envs[0].step(action), envs[1].step(action)
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]
        if a[2] or a[3]:
            assert np.array_equal(envs[0].reset()[0], envs[1].reset()[0])


# ----------------------------------------------------------------------------- targets and presets
def plan_width(agent) -> int:
    width = agent.actor.net[-1].out_features
    return width // 2 if isinstance(agent, spp_sac.SPPSAC) else width  # SAC's actor gives a mean and a log std


def test_declared_target_dims_are_what_the_actor_plans(spp):
    agent, env = make_agent(spp, make_args(spp))
    assert spp.planning_target_dims(env) == [0, 1]
    assert plan_width(agent) == 2
    assert agent.cm.net[0].in_features == 3 + 2
    vanilla, _ = make_agent(spp, make_args(spp, vanilla=True))
    assert plan_width(vanilla) == 1 and vanilla.cm is None


def test_targets_of_a_batch_are_its_planned_dims_and_no_copy_where_every_dim_is_planned(spp):
    agent, _ = make_agent(spp, make_args(spp, env="InvertedPendulum-v5"), "InvertedPendulum-v5")  # every dim planned
    states = torch.randn(5, 4)
    assert agent.targets_of(states) is states
    env = gym.make("AntPush-v0")
    dims = spp.planning_target_dims(env)
    agent = getattr(spp, SCRIPTS[spp.__name__][1])(
        make_args(spp, env="AntPush-v0"), env.observation_space.shape[0], env.action_space, dims, torch.device("cpu")
    )
    states = torch.randn(5, env.observation_space.shape[0])
    assert len(dims) < states.shape[1] and torch.equal(agent.targets_of(states), states[:, dims])


def test_full_observation_is_the_target_by_default(spp):
    assert spp.planning_target_dims(gym.make("InvertedPendulum-v5")) == [0, 1, 2, 3]


@pytest.mark.parametrize(
    "env_id, left_out",
    [
        ("AntPush-v0", ("goal",)),
        ("PointGoal-v0", ("accelerometer",)),
        ("DoggoGoal-v0", ("accelerometer", "jointvel_", "touch_")),
    ],
)
def test_the_planner_targets_the_dims_an_envs_task_declares(spp, env_id, left_out):
    """AntPush plans all but the goal; the safety tasks leave out accelerometer, joint velocities, touch (the authors'
    get_no_velocity_indexes)."""
    env = gym.make(env_id)
    dropped = {
        i
        for name, part in env.unwrapped.obs_layout.items()
        if name.startswith(left_out)
        for i in range(part.start, part.stop)
    }
    assert dropped
    assert spp.planning_target_dims(env) == [i for i in range(env.observation_space.shape[0]) if i not in dropped]


@pytest.mark.parametrize(
    "env_id, preset",
    [
        ("Ant-v4", "mujoco"),
        ("AntPush-v0", "antpush"),
        ("DoggoGoal-v0", "safety"),
        ("DoggoButton-v0", "safety"),
        ("DoggoColumns-v0", "safety"),
        ("CarPush-v0", "safety"),
        ("CarGoal-v0", "safety"),
        ("PointGoal-v0", "safety"),
    ],
)
def test_td3_preset_follows_the_task_family(env_id, preset):
    assert spp_td3.resolve_args(spp_td3.Args(env=env_id)).preset == preset


def test_td3_presets_fill_unset_fields_and_flags_win():
    spp = spp_td3
    ant = spp.resolve_args(spp.Args(env="Ant-v4"))
    assert (ant.preset, ant.learning_rate, ant.exploration_noise, ant.random_samples) == ("mujoco", 1e-4, 0.2, 25_000)
    assert ant.buffer_size == ant.total_timesteps and ant.buffer_mode == "stop"
    doggo = spp.resolve_args(spp.Args(env="DoggoGoal-v0"))
    assert (doggo.preset, doggo.learning_rate, doggo.exploration_noise, doggo.random_samples) == (
        "safety",
        2e-4,
        0.1,
        400_000,
    )
    push = spp.resolve_args(spp.Args(env="AntPush-v0", exploration_noise=0.3))
    assert (push.preset, push.buffer_size, push.buffer_mode, push.exploration_noise) == (
        "antpush",
        250_000,
        "fifo",
        0.3,
    )
    forced = spp.resolve_args(spp.Args(env="Ant-v4", preset="antpush"))
    assert forced.random_samples == 100_000 and forced.exp_name == "spp_td3"
    assert spp.resolve_args(spp.Args(vanilla=True)).exp_name == "td3"


def test_ddpg_table2_and_its_vanilla_exploration_noise():
    spp = spp_ddpg.resolve_args(spp_ddpg.Args(env="Ant-v4"))
    assert (
        spp.learning_rate,
        spp.exploration_noise,
        spp.random_samples,
        spp.cm_learning_rate,
        spp.cm_update_batches,
        spp.consistency_threshold,
    ) == (5e-4, 0.05, 20_000, 5e-3, 100, 0.2)
    assert spp.buffer_size == spp.total_timesteps and spp.exp_name == "spp_ddpg"
    vanilla = spp_ddpg.resolve_args(spp_ddpg.Args(env="Ant-v4", vanilla=True))
    assert vanilla.exploration_noise == 0.1 and vanilla.exp_name == "ddpg"
    assert spp_ddpg.resolve_args(spp_ddpg.Args(vanilla=True, exploration_noise=0.3)).exploration_noise == 0.3


def test_sac_table6():
    args = spp_sac.resolve_args(spp_sac.Args(env="Ant-v4"))
    assert (
        args.learning_rate,
        args.critic_learning_rate,
        args.alpha,
        args.alpha_learning_rate,
        args.buffer_size,
        args.random_samples,
        args.cm_batch_size,
        args.cm_update_every,
        args.cm_update_batches,
        args.eval_every,
        args.normalize_every,
    ) == (1e-3, 1e-3, 0.2, 1e-3, 1_000_000, 10_000, 100, 1000, 100, 1000, 1000)
    assert spp_sac.resolve_args(spp_sac.Args(critic_learning_rate=5e-4)).critic_learning_rate == 5e-4


TABLE_FIELDS = [
    "gamma",
    "tau",
    "learning_rate",
    "lambda_learning_rate",
    "eval_every",
    "batch_size",
    "eval_episodes",
    "update_every",
    "gradient_steps",
    "buffer_size",
    "consistency_threshold",
    "random_samples",
    "cm_learning_rate",
    "cm_batch_size",
    "cm_update_every",
    "cm_update_epochs",
    "cm_update_batches",
]
TABLE_ONLY = {
    "spp_td3": ["exploration_noise", "policy_noise", "noise_clip"],
    "spp_ddpg": ["exploration_noise"],
    "spp_sac": ["alpha", "alpha_learning_rate"],
}


def test_every_hyperparameter_of_the_table_has_a_flag_naming_the_table(spp):
    import inspect

    source = inspect.getsource(spp.Args)
    fields = {f.name for f in dataclasses.fields(spp.Args)}
    for name in TABLE_FIELDS + TABLE_ONLY[spp.__name__]:
        assert name in fields, name
        doc = source.split(f"    {name}:")[1].split('"""')[1]
        assert "Table" in doc, name


# ----------------------------------------------------------------------------- algorithm-specific
def optimizer_steps(optimizer, param=None) -> int:
    param = optimizer.param_groups[0]["params"][0] if param is None else param
    return int(optimizer.state[param]["step"]) if param in optimizer.state else 0


@pytest.mark.parametrize("name, actor_steps", [("spp_td3", 2), ("spp_ddpg", 4), ("spp_sac", 4)])
def test_actor_steps_per_block_td3_delays_ddpg_and_sac_do_not(name, actor_steps):
    spp = SCRIPTS[name][0]
    args = make_args(spp, gradient_steps=4, batch_size=8)
    agent, _ = make_agent(spp, args)
    agent.normalizer.update(torch.randn(500, 2))
    buffer = harness.ReplayBuffer(100, 3, 1, "stop", torch.device("cpu"))
    for i in range(50):
        buffer.add([i, 0.0, 0.5], [0.1], 1.0, [i + 1, 0.0, 0.5], False, False)
    stats = spp.update_block(agent, buffer, args)
    assert optimizer_steps(agent.q_optimizer) == 4
    assert optimizer_steps(agent.actor_optimizer) == actor_steps
    assert (
        optimizer_steps(agent.actor_optimizer, agent.lambda_param) == actor_steps
    )  # lambda moves with each actor step
    assert all(torch.isfinite(v) for v in stats.values())


def test_ddpg_target_is_one_critic_on_the_target_actors_plan():
    agent, _ = make_agent(spp_ddpg, make_args(spp_ddpg))
    agent.normalizer.update(torch.randn(500, 2))
    b = batch_of(spp_ddpg, 16, 3, 1)
    with torch.no_grad():
        z_next = agent.normalizer.to_state(agent.actor_target(b.next_obs))
        expected = b.rewards + 0.99 * agent.qf_target(b.next_obs, agent.cm(b.next_obs, z_next))
    assert torch.allclose(agent.td_target(b), expected)


def test_sac_log_prob_has_the_tanh_correction():
    agent, _ = make_agent(spp_sac, make_args(spp_sac))
    obs = torch.randn(64, 3)
    u, log_prob = agent.actor(obs)
    mean, log_std = agent.actor.net(obs).chunk(2, -1)
    x = torch.atanh(u)
    reference = torch.distributions.Normal(mean, log_std.exp()).log_prob(x).sum(-1) - torch.log(1 - u**2).sum(-1)
    assert torch.allclose(log_prob, reference, atol=1e-4)


def test_sac_evaluation_uses_the_mean_target():
    agent, _ = make_agent(spp_sac, make_args(spp_sac))
    agent.normalizer.update(torch.randn(500, 2))
    obs = np.array([0.1, -0.2, 0.5])
    with torch.no_grad():
        mean = agent.actor.net(torch.tensor(obs, dtype=torch.float32)).chunk(2, -1)[0]
        expected = agent.to_action(torch.tensor(obs, dtype=torch.float32), torch.tanh(mean)).numpy()
    assert np.allclose(agent.act(obs), expected) and np.allclose(agent.act(obs), agent.act(obs))
    explored = [agent.explore(obs)[0] for _ in range(5)]
    assert not all(np.allclose(explored[0], e) for e in explored[1:])  # acting samples the plan


@pytest.mark.parametrize("target_entropy, rises", [(100.0, True), (-100.0, False)])
def test_sac_alpha_rises_while_entropy_is_below_target_and_falls_above(target_entropy, rises):
    agent, _ = make_agent(spp_sac, make_args(spp_sac, target_entropy=target_entropy))
    agent.normalizer.update(torch.randn(500, 2))
    before = agent.alpha.item()
    agent.update_actor_and_lambda(batch_of(spp_sac, 100, 3, 1))
    assert (agent.alpha.item() > before) if rises else (agent.alpha.item() < before)


def test_sac_target_entropy_defaults_to_minus_action_dim():
    agent, _ = make_agent(spp_sac, make_args(spp_sac))
    assert agent.target_entropy == -1.0


def test_sac_soft_target_subtracts_alpha_log_pi():
    soft, _ = make_agent(spp_sac, make_args(spp_sac))
    hard, _ = make_agent(spp_sac, make_args(spp_sac, soft_target=False))
    soft.normalizer.update(torch.randn(500, 2))
    for name in ["actor", "qf_target", "cm"]:
        getattr(hard, name).load_state_dict(getattr(soft, name).state_dict())
    hard.normalizer = soft.normalizer
    b = batch_of(spp_sac, 16, 3, 1)
    torch.manual_seed(5)
    y_soft = soft.td_target(b)
    torch.manual_seed(5)
    y_hard = hard.td_target(b)
    torch.manual_seed(5)
    _, log_prob = soft.actor(b.next_obs)
    assert torch.allclose(y_soft, y_hard - 0.99 * 0.2 * log_prob.detach(), atol=1e-5)


def test_td3_target_smooths_the_target_plan_clips_it_and_takes_the_smaller_critic():
    agent, _ = make_agent(spp_td3, make_args(spp_td3, policy_noise=0.0))
    agent.normalizer.update(torch.randn(500, 2))
    b = batch_of(spp_td3, 16, 3, 1)
    with torch.no_grad():
        a_next = agent.cm(b.next_obs, agent.normalizer.to_state(agent.actor_target(b.next_obs)))
        q_min = agent.qf_target(b.next_obs, a_next).min(0).values
    assert torch.allclose(agent.td_target(b), b.rewards + 0.99 * q_min)
    # huge smoothing noise is clipped at +-c, then the plan at +-1: u' = clamp(u_targ +- 0.5, -1, 1)
    loud, _ = make_agent(spp_td3, make_args(spp_td3, policy_noise=1e6, noise_clip=0.5))
    loud.normalizer = agent.normalizer
    for name in ["actor_target", "qf_target", "cm"]:
        getattr(loud, name).load_state_dict(getattr(agent, name).state_dict())
    seen = []
    original = loud.to_action
    loud.to_action = lambda obs, u: seen.append(u.clone()) or original(obs, u)
    loud.td_target(b)
    with torch.no_grad():
        u_targ = agent.actor_target(b.next_obs)
    up, down = (u_targ + 0.5).clamp(-1, 1), (u_targ - 0.5).clamp(-1, 1)
    assert torch.all(torch.isclose(seen[0], up) | torch.isclose(seen[0], down))


def test_actor_gradient_flows_through_the_control_model_into_q(spp):
    agent, _ = make_agent(spp, make_args(spp, lambda_init=1e-12))
    agent.normalizer.update(torch.randn(500, 2))
    b = batch_of(spp, 64, 3, 1)
    agent.actor_optimizer.step = lambda: None  # keep theta where the gradient was taken
    alpha = agent.alpha if spp is spp_sac else None  # the step moves alpha after the actor's gradient
    torch.manual_seed(0)
    agent.update_actor_and_lambda(b)
    got = [p.grad.clone() for p in agent.actor.parameters()]
    torch.manual_seed(0)
    if spp is spp_sac:
        u, log_prob = agent.actor(b.obs)
        a = agent.cm(b.obs, agent.normalizer.to_state(u))
        loss = (alpha * log_prob - agent.qf(b.obs, a).min(0).values).mean()
    else:
        a = agent.cm(b.obs, agent.normalizer.to_state(agent.actor(b.obs)))
        loss = -(agent.qf.q1 if spp is spp_td3 else agent.qf)(b.obs, a).mean()
    expected = torch.autograd.grad(loss, list(agent.actor.parameters()))
    assert any(g.abs().sum() > 0 for g in expected)
    for g, e in zip(got, expected):
        assert torch.allclose(g, e, atol=1e-6)


@pytest.mark.parametrize("name", ["spp_td3", "spp_ddpg"])
def test_exploration_noise_is_added_in_target_space_and_clipped(name):
    spp = SCRIPTS[name][0]
    agent, _ = make_agent(spp, make_args(spp, exploration_noise=1e6, exploration_clip=1.1))
    agent.normalizer.update(torch.randn(500, 2))
    plans = []
    original = agent.to_action
    agent.to_action = lambda obs, u: plans.append(u.clone()) or original(obs, u)
    for _ in range(5):
        action = agent.explore(np.array([0.1, -0.2, 0.5]))
        assert torch.allclose(plans[-1].abs(), torch.full((2,), 1.1), atol=1e-5)  # every dim pinned at the clip
        assert np.all(np.abs(action) <= 2.0)


def test_td3_table_values():
    args = spp_td3.resolve_args(spp_td3.Args())
    assert (
        args.gamma,
        args.tau,
        args.lambda_learning_rate,
        args.batch_size,
        args.eval_episodes,
        args.update_every,
        args.gradient_steps,
        args.policy_noise,
        args.noise_clip,
        args.consistency_threshold,
        args.cm_learning_rate,
        args.cm_batch_size,
        args.cm_update_every,
        args.cm_update_epochs,
        args.cm_update_batches,
        args.eval_every,
    ) == (0.99, 0.005, 1e-4, 100, 10, 50, 50, 0.2, 0.5, 0.2, 1e-3, 128, 500, 1, 200, 5000)


@pytest.mark.parametrize("mode", ["stop", "fifo"])
def test_main_loop_schedule(spp, monkeypatch, tmp_path, mode):
    """Pre-training, CM updates, update blocks, bound refreshes and evaluations happen at the steps of the schedule."""
    calls = {"pretrain": [], "cm": [], "update": [], "bounds": [], "eval": []}
    buffers = []
    original_buffer = harness.ReplayBuffer

    def recording_buffer(*a, **k):
        buffers.append(original_buffer(*a, **k))
        return buffers[-1]

    def record(name, fn):
        def wrapped(*a, **k):
            calls[name].append(buffers[0].added)  # transitions stored so far: the env step while collecting
            return fn(*a, **k)

        return wrapped

    monkeypatch.setattr(harness, "ReplayBuffer", recording_buffer)
    for name, attr in [
        ("pretrain", "pretrain_cm"),
        ("cm", "train_cm"),
        ("update", "update_block"),
    ]:
        monkeypatch.setattr(spp, attr, record(name, getattr(spp, attr)))
    monkeypatch.setattr(harness, "evaluate", record("eval", harness.evaluate))
    monkeypatch.setattr(spp.TargetNormalizer, "update", record("bounds", spp.TargetNormalizer.update))
    buffer_size = 1200 if mode == "stop" else 400
    args = make_args(
        spp,
        total_timesteps=1200,
        random_samples=200,
        eval_every=500,
        cm_update_every=500,
        cm_update_batches=2,
        batch_size=16,
        cm_batch_size=16,
        gradient_steps=2,
        eval_episodes=1,
        buffer_size=buffer_size,
        buffer_mode=mode,
        run_dir=str(tmp_path / "run"),
    )
    spp.train(args)
    assert calls["pretrain"] == [200]
    assert calls["cm"] == [500, 1000]
    assert calls["update"] == list(range(250, 1201, 50))
    assert calls["bounds"] == [200, 500, 1000]
    assert calls["eval"] == [500, 1000, 1200]
    assert buffers[0].size == (1200 if mode == "stop" else 400) and buffers[0].added == 1200


def test_a_full_stop_buffer_stops_collecting_but_training_goes_on(spp, monkeypatch, tmp_path):
    updates, buffers = [], []
    original_buffer, original_update = harness.ReplayBuffer, spp.update_block
    recording = lambda *a, **k: buffers.append(original_buffer(*a, **k)) or buffers[-1]  # noqa: E731
    monkeypatch.setattr(harness, "ReplayBuffer", recording)
    monkeypatch.setattr(spp, "update_block", lambda *a: updates.append(buffers[0].added) or original_update(*a))
    args = make_args(
        spp,
        total_timesteps=1000,
        random_samples=200,
        eval_every=500,
        batch_size=16,
        cm_batch_size=16,
        gradient_steps=2,
        cm_update_batches=2,
        eval_episodes=1,
        buffer_size=600,
        buffer_mode="stop",
        run_dir=str(tmp_path / "run"),
    )
    spp.train(args)
    assert buffers[0].added == 600  # Alg. 1-3: "if buffer D is not full" gates acting and storing
    assert len(updates) == (1000 - 200) // 50 and updates[-1] == 600  # the update blocks still run to the end


def test_seed_fixes_the_action_space_and_the_evaluation_env(spp):
    def draw(seed):
        env, eval_env = gym.make("ToyPoint-v0"), gym.make("ToyPoint-v0")
        harness.seed_everything(seed, env, eval_env)
        actions = [env.action_space.sample().item() for _ in range(5)]
        return actions, eval_env.reset()[0][0], torch.rand(1).item(), np.random.rand()

    assert draw(3) == draw(3)
    assert all(a != b for a, b in zip(draw(3), draw(4)))


def test_to_floats_takes_any_one_number_per_statistic_and_refuses_a_vector_by_name(spp):
    stats = {"a": torch.tensor(1.5), "b": 2, "c": torch.tensor([3.25], dtype=torch.float64), "d": torch.tensor(4)}
    assert harness.to_floats(stats) == {"a": 1.5, "b": 2.0, "c": 3.25, "d": 4.0}
    assert list(harness.to_floats(stats)) == ["a", "b", "c", "d"]  # the log's column order
    with pytest.raises(TypeError, match=r"statistic 'q' has shape \(3,\)"):
        harness.to_floats({"a": torch.tensor(1.0), "q": torch.zeros(3)})
