"""D3G: Deep Deterministic Dynamics Gradients (Edwards et al., ICML 2020), the SPP-RL paper's third baseline.

D3G learns Q(s, s') over pairs of states rather than Q(s, a). A model M proposes the next state s + M(s), an
inverse dynamics model I(s, s') turns a pair of states into the action between them, and a forward model f(s, a)
predicts where an action leads. M climbs Q through the "cycle" s -> s + M(s) -> a = I(s, s + M(s)) -> s + f(s, a),
which keeps its proposals reachable (the role SPP's Lagrange constraint plays). The SPP-RL paper compares it with
SPP-TD3 in Figures 3b, 3e and 4 and gives no D3G hyperparameters of its own (App. D covers only its algorithms), so
every default here is the D3G code's MuJoCo default: github uber-research/D3G at 475a1f2, `D3G/D3G.py` (the agent)
and `D3G/main.py` (the loop), cited below by file:line. That code runs on gym 0.x and mujoco-py; this file is a
new implementation of it on gymnasium 1.x, with the harness of spp_td3.py.

    python d3g.py --env Ant-v4
    python d3g.py --env DoggoGoal-v0 --total-timesteps 2000000

Where to change what (the algorithm, top to bottom; the run's bookkeeping is harness.py's):
- the critic Q(s, s') and its target: `TwinQNetwork` (over 2S inputs) and `D3G.td_target`, `D3G.update_critics`;
- the proposal model M and its cycle loss: `StateModel`, `D3G.update_model`;
- the inverse dynamics I(s, s') (D3G.py calls it the actor) and the forward model f(s, a): `InverseModel`,
  `ForwardModel`, `D3G.update_inverse`, `D3G.update_forward_model`;
- the schedule (random phase, one update per env step, evaluations): `StepSchedule`, asked by `train`, the main
  loop;
- a new network, optimiser or learnable tensor on the agent: an attribute of `D3G` is checkpointed and restored on
  resume by its type (`harness.agent_state`); model.pt holds what `D3G.state_dict` names;
- hyperparameters: `Args` (each field's help names the D3G code's default), `validate`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from typing import Annotated, Optional

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

import harness

try:
    import envs  # noqa: F401  registers AntPush-v0 and the safety-gym level-0 tasks
except ModuleNotFoundError as error:
    if error.name != "envs":
        raise


# ----------------------------------------------------------------------------- arguments
@dataclass
class Args(harness.RunFlags):
    """D3G on any gymnasium env with Box spaces, every default the D3G code's (uber-research/D3G, D3G/main.py and
    D3G/D3G.py); the experiment and harness flags are spp_td3.py's."""

    # --- experiment
    env: str = "Ant-v4"
    """gymnasium env id (Box observation and action spaces); importing envs/ registers AntPush-v0 and the safety
    tasks"""
    env_kwargs: str = "{}"
    """keyword arguments for gym.make of the training and the evaluation env, a JSON object: e.g. '{"frame_skip": 10}'
    or, on Ant-v4, '{"use_contact_forces": true}' (recorded in config.json, kept by --resume)"""
    total_timesteps: Annotated[int, harness.POSITIVE] = 1_000_000
    """env steps in all, the random phase included (D3G/main.py --max_timesteps 1e6)"""
    exp_name: str = "d3g"
    """name of the run, in its directory name and config"""
    save_eval_trajectories: bool = False
    """store each evaluation's states s_t, proposed next states s_t + M(s_t) and s_{t+1} in run_dir/trajectories/"""

    # --- D3G (the SPP-RL paper gives none: D3G/main.py's and D3G/D3G.py's defaults)
    gamma: float = 0.99
    """discount (main.py --discount 0.99)"""
    tau: float = 0.005
    """Polyak coefficient of the critic's and the model M's targets (main.py --tau 0.005)"""
    learning_rate: Annotated[float, harness.POSITIVE] = 3e-4
    """Adam learning rate of Q, M, I and f (D3G.py:114-126, lr=3e-4 each)"""
    batch_size: Annotated[int, harness.POSITIVE] = 256
    """minibatch size of every update (main.py --batch_size 256)"""
    policy_delay: Annotated[int, harness.POSITIVE] = 2
    """M and the targets move every policy_delay updates (main.py --policy_freq 2; D3G.py:204)"""
    exploration_noise: float = 0.1
    """std of the Gaussian noise on the executed action, in units of the half action range (main.py --expl_noise
    0.1, times max_action)"""
    random_samples: int = 10_000
    """random-action steps that start the run; updates begin after them (main.py --start_timesteps 1e4, also in
    mujoco_experiments/run_D3G_experiments.sh)"""
    buffer_size: Annotated[int, harness.POSITIVE] = 1_000_000
    """replay buffer capacity, a ring (utils.py ReplayBuffer max_size=1e6)"""
    eval_every: Annotated[int, harness.POSITIVE] = 5000
    """env steps between evaluations (main.py --eval_freq 5e3)"""
    eval_episodes: Annotated[int, harness.POSITIVE] = 10
    """episodes of the deterministic policy per evaluation (main.py eval_policy, eval_episodes=10)"""
    log_every: Annotated[int, harness.POSITIVE] = 1000
    """env steps between two logged updates' losses (one host sync each; D3G/main.py logs none)"""


def resolve_args(args: Args) -> Args:
    """Nothing is left to fill: every D3G default is one number (kept so the harness is spp_td3.py's)."""
    return args


def validate(args: Args) -> None:
    """Numbers out of range, and an --env-kwargs that is no JSON object, are refused before anything is built."""
    harness.check_declared(args)  # --env-kwargs, the ranges and SPP-only marks declared in Args, --device
    if not 0 < args.gamma <= 1 or not 0 < args.tau <= 1:
        harness.fail(f"--gamma and --tau must lie in (0, 1], got {args.gamma} and {args.tau}")
    if args.exploration_noise < 0:
        harness.fail(f"--exploration-noise must be >= 0, got {args.exploration_noise}")
    if args.random_samples < 0:
        harness.fail(f"--random-samples must be >= 0, got {args.random_samples}")
    if args.random_samples >= args.total_timesteps:
        harness.fail(
            f"--random-samples ({args.random_samples}) must be below --total-timesteps ({args.total_timesteps}): "
            "the run would never train"
        )
    if 0 < args.random_samples < args.batch_size:  # the first update samples a batch from the random phase
        harness.fail(
            f"--batch-size ({args.batch_size}) cannot exceed the random phase --random-samples ({args.random_samples})"
        )


# ----------------------------------------------------------------------------- networks (D3G/D3G.py)
def mlp(in_dim: int, out_dim: int, hidden: tuple[int, ...], activation: type[nn.Module]) -> nn.Sequential:
    layers, width = [], in_dim
    for h in hidden:
        layers += [nn.Linear(width, h), activation()]
        width = h
    return nn.Sequential(*layers, nn.Linear(width, out_dim))


class StateModel(nn.Module):
    """M(s): S -> 256 ReLU -> 256 ReLU -> S, the proposed change of state; s + M(s) is the next state D3G aims for
    (D3G.py:26-37, `Model`)."""

    def __init__(self, obs_dim: int):
        super().__init__()
        self.net = mlp(obs_dim, obs_dim, (256, 256), nn.ReLU)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


class ForwardModel(nn.Module):
    """f(s, a): (S + A) -> 256 ReLU -> 256 ReLU -> S, the predicted change of state under a (D3G.py:11-24)."""

    def __init__(self, obs_dim: int, action_dim: int):
        super().__init__()
        self.net = mlp(obs_dim + action_dim, obs_dim, (256, 256), nn.ReLU)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, action], -1))


class InverseModel(nn.Module):
    """I(s, s'): 2S -> 256 ReLU -> 256 ReLU -> A tanh, mapped onto the action bounds: the action that takes s to s'
    (D3G.py:40-59, `Actor`: max_action * tanh, the same where the bounds are +-max_action)."""

    def __init__(self, obs_dim: int, action_low: np.ndarray, action_high: np.ndarray):
        super().__init__()
        self.net = mlp(2 * obs_dim, len(action_low), (256, 256), nn.ReLU)
        self.register_buffer("action_scale", torch.tensor((action_high - action_low) / 2, dtype=torch.float32))
        self.register_buffer("action_bias", torch.tensor((action_high + action_low) / 2, dtype=torch.float32))

    def forward(self, obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        return self.action_bias + self.action_scale * torch.tanh(self.net(torch.cat([obs, next_obs], -1)))


class TwinQNetwork(nn.Module):
    """Q_phi1(s, s'), Q_phi2(s, s'): each 2S -> 256 ReLU -> 256 ReLU -> 1 (D3G.py:62-97, `Critic`), built as
    spp_td3.py's twin critic over (s, a) with the next state in the action's place.

    The twins are one batched network: a layer holds both critics' weights as one (2, in, out) tensor, so it
    costs one batched matmul instead of two. It computes what two `mlp(S + A, 1, (256, 256), nn.ReLU)` critics
    would, each starting as nn.Linear layers do (as D3G.py's), U(+-1/sqrt(fan_in)): critic i's layer l is
    x @ weights[l][i] + biases[l][i] (weights[l][i] is an nn.Linear weight transposed).
    """

    def __init__(self, obs_dim: int, action_dim: int, hidden: tuple[int, ...] = (256, 256), critics: int = 2):
        super().__init__()
        sizes = [obs_dim + action_dim, *hidden, 1]
        self.weights, self.biases = nn.ParameterList(), nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            bound = 1 / math.sqrt(fan_in)
            self.weights.append(nn.Parameter(torch.empty(critics, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(critics, 1, fan_out).uniform_(-bound, bound)))

    def forward(self, obs: torch.Tensor, action: torch.Tensor, critics: Optional[slice] = None) -> torch.Tensor:
        """(critics, B): every critic's (or the selected ones') Q of every (s, a) of the batch."""
        layers = list(zip(self.weights, self.biases))
        if critics is not None:  # only then: a sliced parameter's backward writes its gradient into a zeroed copy
            layers = [(w[critics], b[critics]) for w, b in layers]
        x = torch.cat([obs, action], -1).expand(len(layers[0][0]), -1, -1)
        for layer, (w, b) in enumerate(layers):
            x = torch.baddbmm(b, x, w)
            if layer < len(layers) - 1:
                x = F.relu(x)
        return x.squeeze(-1)

    def q1(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q_phi1 alone, at the cost of one critic: D3G's model M climbs Q_phi1 (D3G.py:210)."""
        return self(obs, action, slice(0, 1))[0]


# ----------------------------------------------------------------------------- replay buffer


# ----------------------------------------------------------------------------- the agent and its updates
class D3G:
    """Q_phi1(s, s'), Q_phi2(s, s') and their targets, the proposal model M and its target, the inverse model I, the
    forward model f, an Adam optimiser each (D3G.py:99-136). D3G.py also copies f into a target that no update
    reads: left out."""

    def __init__(self, args: Args, obs_dim: int, action_space: gym.spaces.Box, device: torch.device):
        self.args, self.device = args, device
        low, high = action_space.low.astype(np.float64), action_space.high.astype(np.float64)
        self.action_scale = torch.tensor((high - low) / 2, dtype=torch.float32, device=device)
        self.action_low = torch.tensor(low, dtype=torch.float32, device=device)
        self.action_high = torch.tensor(high, dtype=torch.float32, device=device)
        self.qf, self.qf_target = TwinQNetwork(obs_dim, obs_dim).to(device), TwinQNetwork(obs_dim, obs_dim).to(device)
        self.qf_target.load_state_dict(self.qf.state_dict())
        self.model, self.model_target = StateModel(obs_dim).to(device), StateModel(obs_dim).to(device)
        self.model_target.load_state_dict(self.model.state_dict())
        self.inverse = InverseModel(obs_dim, low, high).to(device)
        self.forward_model = ForwardModel(obs_dim, len(low)).to(device)
        self.q_optimizer = torch.optim.Adam(self.qf.parameters(), lr=args.learning_rate)
        self.model_optimizer = torch.optim.Adam(self.model.parameters(), lr=args.learning_rate)
        self.inverse_optimizer = torch.optim.Adam(self.inverse.parameters(), lr=args.learning_rate)
        self.forward_optimizer = torch.optim.Adam(self.forward_model.parameters(), lr=args.learning_rate)
        self.model_params = list(self.model.parameters())
        self.online_params = [*self.qf.parameters(), *self.model.parameters()]
        self.target_params = [*self.qf_target.parameters(), *self.model_target.parameters()]
        self.updates = 0  # D3G.py's total_it: for the delay of M and the targets
        self.obs_buffer = torch.zeros(obs_dim, device=device)
        self.noise_buffer = torch.zeros(len(low), device=device)

    def proposal(self, obs: torch.Tensor, model: Optional[StateModel] = None) -> torch.Tensor:
        """s + M(s): the next state D3G aims for."""
        return obs + (model or self.model)(obs)

    def cycle(self, obs: torch.Tensor, proposed: torch.Tensor) -> torch.Tensor:
        """s + f(s, I(s, s')): where the action that I picks for reaching s' really leads, by f."""
        return obs + self.forward_model(obs, self.inverse(obs, proposed))

    @torch.inference_mode()
    def explore(self, obs: np.ndarray) -> np.ndarray:
        """main.py:196-199: a = I(s, s + M(s)) + N(0, expl_noise * max_action), clipped to the action bounds."""
        s = self.obs_buffer.copy_(torch.from_numpy(obs))
        noise = self.noise_buffer.normal_(0.0, self.args.exploration_noise).mul_(self.action_scale)
        action = self.inverse(s, self.proposal(s)) + noise
        return torch.maximum(torch.minimum(action, self.action_high), self.action_low).cpu().numpy()

    @torch.inference_mode()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic policy of evaluation (D3G.py:138-146, select_action): a = I(s, s + M(s))."""
        s = self.obs_buffer.copy_(torch.from_numpy(obs))
        return self.inverse(s, self.proposal(s)).cpu().numpy()

    @torch.inference_mode()
    def planned_state(self, obs: np.ndarray) -> np.ndarray:
        """The proposed next state s + M(s), for --save-eval-trajectories."""
        s = self.obs_buffer.copy_(torch.from_numpy(obs))
        return self.proposal(s).cpu().numpy()

    @torch.no_grad()
    def td_target(self, b: harness.Batch) -> torch.Tensor:
        # D3G.py:164-171: s'' = s' + M_targ(s'), then the cycle through the online I and f,
        # y = r + gamma * (1 - terminal) * min_i Q_targ,i(s', s' + f(s', I(s', s'')))
        next_cycle = self.cycle(b.next_obs, self.proposal(b.next_obs, self.model_target))
        q_next = self.qf_target(b.next_obs, next_cycle).min(0).values
        return b.rewards + self.args.gamma * (1.0 - b.terminations) * q_next

    def update_critics(self, b: harness.Batch) -> dict[str, torch.Tensor]:
        y = self.td_target(b)
        # D3G.py:174-182: Q(s, s') on the transitions as they happened, both critics to y
        q1, q2 = self.qf(b.obs, b.next_obs)
        qf1_loss, qf2_loss = F.mse_loss(q1, y), F.mse_loss(q2, y)
        self.q_optimizer.zero_grad()
        (qf1_loss + qf2_loss).backward()
        self.q_optimizer.step()
        return {
            "losses/qf1_loss": qf1_loss.detach(),
            "losses/qf2_loss": qf2_loss.detach(),
            "losses/qf1_values": q1.detach().mean(),
        }

    def update_inverse(self, b: harness.Batch) -> dict[str, torch.Tensor]:
        # D3G.py:184-191: I(s, s') regresses the action taken
        loss = F.mse_loss(self.inverse(b.obs, b.next_obs), b.actions)
        self.inverse_optimizer.zero_grad()
        loss.backward()
        self.inverse_optimizer.step()
        return {"losses/inverse_loss": loss.detach()}

    def update_forward_model(self, b: harness.Batch) -> dict[str, torch.Tensor]:
        # D3G.py:193-201: f(s, a) regresses the change of state s' - s
        loss = F.mse_loss(self.forward_model(b.obs, b.actions), b.next_obs - b.obs)
        self.forward_optimizer.zero_grad()
        loss.backward()
        self.forward_optimizer.step()
        return {"losses/forward_loss": loss.detach()}

    def update_model(self, b: harness.Batch) -> dict[str, torch.Tensor]:
        # D3G.py:205-217: M climbs Q_phi1 at the cycled state, and the cycle must return to the proposal:
        # loss = -Q_phi1(s, s + f(s, I(s, s + M(s)))) + ||s + f(s, I(s, s + M(s))) - (s + M(s))||^2
        proposed = self.proposal(b.obs)
        cycled = self.cycle(b.obs, proposed)
        gradient_loss = -self.qf.q1(b.obs, cycled).mean()
        cycle_loss = F.mse_loss(cycled, proposed)
        self.model_optimizer.zero_grad()
        # only M moves here: the gradient flows through Q, I and f, whose own updates start by zeroing their grads
        (gradient_loss + cycle_loss).backward(inputs=self.model_params)
        self.model_optimizer.step()
        return {"losses/model_loss": gradient_loss.detach(), "losses/cycle_loss": cycle_loss.detach()}

    @torch.no_grad()
    def update_targets(self) -> None:
        # D3G.py:220-225: phi_targ = (1 - tau) phi_targ + tau phi, and M's target the same
        torch._foreach_lerp_(self.target_params, self.online_params, self.args.tau)

    def state_dict(self) -> dict:
        names = ["qf", "qf_target", "model", "model_target", "inverse", "forward_model"]
        return {name: getattr(self, name).state_dict() for name in names}


def update_block(agent: D3G, buffer: harness.ReplayBuffer, args: Args) -> dict[str, torch.Tensor]:
    """D3G.py:156-225, train(): one minibatch for the critic, I and f, and every policy_delay updates M and the
    targets."""
    batch = buffer.sample(args.batch_size)
    agent.updates += 1
    stats = agent.update_critics(batch)
    stats.update(agent.update_inverse(batch))
    stats.update(agent.update_forward_model(batch))
    if agent.updates % args.policy_delay == 0:
        stats.update(agent.update_model(batch))
        agent.update_targets()
    return stats


# ----------------------------------------------------------------------------- main loop (D3G/main.py)
@dataclass
class Loop:
    """The main loop's counters, saved in every checkpoint."""

    step: int = 0
    episode_return: float = 0.0
    episode_length: int = 0
    last_eval: float = float("nan")


def env_step(
    env: gym.Env, buffer: harness.ReplayBuffer, obs: np.ndarray, action: np.ndarray, step: int
) -> tuple[np.ndarray, float, bool]:
    """Act once and store (s_t, a_t, r_{t+1}, s_{t+1}) in D.

    gymnasium 1.x: the stored s_{t+1} is the real last state even when the episode was truncated, and only
    termination (not truncation) marks it terminal, so the critic still bootstraps at a time limit (main.py:203 sets
    done_bool to 0 at the time limit to the same end).
    """
    next_obs, reward, terminated, truncated, _ = env.step(action)
    if not (np.isfinite(next_obs).all() and np.isfinite(reward)):
        raise FloatingPointError(f"non-finite observation or reward from the env at env step {step}")
    buffer.add(obs, action, float(reward), next_obs, terminated or truncated, terminated)
    if terminated or truncated:
        next_obs, _ = env.reset()
    return next_obs, float(reward), terminated or truncated


@dataclass
class Learner:
    """The run's agent with what it collects on and is evaluated on (the harness's unit of a checkpoint)."""

    name: str  # "d3g"
    agent: D3G
    eval_env: gym.Env
    env: Optional[harness.EpisodeRecorder] = None
    buffer: Optional[harness.ReplayBuffer] = None
    obs: Optional[np.ndarray] = None
    loop: Loop = dataclasses.field(default_factory=Loop)
    files: str = ""  # the suffix of its eval and model files: eval.csv and model.pt

    def scalars(self, run: harness.RunLog, values: dict[str, float], step: int) -> None:
        prefix = f"{self.name}/" if self.files else ""
        run.scalars({prefix + k: v for k, v in values.items()}, step)


def make_learners(args: Args, device: torch.device) -> tuple[list[Learner], list[int]]:
    """The run's agent with its env, replay buffer D (a ring, as utils.py's) and evaluation env."""
    env = harness.EpisodeRecorder(harness.make_env(args.env, env_kwargs=args.env_kwargs))
    eval_env = harness.make_env(args.env, "rgb_array" if args.capture_video else None, args.env_kwargs)
    if args.capture_video:
        harness.check_rendering(eval_env, args.env)
    obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
    target_dims = list(range(obs_dim))  # M proposes the whole next state
    harness.seed_everything(args.seed, env, eval_env)
    agent = D3G(args, obs_dim, env.action_space, device)
    # D3G/utils.py's ReplayBuffer: a ring sampled uniformly (each state stored once, as for SPP)
    buffer = harness.ReplayBuffer(args.buffer_size, obs_dim, action_dim, "fifo", device)
    obs, _ = env.reset(seed=args.seed)
    return [Learner("d3g", agent, eval_env, env, buffer, obs)], target_dims


class StepSchedule:
    """D3G/main.py's schedule: a random action for the first --random-samples env steps, then one update per env step
    (main.py:211-212); an evaluation every --eval-every steps, the random phase's too, and at the end (main.py:224);
    the run ends at --total-timesteps steps."""

    def __init__(self, args: Args):
        self.args, self.offset = args, 0  # every env step is a frame of the budget and the x axis

    def updates(self, learner: Learner, step: int) -> bool:
        return step > self.args.random_samples

    def end_of_step(self, loop: Loop, step: int) -> tuple[bool, bool]:
        """(evaluating, finished) after this env step."""
        finished = step == self.args.total_timesteps
        return step % self.args.eval_every == 0 or finished, finished


def make_schedule(args: Args) -> StepSchedule:
    return StepSchedule(args)


def act_and_store(learner: Learner, action: np.ndarray, run: harness.RunLog, step: int, shown: int) -> bool:
    """One env step of the learner, stored in its D; at an episode's end its return and length are logged. Whether
    the episode ended."""
    learner.obs, reward, ended = env_step(learner.env, learner.buffer, learner.obs, action, step)
    loop = learner.loop
    loop.episode_return += reward
    loop.episode_length += 1
    if ended:
        episode = {"charts/episodic_return": loop.episode_return, "charts/episodic_length": loop.episode_length}
        learner.scalars(run, episode, shown)
        loop.episode_return, loop.episode_length = 0.0, 0
    return ended


def update(learner: Learner, run: harness.RunLog, args: Args, step: int, shown: int) -> None:
    """One D3G update; every --log-every steps its statistics checked finite (one host sync) and logged."""
    stats = update_block(learner.agent, learner.buffer, args)
    if step % args.log_every == 0:
        stats = harness.to_floats(stats)
        if not all(np.isfinite(v) for v in stats.values()):
            raise FloatingPointError(f"non-finite loss at env step {step}: {stats}")
        stats["charts/SPS"] = step / (time.time() - run.start)
        learner.scalars(run, stats, shown)


def train(args: Args) -> str:
    """D3G/main.py's loop: random actions for --random-samples steps, then one D3G update per env step, an
    evaluation every --eval-every steps. When each runs is the schedule's (StepSchedule)."""
    torch.set_num_threads(args.torch_threads)
    learners, target_dims = make_learners(args, torch.device(args.device))
    learner = learners[0]
    obs_dim, action_dim = learner.env.observation_space.shape[0], learner.env.action_space.shape[0]
    run = harness.RunLog(args, {"obs_dim": obs_dim, "action_dim": action_dim, "target_dims": target_dims})
    checkpoints, schedule = harness.Checkpoints(run.dir, "d3g"), make_schedule(args)
    elapsed = harness.resumed(args, run, checkpoints, learners, schedule.offset) if args.resume else 0.0
    if elapsed is None:
        return run.dir
    # how the run ends, however it comes (a signal's checkpoint, a non-finite loss, a full disk): harness.Session
    session = harness.Session(run, checkpoints, learners, __file__)
    stop = session.stop
    finished, step, loop = False, learner.loop.step, learner.loop
    with session:
        run.open(step, elapsed)
        progress = session.progress = harness.Progress(args, step, run, 100)
        while not finished and stop.signal is None:
            step += 1
            # main.py:188-199: a random action for the first --random-samples steps, then I(s, s + M(s)) + noise
            random_phase = step <= args.random_samples
            action = learner.env.action_space.sample() if random_phase else learner.agent.explore(learner.obs)
            act_and_store(learner, action, run, step, step)  # step the env, store the transition in D
            if schedule.updates(learner, step):  # main.py:211-212: one update per env step after the random phase
                update(learner, run, args, step, step)
            evaluating, finished = schedule.end_of_step(loop, step)
            if evaluating:  # main.py:224
                harness.evaluate_learner(learner, run, args, step, step, target_dims)
            progress.show(step, loop, finished)
            loop.step = step
            run.timing(step, step, last=finished)
            if not finished and (step % args.checkpoint_every == 0 or stop.signal is not None):
                harness.save_checkpoint(checkpoints, learners, run)
        if finished:
            run.save_model(learner.agent.state_dict(), "model.pt")
            harness.save_checkpoint(checkpoints, learners, run, finished=True)
    return run.dir


def parse_args(argv: list[str]) -> Args:
    """The command line, resolved (harness.parse_args: tyro's flags, one-line errors, --resume's checks)."""
    return harness.parse_args(argv, Args, resolve_args)


if __name__ == "__main__":
    harness.portable_mode(sys.argv[1:])  # --portable: the kernels pinned before numpy and torch compute
    args = parse_args(sys.argv[1:])
    validate(args)
    if args.dry_run:
        print(json.dumps(dataclasses.asdict(args), indent=2))
        sys.exit(0)
    train(args)  # a run that ends says where it wrote (harness.Session), unless --quiet
