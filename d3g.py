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
import os
import sys
import time
from dataclasses import dataclass
from typing import Iterator, Literal, NamedTuple, Optional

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
class Args:
    """D3G on any gymnasium env with Box spaces, every default the D3G code's (uber-research/D3G, D3G/main.py and
    D3G/D3G.py); the experiment and harness flags are spp_td3.py's."""

    # --- experiment
    env: str = "Ant-v4"
    """gymnasium env id (Box observation and action spaces); importing envs/ registers AntPush-v0 and the safety
    tasks"""
    env_kwargs: str = "{}"
    """keyword arguments for gym.make of the training and the evaluation env, a JSON object: e.g. '{"frame_skip": 10}'
    or, on Ant-v4, '{"use_contact_forces": true}' (recorded in config.json, kept by --resume)"""
    seed: int = 1
    """seed of torch, numpy, python, the envs and the action space"""
    total_timesteps: int = 1_000_000
    """env steps in all, the random phase included (D3G/main.py --max_timesteps 1e6)"""
    exp_name: str = "d3g"
    """name of the run, in its directory name and config"""
    run_dir: Optional[str] = None
    """where the run writes; default runs/{env}__{exp_name}__{seed}__{time}"""
    resume: Optional[str] = None
    """continue the run in this directory from its last checkpoint, bit for bit; other flags may be left out, and any
    given must match its config.json"""
    overwrite: bool = False
    """let a new run replace the run files (config, logs, checkpoint, model) of an earlier run in --run-dir"""
    checkpoint_every: int = 10_000
    """env steps between checkpoints (networks, optimisers, buffer, RNGs, env state) in run_dir/checkpoint/"""
    quiet: bool = False
    """no progress bar"""
    save_eval_trajectories: bool = False
    """store each evaluation's states s_t, proposed next states s_t + M(s_t) and s_{t+1} in run_dir/trajectories/"""
    capture_video: bool = False
    """record the first episode of each evaluation to run_dir/videos/ as MP4 (headless: MUJOCO_GL=egl)"""
    track: bool = False
    """send the run to Weights & Biases too: its TensorBoard scalars, eval rows, config and videos (CleanRL's
    --track; needs `wandb login`, or WANDB_MODE=offline); a resumed run goes on in the same wandb run"""
    wandb_project_name: str = "spp-rl"
    """the wandb project of --track"""
    wandb_entity: Optional[str] = None
    """the wandb team or user of --track (default: your wandb default entity)"""
    dry_run: bool = False
    """print the resolved config as JSON and exit"""
    torch_threads: int = 1
    """torch intra-op threads (1 gives bit-for-bit reproducible runs)"""
    portable: bool = False
    """pin the kernels ATen, MKL, oneDNN and numpy choose, so that x86-64 CPUs with AVX2 give this run's bytes
    alike, at a cost in speed (docs/runs.md, "Portable results"); by default each library chooses for this CPU"""
    device: Literal["cpu", "cuda"] = "cpu"
    """where the networks and the replay buffer live"""

    # --- D3G (the SPP-RL paper gives none: D3G/main.py's and D3G/D3G.py's defaults)
    gamma: float = 0.99
    """discount (main.py --discount 0.99)"""
    tau: float = 0.005
    """Polyak coefficient of the critic's and the model M's targets (main.py --tau 0.005)"""
    learning_rate: float = 3e-4
    """Adam learning rate of Q, M, I and f (D3G.py:114-126, lr=3e-4 each)"""
    batch_size: int = 256
    """minibatch size of every update (main.py --batch_size 256)"""
    policy_delay: int = 2
    """M and the targets move every policy_delay updates (main.py --policy_freq 2; D3G.py:204)"""
    exploration_noise: float = 0.1
    """std of the Gaussian noise on the executed action, in units of the half action range (main.py --expl_noise
    0.1, times max_action)"""
    random_samples: int = 10_000
    """random-action steps that start the run; updates begin after them (main.py --start_timesteps 1e4, also in
    mujoco_experiments/run_D3G_experiments.sh)"""
    buffer_size: int = 1_000_000
    """replay buffer capacity, a ring (utils.py ReplayBuffer max_size=1e6)"""
    eval_every: int = 5000
    """env steps between evaluations (main.py --eval_freq 5e3)"""
    eval_episodes: int = 10
    """episodes of the deterministic policy per evaluation (main.py eval_policy, eval_episodes=10)"""
    log_every: int = 1000
    """env steps between two logged updates' losses (one host sync each; D3G/main.py logs none)"""


def resolve_args(args: Args) -> Args:
    """Nothing is left to fill: every D3G default is one number (kept so the harness is spp_td3.py's)."""
    return args


def validate(args: Args) -> None:
    """Numbers out of range, and an --env-kwargs that is no JSON object, are refused before anything is built."""
    harness.parse_env_kwargs(args.env_kwargs)
    positive = [
        "total_timesteps",
        "checkpoint_every",
        "torch_threads",
        "learning_rate",
        "batch_size",
        "policy_delay",
        "buffer_size",
        "eval_every",
        "eval_episodes",
        "log_every",
    ]
    for name in positive:
        if getattr(args, name) <= 0:
            harness.fail(f"--{name.replace('_', '-')} must be positive, got {getattr(args, name)}")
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
    if args.device == "cuda" and not torch.cuda.is_available():
        harness.fail("--device cuda: no CUDA device here")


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
class Batch(NamedTuple):
    obs: torch.Tensor  # s_t
    actions: torch.Tensor  # a_t, the executed action
    rewards: torch.Tensor  # r_{t+1}
    next_obs: torch.Tensor  # s_{t+1}, the true final observation at a truncation
    terminations: torch.Tensor  # 1.0 where s_{t+1} is terminal (not where the episode was only truncated)

    def split(self, size: int) -> list[Batch]:
        return [Batch(*parts) for parts in zip(*(field.split(size) for field in self))]


class ReplayBuffer:
    """Preallocated D of (s_t, a_t, r_{t+1}, s_{t+1}, terminated) on the run's device, each state stored once.

    Row t of one tensor holds s_t, a_t, r_{t+1} and the termination flag; s_{t+1} is the s of row t + 1,
    written as soon as it is known. Where an episode ends, row t + 1 starts the next episode, so s_{t+1}
    (the last state, kept even at a truncation) goes to a small side table of final states instead.
    mode "stop": once full, collection stops; "fifo": a ring (D3G's utils.py ReplayBuffer, which d3g.py uses).
    """

    def __init__(self, capacity: int, obs_dim: int, action_dim: int, mode: str, device: torch.device):
        self.capacity, self.mode, self.device = capacity, mode, device
        self.slots = capacity + 1  # one more row than transitions: the newest s_{t+1} lives in the row after it
        widths = [obs_dim, action_dim, 1, 1]  # s_t, a_t, r_{t+1}, terminated
        self.rows = torch.zeros((self.slots, sum(widths)), dtype=torch.float32, device=device)
        ends = np.cumsum(widths).tolist()
        self.fields = [slice(end - width, end) for end, width in zip(ends, widths)]
        self.staging = torch.zeros(sum(widths), dtype=torch.float32)  # a step's row, copied to D in one go
        # numpy views of the staging row: writing them allocates nothing
        self.staged = [self.staging.numpy()[field] for field in self.fields]
        self.next_staging = torch.zeros(obs_dim, dtype=torch.float32)
        self.obs, self.actions, self.rewards, self.terminations = (self.rows[:, field] for field in self.fields)
        self.rewards, self.terminations = self.rewards.squeeze(1), self.terminations.squeeze(1)
        # final states of episodes: for each transition that ended one, its row in `finals`, else -1 (a host
        # copy keeps the bookkeeping free of device reads)
        self.final_of = torch.full((self.slots,), -1, dtype=torch.long, device=device)
        self.final_host = np.full(self.slots, -1, dtype=np.int64)
        self.finals = torch.zeros((1024, obs_dim), dtype=torch.float32, device=device)
        self.free_finals = list(range(len(self.finals) - 1, -1, -1))  # popped from the end: row 0 first
        self.ptr, self.size, self.added = 0, 0, 0  # added: transitions ever stored

    @property
    def full(self) -> bool:
        return self.mode == "stop" and self.size == self.capacity

    def add(self, obs, action, reward: float, next_obs, episode_ended: bool, terminated: bool) -> None:
        i, after = self.ptr, (self.ptr + 1) % self.slots
        if self.final_host[i] >= 0:  # a fifo ring overwrites a transition that ended an episode: free its final
            self.free_finals.append(int(self.final_host[i]))
        for view, value in zip(self.staged, (obs, action, reward, float(terminated))):
            view[:] = value
        self.rows[i].copy_(self.staging)
        self.next_staging.numpy()[:] = next_obs
        final = -1
        if episode_ended:
            if not self.free_finals:  # more episode ends stored than ever before: double the side table
                self.free_finals = list(range(2 * len(self.finals) - 1, len(self.finals) - 1, -1))
                self.finals = torch.cat([self.finals, torch.zeros_like(self.finals)])
            final = self.free_finals.pop()
            self.finals[final].copy_(self.next_staging)
        else:
            self.obs[after].copy_(self.next_staging)  # s_{t+1} is the next row's s_t
        self.final_host[i] = final
        self.final_of[i] = final
        self.ptr = after
        self.size = min(self.size + 1, self.capacity)
        self.added += 1

    def get(self, age: torch.Tensor) -> Batch:
        """The transitions `age` steps before the newest (0 = the newest), for age in [0, size)."""
        i = (self.ptr - 1 - age) % self.slots
        picked = self.rows[i]  # one gather; the fields are views of it
        obs, actions, rewards, terminations = (picked[:, field] for field in self.fields)
        final = self.final_of[i]
        next_obs = torch.where(
            (final >= 0).unsqueeze(1), self.finals[final.clamp(min=0)], self.obs[(i + 1) % self.slots]
        )
        return Batch(obs, actions, rewards.squeeze(1), next_obs, terminations.squeeze(1))

    def sample(self, n: int) -> Batch:
        """n transitions uniformly at random; one draw serves a whole update block (split it after)."""
        return self.get(torch.randint(0, self.size, (n,), device=self.device))

    def next_states(self, since: int = 0, rows: int = 16384) -> Iterator[tuple[int, torch.Tensor]]:
        """s_{t+1} of the stored transitions t >= since, oldest first, `rows` at a time, each chunk with its first t:
        the target normaliser reads what D gained, never a copy of D (1.5 GB for a 1M Humanoid buffer)."""
        for first in range(max(since, self.added - self.size), self.added, rows):
            t = torch.arange(first, min(first + rows, self.added), device=self.device)
            yield first, self.get(self.added - 1 - t).next_obs

    def rows_since(self, added: int) -> dict[str, np.ndarray]:
        """What a checkpoint adds to the one taken when `added` transitions were stored: the rows written since
        (and the row after the newest, which holds the newest s_{t+1}), their final-state slots and states."""
        first = max(added, self.added + 1 - self.slots)  # rows before it were overwritten since
        ring = np.arange(first, self.added + 1) % self.slots
        final = self.final_host[ring]
        ended = torch.from_numpy(final[final >= 0]).to(self.device)
        return {
            "first": np.array(first),
            "rows": self.rows[torch.from_numpy(ring).to(self.device)].cpu().numpy(),
            "final_of": final,
            "finals": self.finals[ended].cpu().numpy(),
        }

    def write_rows(self, chunk: dict[str, np.ndarray]) -> None:
        """Put a checkpoint chunk of rows_since() back where it was."""
        ring = (int(chunk["first"]) + np.arange(len(chunk["rows"]))) % self.slots
        index = torch.from_numpy(ring).to(self.device)
        self.rows[index] = torch.from_numpy(chunk["rows"]).to(self.device)
        self.final_host[ring] = chunk["final_of"]
        self.final_of[index] = torch.from_numpy(chunk["final_of"]).to(self.device)
        ended = chunk["final_of"][chunk["final_of"] >= 0]
        self.finals[torch.from_numpy(ended).to(self.device)] = torch.from_numpy(chunk["finals"]).to(self.device)

    def counters(self) -> dict:
        return {
            "ptr": self.ptr,
            "size": self.size,
            "added": self.added,
            "finals_rows": len(self.finals),
            "free_finals": list(self.free_finals),
        }

    def load_counters(self, state: dict) -> None:
        """Counters first, then the chunks (write_rows): the side table must have its saved size."""
        self.ptr, self.size, self.added, self.free_finals = (
            state["ptr"],
            state["size"],
            state["added"],
            state["free_finals"],
        )
        self.finals = torch.zeros((state["finals_rows"], self.finals.shape[1]), dtype=torch.float32, device=self.device)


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
    def td_target(self, b: Batch) -> torch.Tensor:
        # D3G.py:164-171: s'' = s' + M_targ(s'), then the cycle through the online I and f,
        # y = r + gamma * (1 - terminal) * min_i Q_targ,i(s', s' + f(s', I(s', s'')))
        next_cycle = self.cycle(b.next_obs, self.proposal(b.next_obs, self.model_target))
        q_next = self.qf_target(b.next_obs, next_cycle).min(0).values
        return b.rewards + self.args.gamma * (1.0 - b.terminations) * q_next

    def update_critics(self, b: Batch) -> dict[str, torch.Tensor]:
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

    def update_inverse(self, b: Batch) -> dict[str, torch.Tensor]:
        # D3G.py:184-191: I(s, s') regresses the action taken
        loss = F.mse_loss(self.inverse(b.obs, b.next_obs), b.actions)
        self.inverse_optimizer.zero_grad()
        loss.backward()
        self.inverse_optimizer.step()
        return {"losses/inverse_loss": loss.detach()}

    def update_forward_model(self, b: Batch) -> dict[str, torch.Tensor]:
        # D3G.py:193-201: f(s, a) regresses the change of state s' - s
        loss = F.mse_loss(self.forward_model(b.obs, b.actions), b.next_obs - b.obs)
        self.forward_optimizer.zero_grad()
        loss.backward()
        self.forward_optimizer.step()
        return {"losses/forward_loss": loss.detach()}

    def update_model(self, b: Batch) -> dict[str, torch.Tensor]:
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


def update_block(agent: D3G, buffer: ReplayBuffer, args: Args) -> dict[str, torch.Tensor]:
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
    env: gym.Env, buffer: ReplayBuffer, obs: np.ndarray, action: np.ndarray, step: int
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


def to_floats(stats: dict) -> dict[str, float]:
    """An update's statistics as floats with one host sync for all of them (not one per statistic).

    A statistic may be a one-element tensor of any dtype or a plain number, so a new one needs no care beyond
    being one number: a tensor of several elements is refused by name.
    """
    tensors = {}
    for name, value in stats.items():
        if torch.is_tensor(value):
            if value.numel() != 1:
                raise TypeError(f"statistic {name!r} has shape {tuple(value.shape)}: log one number (e.g. its mean)")
            tensors[name] = value.detach().reshape(()).float()
    synced = dict(zip(tensors, torch.stack(list(tensors.values())).tolist())) if tensors else {}
    return {name: synced[name] if name in synced else float(value) for name, value in stats.items()}


@dataclass
class Learner:
    """The run's agent with what it collects on and is evaluated on (the harness's unit of a checkpoint)."""

    name: str  # "d3g"
    agent: D3G
    eval_env: gym.Env
    env: Optional[harness.EpisodeRecorder] = None
    buffer: Optional[ReplayBuffer] = None
    obs: Optional[np.ndarray] = None
    loop: Loop = dataclasses.field(default_factory=Loop)
    files: str = ""  # the suffix of its eval and model files: eval.csv and model.pt

    def scalars(self, run: harness.RunLog, values: dict[str, float], step: int) -> None:
        prefix = f"{self.name}/" if self.files else ""
        run.scalars({prefix + k: v for k, v in values.items()}, step)


def evaluate_learner(
    learner: Learner, run: harness.RunLog, args: Args, shown: int, step: int, target_dims: list[int]
) -> None:
    """The evaluation of the learner (10 episodes of its deterministic policy), into its eval file and scalars."""
    try:
        result = harness.evaluate(
            learner.agent,
            learner.eval_env,
            args.eval_episodes,
            args.save_eval_trajectories,
            run.video_path(shown, learner.files) if args.capture_video else None,
        )
    except FloatingPointError as error:
        raise FloatingPointError(f"{error} at env step {step}") from None
    run.eval_row(shown, result.returns, result.success_rate, name=f"eval{learner.files}")
    learner.loop.last_eval = float(np.mean(result.returns))
    learner.scalars(run, {"charts/eval_return": learner.loop.last_eval}, shown)
    if result.success_rate is not None:
        learner.scalars(run, {"charts/eval_success_rate": result.success_rate}, shown)
    if args.capture_video:
        run.attach_video(run.video_path(shown, learner.files), shown, learner.files)
    if args.save_eval_trajectories:
        run.save_trajectory(shown, result.trajectory, target_dims, learner.files)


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
    buffer = ReplayBuffer(args.buffer_size, obs_dim, action_dim, "fifo", device)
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
        stats = to_floats(stats)
        if not all(np.isfinite(v) for v in stats.values()):
            raise FloatingPointError(f"non-finite loss at env step {step}: {stats}")
        stats["charts/SPS"] = step / (time.time() - run.start)
        learner.scalars(run, stats, shown)


def resumed(
    args: Args, run: harness.RunLog, checkpoints: harness.Checkpoints, learners: list[Learner], offset: int
) -> Optional[float]:
    """--resume: the learners as their last checkpoint left them; the run's elapsed seconds, None where it is done."""
    state = checkpoints.load(harness.buffers_of(learners), like=harness.checkpoint_state(learners, 0.0))
    if not run.goes_on(state, args, offset):
        return None
    if state is None:
        print(f"{run.dir} has no checkpoint yet: the run starts again from env step 0", file=sys.stderr)
    else:
        with checkpoints.refusing():
            harness.restore(state, learners, args.env)
    run.extend(state, args)  # only now: a refused restore leaves the run directory as it was
    return 0.0 if state is None else state["elapsed"]


class Progress:
    """The progress bar on stderr (none with --quiet): env steps, steps per second and the last evaluation."""

    def __init__(self, args: Args, total: int, step: int, run: harness.RunLog, every: int):
        self.bar, self.every, self.run = None, every, run  # every: env steps between updates of the bar
        if not args.quiet:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=step, unit="step", dynamic_ncols=True, file=sys.stderr)

    def show(self, step: int, loop: Loop, finished: bool) -> None:
        if self.bar is not None and (step % self.every == 0 or finished):
            self.bar.update(step - self.bar.n)
            sps = int(step / (time.time() - self.run.start))
            self.bar.set_postfix(SPS=sps, eval=f"{loop.last_eval:.1f}", refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def train(args: Args) -> str:
    """D3G/main.py's loop: random actions for --random-samples steps, then one D3G update per env step, an
    evaluation every --eval-every steps. When each runs is the schedule's (StepSchedule)."""
    torch.set_num_threads(args.torch_threads)
    learners, target_dims = make_learners(args, torch.device(args.device))
    learner = learners[0]
    obs_dim, action_dim = learner.env.observation_space.shape[0], learner.env.action_space.shape[0]
    run = harness.RunLog(args, {"obs_dim": obs_dim, "action_dim": action_dim, "target_dims": target_dims})
    checkpoints, schedule = harness.Checkpoints(run.dir, "d3g"), make_schedule(args)
    elapsed = resumed(args, run, checkpoints, learners, schedule.offset) if args.resume else 0.0
    if elapsed is None:
        return run.dir
    progress, stop, stopped = (
        None,
        harness.StopRequests(),
        None,
    )  # stopped: (message, exit code) of a run that cannot go on
    finished, step, loop = False, learner.loop.step, learner.loop
    try:
        run.open(step, elapsed)
        progress = Progress(args, args.total_timesteps, step, run, 100)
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
                evaluate_learner(learner, run, args, step, step, target_dims)
            progress.show(step, loop, finished)
            loop.step = step
            run.timing(step, step, last=finished)
            if not finished and (step % args.checkpoint_every == 0 or stop.signal is not None):
                harness.save_checkpoint(checkpoints, learners, run)
        if finished:
            run.save_model(learner.agent.state_dict(), "model.pt")
            harness.save_checkpoint(checkpoints, learners, run, finished=True)
    except FloatingPointError as error:
        stopped = (f"{error}; stopped", 1)
    except KeyboardInterrupt:
        stopped = (f"interrupted; the last checkpoint is at env step {checkpoints.step}", 130)
    except OSError as error:  # a full or read-only disk: what was written before stays
        stopped = (
            f"cannot write to {error.filename or run.dir}: {error.strerror}; the last checkpoint is at env "
            f"step {checkpoints.step}",
            1,
        )
    finally:
        stop.restore()
        if progress is not None:
            progress.close()
        learner.eval_env.close()
        learner.env.close()
        run.close()
    if stopped:
        harness.fail(f"{stopped[0]}; what the run wrote so far is in {run.dir}", code=stopped[1])
    if stop.signal is not None:
        print(
            f"stopped by {stop.signal.name} at env step {step} with a checkpoint; continue with: "
            f"python {os.path.basename(__file__)} --resume {run.dir}",
            file=sys.stderr,
        )
        sys.exit(128 + stop.signal.value)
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
    run_dir = train(args)
    if not args.quiet:
        print(f"run written to {run_dir}")
