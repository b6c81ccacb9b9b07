"""Unit tests of the pieces of spp_td3.py that are easy to get wrong, each set up by hand."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch

import spp_td3 as spp


def make_args(**overrides) -> spp.Args:
    base = dict(env="ToyPoint-v0", total_timesteps=1000, random_samples=200, quiet=True)
    return spp.resolve_args(spp.Args(**{**base, **overrides}))


def make_agent(args: spp.Args, env_id: str = "ToyPoint-v0"):
    env = gym.make(env_id)
    dims = spp.planning_target_dims(env)
    return spp.SPPTD3(args, env.observation_space.shape[0], env.action_space, dims, torch.device("cpu")), env


def batch_of(n: int, obs_dim: int, target_dim: int, action_dim: int, seed: int = 0) -> spp.Batch:
    g = torch.Generator().manual_seed(seed)
    return spp.Batch(torch.randn(n, obs_dim, generator=g), torch.randn(n, target_dim, generator=g),
                     torch.rand(n, action_dim, generator=g) * 4 - 2, torch.randn(n, generator=g),
                     torch.randn(n, obs_dim, generator=g), torch.zeros(n))


# ----------------------------------------------------------------------------- normaliser
def test_normalizer_maps_unit_cube_onto_bounds_and_back():
    norm = spp.TargetNormalizer(2, torch.device("cpu"))
    norm.lo, norm.hi = torch.tensor([-1.0, 2.0]), torch.tensor([3.0, 10.0])
    norm.update_map()
    u = torch.tensor([[-1.0, -1.0], [1.0, 1.0], [0.0, 0.5]])
    z = norm.to_state(u)
    assert torch.allclose(z, torch.tensor([[-1.0, 2.0], [3.0, 10.0], [1.0, 8.0]]))
    assert torch.allclose(norm.to_unit(z), u)


def test_normalizer_bounds_are_buffer_percentiles_and_only_widen():
    norm = spp.TargetNormalizer(1, torch.device("cpu"))
    norm.update(torch.arange(101, dtype=torch.float32).unsqueeze(1))  # 0..100: 1st pct 1, 99th pct 99
    assert norm.lo.item() == 1.0 and norm.hi.item() == 99.0
    norm.update(torch.full((50, 1), 50.0))  # a narrower buffer must not shrink the range
    assert norm.lo.item() == 1.0 and norm.hi.item() == 99.0
    norm.update(torch.linspace(-200, 0, 101).unsqueeze(1))
    assert norm.lo.item() == -198.0 and norm.hi.item() == 99.0


def test_consistency_distance_masks_constant_dims():
    norm = spp.TargetNormalizer(3, torch.device("cpu"))
    norm.update(torch.tensor([[0.0, 0.0, 7.0], [2.0, 4.0, 7.0]]).repeat(50, 1))  # dim 2 constant: hi == lo
    assert norm.mask.tolist() == [1.0, 1.0, 0.0]
    u = torch.tensor([[0.5, -1.0, 0.9]])
    next_state = torch.tensor([[1.0, 4.0, 123.0]])  # normalised: (0, 1, masked)
    # mean over the 2 unmasked dims of (0.5 - 0)^2 and (-1 - 1)^2
    assert norm.consistency_distance(u, next_state).item() == pytest.approx((0.25 + 4.0) / 2)


# ----------------------------------------------------------------------------- Lagrange multiplier
@pytest.mark.parametrize("threshold, grows", [(1e-6, True), (100.0, False)])
def test_lambda_grows_while_constraint_violated_and_shrinks_while_met(threshold, grows):
    agent, _ = make_agent(make_args(consistency_threshold=threshold, lambda_learning_rate=1e-2))
    agent.normalizer.update(torch.randn(500, 2))
    b = batch_of(100, 3, 2, 1)
    before = agent.lam.item()
    for _ in range(5):
        _, dist = agent.update_actor_and_lambda(b)
    assert 0 < dist.item() < 100
    after = agent.lam.item()
    assert (after > before) if grows else (after < before), (before, after)
    assert after > 0  # softplus keeps lambda positive


def test_lambda_starts_at_lambda_init():
    agent, _ = make_agent(make_args(lambda_init=0.01))
    assert agent.lam.item() == pytest.approx(0.01, rel=1e-5)


def test_actor_step_moves_only_the_actor():
    agent, _ = make_agent(make_args())
    agent.normalizer.update(torch.randn(500, 2))
    frozen = {name: [p.clone() for p in getattr(agent, name).parameters()] for name in ["qf1", "qf2", "cm"]}
    actor_before = [p.clone() for p in agent.actor.parameters()]
    agent.update_actor_and_lambda(batch_of(100, 3, 2, 1))
    for name, params in frozen.items():
        assert all(torch.equal(a, b) for a, b in zip(params, getattr(agent, name).parameters())), name
        assert all(p.grad is None for p in getattr(agent, name).parameters()), f"{name} got gradients"
    assert not all(torch.equal(a, b) for a, b in zip(actor_before, agent.actor.parameters()))


# ----------------------------------------------------------------------------- control model
def test_control_model_learns_a_known_inverse_model():
    torch.manual_seed(0)
    agent, _ = make_agent(make_args(cm_learning_rate=3e-3))
    # s' = s + 0.3 * a on the two planned dims: CM(s, s') must recover a = (s'_0 - s_0) / 0.3
    def sample(n):
        s = torch.randn(n, 3)
        a = torch.rand(n, 1) * 4 - 2
        s_next = s.clone()
        s_next[:, :2] += 0.3 * a
        return spp.Batch(s, s_next[:, :2], a, torch.zeros(n), s_next, torch.zeros(n))
    test = sample(1000)
    before = torch.nn.functional.mse_loss(agent.cm(test.obs, test.next_obs[:, :2]), test.actions).item()
    for _ in range(3000):
        agent.update_cm(sample(128))
    with torch.no_grad():
        after = torch.nn.functional.mse_loss(agent.cm(test.obs, test.next_obs[:, :2]), test.actions).item()
    assert after < 0.02 < before, (before, after)  # the actions' own variance is 4/3


def test_control_model_output_stays_within_action_bounds():
    agent, _ = make_agent(make_args())
    a = agent.cm(torch.randn(1000, 3) * 100, torch.randn(1000, 2) * 100)
    assert a.min().item() >= -2.0 and a.max().item() <= 2.0


# ----------------------------------------------------------------------------- truncation versus termination
def test_td_target_bootstraps_on_truncation_but_not_on_termination():
    agent, _ = make_agent(make_args())
    agent.normalizer.update(torch.randn(500, 2))
    b = batch_of(8, 3, 2, 1)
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
def test_env_step_stores_the_real_last_state_and_marks_only_termination(env_id, terminal):
    env = LastStepObs(gym.make(env_id))
    buffer = spp.ReplayBuffer(100, 3, 2, 1, "stop", torch.device("cpu"))
    obs, _ = env.reset(seed=0)
    action = np.array([2.0], dtype=np.float32)
    for step in range(1, 100):
        obs, _, done = spp.env_step(env, buffer, obs, action, None, np.array([0, 1]), step)
        if done:
            break
    last, final_state = buffer.size - 1, torch.from_numpy(env.last)
    assert not np.allclose(obs, env.last)  # what comes back is the reset state ...
    assert torch.equal(buffer.next_obs[last], final_state)  # ... what is stored is the state the episode ended in
    assert torch.equal(buffer.targets[last], final_state[:2])  # random phase: z_t = s_{t+1}
    assert buffer.terminations[last].item() == float(terminal)
    assert buffer.terminations[:last].sum().item() == 0.0
    if not terminal:
        assert buffer.size == 25  # the time limit truncated it


# ----------------------------------------------------------------------------- replay buffer
def test_buffer_stop_mode_fills_then_reports_full_and_fifo_overwrites_oldest():
    for mode in ["stop", "fifo"]:
        buffer = spp.ReplayBuffer(3, 1, 0, 1, mode, torch.device("cpu"))
        for i in range(5 if mode == "fifo" else 3):
            buffer.add([i], [], [0.0], float(i), [i + 1], False)
        assert buffer.size == 3
        assert buffer.full == (mode == "stop")
    assert sorted(buffer.rewards.tolist()) == [2.0, 3.0, 4.0]


def test_update_block_samples_only_stored_transitions():
    buffer = spp.ReplayBuffer(1000, 1, 0, 1, "stop", torch.device("cpu"))
    for i in range(10):
        buffer.add([i], [], [0.0], float(i), [i], False)
    assert buffer.sample(5000).rewards.max().item() == 9.0


# ----------------------------------------------------------------------------- targets and presets
def test_declared_target_dims_are_what_the_actor_plans():
    agent, env = make_agent(make_args())
    assert spp.planning_target_dims(env) == [0, 1]
    assert agent.actor.net[-1].out_features == 2
    assert agent.cm.net[0].in_features == 3 + 2
    vanilla, _ = make_agent(make_args(vanilla=True))
    assert vanilla.actor.net[-1].out_features == 1 and vanilla.cm is None


def test_full_observation_is_the_target_by_default():
    assert spp.planning_target_dims(gym.make("InvertedPendulum-v4")) == [0, 1, 2, 3]


def test_presets_fill_unset_fields_and_flags_win():
    ant = spp.resolve_args(spp.Args(env="Ant-v4"))
    assert (ant.preset, ant.learning_rate, ant.exploration_noise, ant.random_samples) == ("mujoco", 1e-4, 0.2, 25_000)
    assert ant.buffer_size == ant.total_timesteps and ant.buffer_mode == "stop"
    doggo = spp.resolve_args(spp.Args(env="DoggoGoal-v0"))
    assert (doggo.preset, doggo.learning_rate, doggo.exploration_noise, doggo.random_samples) == ("safety", 2e-4, 0.1, 400_000)
    push = spp.resolve_args(spp.Args(env="AntPush-v0", exploration_noise=0.3))
    assert (push.preset, push.buffer_size, push.buffer_mode, push.exploration_noise) == ("antpush", 250_000, "fifo", 0.3)
    forced = spp.resolve_args(spp.Args(env="Ant-v4", preset="antpush"))
    assert forced.random_samples == 100_000 and forced.exp_name == "spp_td3"
    assert spp.resolve_args(spp.Args(vanilla=True)).exp_name == "td3"


def test_every_table3_hyperparameter_has_a_flag_naming_its_table():
    fields = {f.name: f for f in dataclasses.fields(spp.Args)}
    for name in ["gamma", "tau", "learning_rate", "lambda_learning_rate", "eval_every", "batch_size", "eval_episodes",
                 "update_every", "gradient_steps", "exploration_noise", "policy_noise", "noise_clip", "buffer_size",
                 "consistency_threshold", "random_samples", "cm_learning_rate", "cm_batch_size", "cm_update_every",
                 "cm_update_epochs", "cm_update_batches"]:
        assert name in fields, name
    import inspect
    source = inspect.getsource(spp.Args)
    for name in ["gamma", "learning_rate", "cm_update_batches", "random_samples"]:
        doc = source.split(f"    {name}:")[1].split('"""')[1]
        assert "Table" in doc, name
