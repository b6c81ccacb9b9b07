"""SPP-DDPG: State Planning Policy DDPG (Algorithm 1 of the SPP-RL paper), in one file.

The actor does not output an action: it plans the next state z = pi(s), in a
normalised target space u in [-1, 1]. A learned inverse-dynamics control model
CM(s, z) turns the plan into the action, and a Lagrange multiplier lambda keeps
the plans reachable, E||s' - z||^2 <= d (eq. 1b). `--vanilla` runs plain DDPG with
the same schedule, buffer, evaluation and logs, so the two compare run for run.

    python spp_ddpg.py --env Ant-v4             # SPP-DDPG, Table 2
    python spp_ddpg.py --env Ant-v4 --vanilla   # DDPG, Table 2 with exploration noise 0.1
"""

from __future__ import annotations

import csv
import dataclasses
import difflib
import json
import os
import platform
import random
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Literal, NamedTuple, NoReturn, Optional

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro

try:
    import envs  # noqa: F401  registers AntPush-v0 and the safety-gym level-0 tasks
except ModuleNotFoundError as error:
    if error.name != "envs":
        raise


# ----------------------------------------------------------------------------- arguments
@dataclass
class Args:
    """SPP-DDPG (Algorithm 1) and, with --vanilla, plain DDPG on the same schedule.

    Fields marked "preset" are filled from the paper's table unless given on the
    command line. The paper tuned SPP-DDPG on MuJoCo only: Table 2 is its one table,
    and every env gets it.
    """

    # --- experiment
    env: str = "Ant-v4"
    """gymnasium env id (Box observation and action spaces); importing envs/ registers AntPush-v0 and the safety tasks"""
    seed: int = 1
    """seed of torch, numpy, python, the envs and the action space"""
    total_timesteps: int = 1_000_000
    """env steps in all, the random phase included (the paper: 1M to 3M)"""
    vanilla: bool = False
    """run plain DDPG instead of SPP-DDPG (Table 2: "DDPG used the same hyperparameters, except exploration noise")"""
    preset: Literal["auto", "mujoco"] = "auto"
    """hyperparameter table: Table 2 (MuJoCo), the only one the paper gives for SPP-DDPG"""
    exp_name: Optional[str] = None
    """name in the run directory; default spp_ddpg, or ddpg with --vanilla"""
    run_dir: Optional[str] = None
    """where the run writes; default runs/{env}__{exp_name}__{seed}__{unix time}"""
    quiet: bool = False
    """no progress bar"""
    torch_threads: int = 1
    """torch intra-op threads (1 gives bit-for-bit reproducible runs)"""
    device: Literal["cpu", "cuda"] = "cpu"
    """where the networks and the replay buffer live"""

    # --- common DDPG hyperparameters (Table 2)
    gamma: float = 0.99
    """discount gamma (Table 2: 0.99)"""
    tau: float = 0.005
    """Polyak coefficient tau of the target networks (Table 2: 0.005)"""
    learning_rate: Optional[float] = None
    """actor and critic learning rate l_theta = l_phi, Adam. preset: Table 2 5e-4"""
    lambda_learning_rate: float = 1e-4
    """learning rate l_lambda of the Lagrange multiplier's parameter p (Table 2: 1e-4)"""
    eval_every: int = 5000
    """env steps between evaluations, and the normaliser's epoch (Table 2 "episode length 5000", the Spinning Up epoch)"""
    eval_episodes: int = 10
    """episodes per evaluation, deterministic actor (Table 2 "test episodes": 10)"""
    batch_size: int = 100
    """minibatch size of actor and critic updates (Table 2: 100)"""
    update_every: int = 50
    """env steps between update blocks (Table 2 "update freq.": 50)"""
    gradient_steps: int = 50
    """gradient steps per update block (Table 2 "grad. steps": 50)"""
    exploration_noise: Optional[float] = None
    """std of the Gaussian exploration noise, in normalised target space u (vanilla: in [-1, 1] action units). preset: Table 2 0.05, vanilla DDPG 0.1"""
    buffer_size: Optional[int] = None
    """replay buffer capacity. preset: Table 2 "same as number of env. interacts" (= total-timesteps)"""
    buffer_mode: Optional[Literal["stop", "fifo"]] = None
    """when full: stop collecting and only train (Alg. 1, "if buffer D is not full") or overwrite the oldest. preset: Table 2 stop"""

    # --- SPP: state consistency (eq. 1b) and the Lagrangian (eq. 6)
    consistency_threshold: float = 0.2
    """d of the constraint E||s' - z||^2 <= d (eq. 1b), in normalised target space (Table 2: 0.2)"""
    lambda_init: float = 0.01
    """initial lambda = softplus(p) (the authors' code: 0.01)"""
    exploration_clip: Optional[float] = None
    """clip of the noisy plan u; None: no clip, as Alg. 1 has it (z_t = pi(s_t) + eps); the authors' code: 1.1"""
    normalize_every: Optional[int] = None
    """env steps between recomputations of the target normaliser's bounds; default eval-every (one epoch)"""

    # --- SPP: control model CM (the "CM hyper-parameters" of Table 2)
    random_samples: Optional[int] = None
    """random-action steps that start the run (CM "init. rand. samples"; vanilla: learning starts). preset: Table 2 20000"""
    cm_learning_rate: float = 5e-3
    """CM learning rate, Adam (Table 2: 0.005)"""
    cm_batch_size: int = 128
    """CM minibatch size (Table 2: 128)"""
    cm_update_every: int = 500
    """env steps between CM updates (Table 2 "update frequency": 500 steps)"""
    cm_update_epochs: int = 1
    """repeats of the CM update's batches (Table 2 "update epochs": 1)"""
    cm_update_batches: int = 100
    """minibatches per CM update, drawn from the whole buffer (Table 2 "update batches": 100)"""
    cm_pretrain_epochs: int = 5
    """epochs over the random-phase samples before the actor starts (the authors' code: 5)"""


# Table 2; None means "same as total-timesteps". Vanilla DDPG explores with 0.1 (Table 2's caption).
PRESETS = {
    "mujoco": dict(learning_rate=5e-4, exploration_noise=0.05, random_samples=20_000, buffer_size=None, buffer_mode="stop"),
}
VANILLA_EXPLORATION_NOISE = 0.1


def fail(message: str, code: int = 2) -> NoReturn:
    """Bad input ends the run with one line on stderr, never a traceback."""
    print(f"error: {message}", file=sys.stderr)
    sys.exit(code)


def preset_for(env_id: str) -> str:
    return "mujoco"


def resolve_args(args: Args) -> Args:
    """Fill the fields left unset from the preset's table; flags given on the command line win."""
    preset = preset_for(args.env) if args.preset == "auto" else args.preset
    table = {**PRESETS[preset], **({"exploration_noise": VANILLA_EXPLORATION_NOISE} if args.vanilla else {})}
    values = {k: v for k, v in table.items() if getattr(args, k) is None}
    args = dataclasses.replace(args, preset=preset, **values)
    if args.buffer_size is None:
        args = dataclasses.replace(args, buffer_size=args.total_timesteps)
    if args.normalize_every is None:
        args = dataclasses.replace(args, normalize_every=args.eval_every)
    if args.exp_name is None:
        args = dataclasses.replace(args, exp_name="ddpg" if args.vanilla else "spp_ddpg")
    return args


def validate(args: Args) -> None:
    """Numbers out of range are refused before anything is built."""
    positive = ["total_timesteps", "eval_every", "eval_episodes", "batch_size", "update_every", "gradient_steps",
                "buffer_size", "cm_batch_size", "cm_update_every", "cm_update_batches",
                "normalize_every", "torch_threads", "random_samples"]
    for name in positive:
        if getattr(args, name) <= 0:
            fail(f"--{name.replace('_', '-')} must be positive, got {getattr(args, name)}")
    for name in ["learning_rate", "lambda_learning_rate", "cm_learning_rate", "tau", "consistency_threshold", "lambda_init"]:
        if not getattr(args, name) > 0:
            fail(f"--{name.replace('_', '-')} must be > 0, got {getattr(args, name)}")
    for name in ["exploration_noise", "cm_update_epochs", "cm_pretrain_epochs"]:
        if not getattr(args, name) >= 0:
            fail(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")
    if not 0 <= args.gamma <= 1 or not args.tau <= 1:
        fail(f"--gamma and --tau must lie in [0, 1], got {args.gamma} and {args.tau}")
    if args.exploration_clip is not None and not args.exploration_clip >= 1:
        fail(f"--exploration-clip must be >= 1 (1 is the edge of the target range), got {args.exploration_clip}")
    if args.random_samples >= args.total_timesteps:
        fail(f"--random-samples ({args.random_samples}) must be below --total-timesteps ({args.total_timesteps}): the run would never train")
    if args.buffer_size < args.random_samples:
        fail(f"--buffer-size ({args.buffer_size}) is smaller than the random phase --random-samples ({args.random_samples})")
    if args.batch_size > args.random_samples or args.cm_batch_size > args.random_samples:
        fail(f"--batch-size ({args.batch_size}) and --cm-batch-size ({args.cm_batch_size}) cannot exceed the "
             f"{args.random_samples} transitions stored when training starts (--random-samples)")
    if args.device == "cuda" and not torch.cuda.is_available():
        fail("--device cuda asked for, but torch sees no CUDA device")


# ----------------------------------------------------------------------------- environment
def make_env(env_id: str) -> gym.Env:
    """gym.make with a one-line error for unknown ids and for spaces SPP cannot plan in."""
    try:
        env = gym.make(env_id)
    except (gym.error.Error, ImportError) as error:  # ImportError: an id "module:Env-v0" whose module is missing
        close = difflib.get_close_matches(env_id, list(gym.registry.keys()), n=3, cutoff=0.6)
        hint = f"; close ids: {', '.join(close)}" if close else ""
        fail(f"cannot make env {env_id!r}: {str(error).splitlines()[0]}{hint}")
    obs_space, act_space = env.observation_space, env.action_space
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        fail(f"env {env_id!r} has observation space {obs_space}; SPP needs a flat Box")
    if not isinstance(act_space, gym.spaces.Box) or len(act_space.shape) != 1:
        fail(f"env {env_id!r} has action space {act_space}; DDPG needs a flat Box")
    if not (np.isfinite(act_space.low).all() and np.isfinite(act_space.high).all()):
        fail(f"env {env_id!r} has unbounded actions {act_space}; the actor needs finite bounds")
    return env


def planning_target_dims(env: gym.Env) -> list[int]:
    """Observation dims the planner targets: the env's `spp_target_dims` if it declares them, else all."""
    obs_dim = env.observation_space.shape[0]
    dims = getattr(env.unwrapped, "spp_target_dims", None)
    if dims is None:
        return list(range(obs_dim))
    dims = [int(i) for i in dims]
    if not dims or len(set(dims)) != len(dims) or not all(0 <= i < obs_dim for i in dims):
        fail(f"env declares spp_target_dims {dims}, not distinct indices into its {obs_dim} observation dims")
    return dims


# ----------------------------------------------------------------------------- networks (App. D)
def mlp(in_dim: int, out_dim: int, hidden: tuple[int, ...], activation: type[nn.Module]) -> nn.Sequential:
    layers, width = [], in_dim
    for h in hidden:
        layers += [nn.Linear(width, h), activation()]
        width = h
    return nn.Sequential(*layers, nn.Linear(width, out_dim))


class Actor(nn.Module):
    """pi_theta: S -> 256 ReLU -> 256 ReLU -> K tanh. SPP: u in [-1, 1]^K plans the K target dims; vanilla: K = dim(A)."""

    def __init__(self, obs_dim: int, out_dim: int):
        super().__init__()
        self.net = mlp(obs_dim, out_dim, (256, 256), nn.ReLU)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(obs))


class QNetwork(nn.Module):
    """Q_phi(s, a): (S + A) -> 256 ReLU -> 256 ReLU -> 1, on the executed env action (eq. 3)."""

    def __init__(self, obs_dim: int, action_dim: int):
        super().__init__()
        self.net = mlp(obs_dim + action_dim, 1, (256, 256), nn.ReLU)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, action], -1)).squeeze(-1)


class ControlModel(nn.Module):
    """CM_psi(s, z) = a (Def. 2): (S + K) -> 100 tanh -> 50 tanh -> A tanh, the tanh mapped onto the action bounds.

    The input is s and the K planned dims of z: 2S (App. D) where the whole observation is planned, less where
    an env leaves dims out of the plan (SPEC.md: the safety tasks and AntPush).
    """

    def __init__(self, obs_dim: int, target_dim: int, action_low: np.ndarray, action_high: np.ndarray):
        super().__init__()
        self.net = mlp(obs_dim + target_dim, len(action_low), (100, 50), nn.Tanh)
        self.register_buffer("action_scale", torch.tensor((action_high - action_low) / 2, dtype=torch.float32))
        self.register_buffer("action_bias", torch.tensor((action_high + action_low) / 2, dtype=torch.float32))

    def forward(self, obs: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return self.action_bias + self.action_scale * torch.tanh(self.net(torch.cat([obs, target], -1)))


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
    Alg. 1 also stores the plan z_t, but no update reads it (the critic takes the executed a_t, eq. 3; the
    CM and eq. 1b take s_{t+1}), so it is left out.
    mode "stop": once full, collection stops (Alg. 1, "if buffer D is not full"); "fifo": a ring (Table 5).
    """

    def __init__(self, capacity: int, obs_dim: int, action_dim: int, mode: str, device: torch.device):
        self.capacity, self.mode, self.device = capacity, mode, device
        self.slots = capacity + 1  # one more row than transitions: the newest s_{t+1} lives in the row after it
        widths = [obs_dim, action_dim, 1, 1]  # s_t, a_t, r_{t+1}, terminated
        self.rows = torch.zeros((self.slots, sum(widths)), dtype=torch.float32, device=device)
        ends = np.cumsum(widths).tolist()
        self.fields = [slice(end - width, end) for end, width in zip(ends, widths)]
        self.staging = torch.zeros(sum(widths), dtype=torch.float32)  # a step's row, copied to D in one go
        self.staged = [self.staging.numpy()[field] for field in self.fields]  # numpy views: writing them allocates nothing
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
        next_obs = torch.where((final >= 0).unsqueeze(1), self.finals[final.clamp(min=0)], self.obs[(i + 1) % self.slots])
        return Batch(obs, actions, rewards.squeeze(1), next_obs, terminations.squeeze(1))

    def sample(self, n: int) -> Batch:
        """n transitions uniformly at random; one draw serves a whole update block (split it after)."""
        return self.get(torch.randint(0, self.size, (n,), device=self.device))

    def next_states(self) -> torch.Tensor:
        """s_{t+1} of every stored transition (size x S, in no particular order), for the target normaliser."""
        i = (self.ptr - 1 - torch.arange(self.size, device=self.device)) % self.slots
        final = self.final_of[i]
        return torch.cat([self.obs[(i[final < 0] + 1) % self.slots], self.finals[final[final >= 0]]])


# ----------------------------------------------------------------------------- target normalisation (Sec. 4)
class TargetNormalizer:
    """The map between the actor's u in [-1, 1]^K and raw target states z: z = mid + u * half.

    mid = (hi + lo) / 2, half = (hi - lo) / 2, with lo, hi the 1st and 99th percentiles of the
    buffer's states per target dim. The bounds only widen. Dims with hi == lo are masked out of
    the consistency distance (a constant dim, such as a goal, has nothing to plan).
    """

    def __init__(self, dim: int, device: torch.device):
        self.lo = torch.full((dim,), float("inf"), device=device)
        self.hi = torch.full((dim,), float("-inf"), device=device)
        self.update_map()

    def update_map(self) -> None:
        bounded = torch.isfinite(self.lo) & torch.isfinite(self.hi)
        self.mid = torch.where(bounded, (self.hi + self.lo) / 2, 0.0)
        self.half = torch.where(bounded, (self.hi - self.lo) / 2, 0.0)
        self.mask = (self.half > 0).float()
        self.safe_half = torch.where(self.half > 0, self.half, 1.0)
        self.active_dims = self.mask.sum().clamp(min=1.0)

    def update(self, states: torch.Tensor) -> None:
        """Widen the bounds to the 1st and 99th percentiles of `states` (n x K)."""
        n = states.shape[0]
        k_lo, k_hi = 1 + round(0.01 * (n - 1)), 1 + round(0.99 * (n - 1))
        lo, hi = [], []
        for d in range(states.shape[1]):  # a contiguous column at a time: fastest for kthvalue, and no full copy
            column = states[:, d].contiguous()
            lo.append(column.kthvalue(k_lo).values)
            hi.append(column.kthvalue(k_hi).values)
        self.lo = torch.minimum(self.lo, torch.stack(lo))
        self.hi = torch.maximum(self.hi, torch.stack(hi))
        self.update_map()

    def to_state(self, u: torch.Tensor) -> torch.Tensor:
        return self.mid + u * self.half

    def to_unit(self, z: torch.Tensor) -> torch.Tensor:
        return (z - self.mid) / self.safe_half * self.mask

    def consistency_distance(self, u: torch.Tensor, next_targets: torch.Tensor) -> torch.Tensor:
        """E ||s_{t+1} - z_t||^2 of eq. (1b), as a mean square over the unmasked dims of the normalised space."""
        return (((u - self.to_unit(next_targets)) ** 2 * self.mask).sum(-1) / self.active_dims).mean()


# ----------------------------------------------------------------------------- the agent and its updates
class SPPDDPG:
    """Actor pi_theta, critic Q_phi, CM_psi, the actor's and critic's targets and optimisers, and lambda = softplus(p).

    The actor's u becomes an env action through `to_action`: SPP plans z = mid + u * half and asks the CM;
    vanilla DDPG scales u onto the action bounds. Everything else is shared, so the two modes compare like for like.
    """

    def __init__(self, args: Args, obs_dim: int, action_space: gym.spaces.Box, target_dims: list[int],
                 device: torch.device):
        self.args, self.vanilla, self.device = args, args.vanilla, device
        low, high = action_space.low.astype(np.float64), action_space.high.astype(np.float64)
        action_dim = len(low)
        self.action_scale = torch.tensor((high - low) / 2, dtype=torch.float32, device=device)
        self.action_bias = torch.tensor((high + low) / 2, dtype=torch.float32, device=device)
        self.target_index = torch.tensor(target_dims, dtype=torch.long, device=device)
        plan_dim = action_dim if self.vanilla else len(target_dims)

        def adam(params, lr):
            return torch.optim.Adam(params, lr=lr, fused=True)

        self.actor, self.actor_target = Actor(obs_dim, plan_dim).to(device), Actor(obs_dim, plan_dim).to(device)
        self.qf, self.qf_target = QNetwork(obs_dim, action_dim).to(device), QNetwork(obs_dim, action_dim).to(device)
        for target, online in [(self.actor_target, self.actor), (self.qf_target, self.qf)]:
            target.load_state_dict(online.state_dict())
        self.online_params = [*self.actor.parameters(), *self.qf.parameters()]
        self.target_params = [*self.actor_target.parameters(), *self.qf_target.parameters()]
        self.q_optimizer = adam(self.qf.parameters(), args.learning_rate)
        self.actor_params = list(self.actor.parameters())
        actor_groups = [{"params": self.actor_params, "lr": args.learning_rate}]

        self.cm = self.normalizer = self.lambda_param = None
        if not self.vanilla:
            self.cm = ControlModel(obs_dim, len(target_dims), low, high).to(device)
            self.cm_optimizer = adam(self.cm.parameters(), args.cm_learning_rate)
            self.normalizer = TargetNormalizer(len(target_dims), device)
            # lambda = softplus(p) keeps lambda >= 0 (Sec. 4); p starts where lambda = lambda_init.
            p0 = float(np.log(np.expm1(args.lambda_init)))
            self.lambda_param = torch.tensor(p0, device=device, requires_grad=True)
            actor_groups.append({"params": [self.lambda_param], "lr": args.lambda_learning_rate})
        # theta and p step in one Adam call, one group per learning rate: see update_actor_and_lambda
        self.actor_optimizer = adam(actor_groups, args.learning_rate)
        self.actor_and_lambda_params = [p for group in actor_groups for p in group["params"]]
        self.zero = torch.zeros((), device=device)
        self.obs_buffer = torch.zeros(obs_dim, device=device)
        self.noise_buffer = torch.zeros(plan_dim, device=device)

    @property
    def lam(self) -> torch.Tensor:
        return self.zero if self.vanilla else F.softplus(self.lambda_param)

    def to_action(self, obs: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """SPP: a = CM(s, z) with z = mid + u * half (Alg. 1 "a_t = CM(s_t, z_t)"); vanilla: u on the action bounds."""
        if self.vanilla:
            return self.action_bias + self.action_scale * u
        return self.cm(obs, self.normalizer.to_state(u))

    @torch.inference_mode()
    def explore(self, obs: np.ndarray) -> np.ndarray:
        """Alg. 1: z_t = pi(s_t) + eps, eps ~ N(0, sigma) in u-space (clipped at --exploration-clip); a_t = CM(s_t, z_t)."""
        s = self.obs_buffer.copy_(torch.from_numpy(obs))
        clip = 1.0 if self.vanilla else self.args.exploration_clip or float("inf")
        u = (self.actor(s) + self.noise_buffer.normal_(0.0, self.args.exploration_noise)).clamp_(-clip, clip)
        return self.to_action(s, u).cpu().numpy()

    @torch.inference_mode()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic policy of evaluation: a = CM(s, z(pi(s))), no noise."""
        s = self.obs_buffer.copy_(torch.from_numpy(obs))
        return self.to_action(s, self.actor(s)).cpu().numpy()

    @torch.no_grad()
    def td_target(self, b: Batch) -> torch.Tensor:
        # Alg. 1: a~_{t+1} = CM(s_{t+1}, pi(s_{t+1})), with the target actor as DDPG has it (theta_target is kept for this)
        a_next = self.to_action(b.next_obs, self.actor_target(b.next_obs))
        # Alg. 1: y = r_{t+1} + gamma * Q_phi_target(s_{t+1}, a~_{t+1}); a terminal s_{t+1} has no future, a truncated one has
        return b.rewards + self.args.gamma * (1.0 - b.terminations) * self.qf_target(b.next_obs, a_next)

    def update_critics(self, b: Batch) -> dict[str, torch.Tensor]:
        y = self.td_target(b)
        # Alg. 1: phi = phi - l_phi / |B| * grad sum (y - Q_phi(s_t, a_t))^2, on the executed actions (eq. 3)
        q = self.qf(b.obs, b.actions)
        qf_loss = F.mse_loss(q, y)
        self.q_optimizer.zero_grad()
        qf_loss.backward()
        self.q_optimizer.step()
        return {"losses/qf_loss": qf_loss.detach(), "losses/qf_values": q.detach().mean()}

    def update_actor_and_lambda(self, b: Batch) -> dict[str, torch.Tensor]:
        args = self.args
        u = self.actor(b.obs)
        q = self.qf(b.obs, self.to_action(b.obs, u))
        if self.vanilla:
            actor_loss, dist, lambda_loss = -q.mean(), self.zero, self.zero
        else:
            # eq. (1b): the consistency distance of the plan to the state actually reached
            dist = self.normalizer.consistency_distance(u, b.next_obs.index_select(1, self.target_index))
            # Alg. 1: theta += l_theta * grad[(1/|B|) sum Q(s_t, CM(s_t, pi(s_t))) - lambda (dist - d)]  (eq. 6)
            actor_loss = -q.mean() + self.lam.detach() * (dist - args.consistency_threshold)
            # Alg. 1: lambda += l_lambda * (dist - d): dual ascent, lambda grows while the constraint (1b) is violated
            lambda_loss = -self.lam * (dist.detach() - args.consistency_threshold)
        self.actor_optimizer.zero_grad()
        # One backward and one Adam call move theta and p, each on its own loss: the actor's loss sees lambda
        # detached, lambda's loss sees dist detached. The gradient flows through Q and the CM, whose
        # parameters stay frozen here (they are not among the inputs).
        (actor_loss + lambda_loss).backward(inputs=self.actor_and_lambda_params)
        self.actor_optimizer.step()
        return {"losses/actor_loss": actor_loss.detach(), "spp/consistency_distance": dist.detach()}

    @torch.no_grad()
    def update_targets(self) -> None:
        # Alg. 1: phi_target = (1 - tau) phi_target + tau phi;  theta_target = (1 - tau) theta_target + tau theta
        torch._foreach_lerp_(self.target_params, self.online_params, self.args.tau)

    def update_cm(self, b: Batch) -> torch.Tensor:
        """Alg. 1: "SGD train CM using the batches and MSE loss": CM(s_t, s_{t+1}) should give a_t."""
        loss = F.mse_loss(self.cm(b.obs, b.next_obs.index_select(1, self.target_index)), b.actions)
        self.cm_optimizer.zero_grad()
        loss.backward()
        self.cm_optimizer.step()
        return loss.detach()

    def state_dict(self) -> dict:
        model = {name: getattr(self, name).state_dict() for name in
                 ["actor", "actor_target", "qf", "qf_target"]}
        model["target_dims"] = self.target_index.tolist()
        if not self.vanilla:
            model["cm"] = self.cm.state_dict()
            model["normalizer"] = {"lo": self.normalizer.lo.cpu(), "hi": self.normalizer.hi.cpu()}
            model["lambda_param"] = self.lambda_param.detach().cpu()
        return model


def update_block(agent: SPPDDPG, buffer: ReplayBuffer, args: Args) -> dict[str, torch.Tensor]:
    """Alg. 1, "for update steps do": gradient_steps steps of the critic, the actor, lambda and the targets."""
    stats = {}
    for batch in buffer.sample(args.gradient_steps * args.batch_size).split(args.batch_size):
        stats.update(agent.update_critics(batch))
        stats.update(agent.update_actor_and_lambda(batch))
        agent.update_targets()
    stats["spp/lambda"] = agent.lam.detach()
    return stats


def train_cm(agent: SPPDDPG, buffer: ReplayBuffer, args: Args) -> torch.Tensor:
    """Alg. 1, "if it's time to update CM": cm_update_batches random batches from the whole buffer, cm_update_epochs times."""
    loss = agent.zero
    for _ in range(args.cm_update_epochs):
        for batch in buffer.sample(args.cm_update_batches * args.cm_batch_size).split(args.cm_batch_size):
            loss = agent.update_cm(batch)
    return loss


def pretrain_cm(agent: SPPDDPG, buffer: ReplayBuffer, args: Args) -> torch.Tensor:
    """CM pre-training: cm_pretrain_epochs shuffled passes over the random-phase samples."""
    loss = agent.zero
    for _ in range(args.cm_pretrain_epochs):
        for age in torch.randperm(buffer.size, device=buffer.device).split(args.cm_batch_size):
            loss = agent.update_cm(buffer.get(age))
    return loss


# ----------------------------------------------------------------------------- evaluation
def evaluate(agent: SPPDDPG, env: gym.Env, episodes: int) -> tuple[list[float], Optional[float]]:
    """Deterministic actor on its own env; success rate where the env reports info["success"]."""
    returns, successes = [], []
    for _ in range(episodes):
        obs, _ = env.reset()
        done, total, info = False, 0.0, {}
        while not done:
            obs, reward, terminated, truncated, info = env.step(agent.act(obs))
            total += float(reward)
            done = terminated or truncated
        if not np.isfinite(total):
            raise FloatingPointError("non-finite return in evaluation")
        returns.append(total)
        if "success" in info:
            successes.append(float(info["success"]))
    return returns, (float(np.mean(successes)) if successes else None)


# ----------------------------------------------------------------------------- run directory and logs
def versions() -> dict:
    import mujoco

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=os.path.dirname(os.path.abspath(__file__)),
                                capture_output=True, text=True, timeout=5).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {"python": platform.python_version(), "torch": torch.__version__, "gymnasium": gym.__version__,
            "mujoco": mujoco.__version__, "numpy": np.__version__, "git_commit": commit}


class RunLog:
    """runs/<name>/: config.json, TensorBoard scalars, eval.csv (flushed per evaluation) and model.pt."""

    EVAL_HEADER = ["env_step", "return_mean", "return_std", "success_rate", "wall_seconds"]

    def __init__(self, args: Args, extra: dict):
        from torch.utils.tensorboard import SummaryWriter

        env_name = args.env.replace("/", "_").replace(":", "_")
        self.dir = args.run_dir or os.path.join("runs", f"{env_name}__{args.exp_name}__{args.seed}__{int(time.time())}")
        if os.path.isdir(self.dir) and os.listdir(self.dir):
            fail(f"run directory {self.dir} already holds files; choose another --run-dir")
        try:
            os.makedirs(self.dir, exist_ok=True)
            with open(os.path.join(self.dir, "config.json"), "w") as f:
                json.dump({"args": dataclasses.asdict(args), **extra, "versions": versions()}, f, indent=2)
            self.eval_file = open(os.path.join(self.dir, "eval.csv"), "w", newline="")
        except OSError as error:
            fail(f"cannot write the run directory {self.dir}: {error.strerror}")
        self.eval_csv = csv.writer(self.eval_file)
        self.eval_csv.writerow(self.EVAL_HEADER)
        self.eval_file.flush()
        self.writer = SummaryWriter(self.dir)
        table = "\n".join(f"|{k}|{v}|" for k, v in dataclasses.asdict(args).items())
        self.writer.add_text("hyperparameters", f"|param|value|\n|-|-|\n{table}")
        self.start = time.time()

    def scalars(self, values: dict[str, float], step: int) -> None:
        for name, value in values.items():
            self.writer.add_scalar(name, value, step)

    def eval_row(self, step: int, returns: list[float], success_rate: Optional[float]) -> None:
        row = [step, float(np.mean(returns)), float(np.std(returns)), "" if success_rate is None else success_rate,
               round(time.time() - self.start, 3)]
        self.eval_csv.writerow(row)
        self.eval_file.flush()

    def save_model(self, model: dict) -> None:
        torch.save(model, os.path.join(self.dir, "model.pt"))

    def close(self) -> None:
        self.writer.close()
        self.eval_file.close()


# ----------------------------------------------------------------------------- main loop (Alg. 1)
def env_step(env: gym.Env, buffer: ReplayBuffer, obs: np.ndarray, action: np.ndarray,
             step: int) -> tuple[np.ndarray, float, bool]:
    """Act once and store (s_t, a_t, r_{t+1}, s_{t+1}) in D (Alg. 1).

    gymnasium 1.x: the stored s_{t+1} is the real last state even when the episode was truncated, and
    only termination (not truncation) marks it terminal, so the critic still bootstraps at a time limit.
    """
    next_obs, reward, terminated, truncated, _ = env.step(action)
    if not (np.isfinite(next_obs).all() and np.isfinite(reward)):
        raise FloatingPointError(f"non-finite observation or reward from the env at env step {step}")
    buffer.add(obs, action, float(reward), next_obs, terminated or truncated, terminated)
    if terminated or truncated:
        next_obs, _ = env.reset()
    return next_obs, float(reward), terminated or truncated


def seed_everything(seed: int, env: gym.Env, eval_env: gym.Env) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    env.action_space.seed(seed)
    eval_env.action_space.seed(seed + 1)
    eval_env.reset(seed=seed + 1)  # later evaluation resets continue from this seed's stream


def train(args: Args) -> str:
    torch.set_num_threads(args.torch_threads)
    device = torch.device(args.device)
    env, eval_env = make_env(args.env), make_env(args.env)
    target_dims = planning_target_dims(env)
    obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
    seed_everything(args.seed, env, eval_env)
    run = RunLog(args, {"obs_dim": obs_dim, "action_dim": action_dim, "target_dims": target_dims})
    agent = SPPDDPG(args, obs_dim, env.action_space, target_dims, device)
    buffer = ReplayBuffer(args.buffer_size, obs_dim, action_dim, args.buffer_mode, device)
    progress = None
    if not args.quiet:
        from tqdm import tqdm

        progress = tqdm(total=args.total_timesteps, unit="step", dynamic_ncols=True, file=sys.stderr)

    obs, _ = env.reset(seed=args.seed)
    episode_return, episode_length, last_eval = 0.0, 0, float("nan")
    normalized_at = 0  # buffer.added when the bounds were last computed: a stopped buffer needs no recompute
    stopped = None  # (message, exit code) of a run that cannot go on
    try:
        for step in range(1, args.total_timesteps + 1):
            random_phase = step <= args.random_samples
            if random_phase or not buffer.full:
                # Alg. 1, first loop: "Sample random action a ~ U" (z_t = s_{t+1}); then a_t = CM(s_t, z_t)
                action = env.action_space.sample() if random_phase else agent.explore(obs)
                obs, reward, done = env_step(env, buffer, obs, action, step)
                episode_return += reward
                episode_length += 1
                if done:
                    run.scalars({"charts/episodic_return": episode_return, "charts/episodic_length": episode_length}, step)
                    episode_return, episode_length = 0.0, 0

            if step == args.random_samples and not args.vanilla:
                # "until random exploration is done": pre-train the CM, then the normaliser's first bounds
                cm_loss = pretrain_cm(agent, buffer, args)
                agent.normalizer.update(buffer.next_states().index_select(1, agent.target_index))
                normalized_at = buffer.added
                run.scalars({"losses/cm_loss": cm_loss.item()}, step)
            if step > args.random_samples:  # Alg. 1, second loop: "repeat ... until convergence"
                if not args.vanilla and step % args.cm_update_every == 0:
                    run.scalars({"losses/cm_loss": train_cm(agent, buffer, args).item()}, step)
                if step % args.update_every == 0:
                    stats = update_block(agent, buffer, args)
                    stats = dict(zip(stats, torch.stack(list(stats.values())).tolist()))  # one host sync per block
                    if not all(np.isfinite(v) for v in stats.values()):
                        raise FloatingPointError(f"non-finite loss at env step {step}: {stats}")
                    if args.vanilla:
                        stats = {k: v for k, v in stats.items() if not k.startswith("spp/")}
                    stats["charts/SPS"] = step / (time.time() - run.start)
                    run.scalars(stats, step)
                if not args.vanilla and step % args.normalize_every == 0 and buffer.added != normalized_at:
                    # Sec. 4: recompute the target bounds from the buffer once per epoch; they only widen
                    agent.normalizer.update(buffer.next_states().index_select(1, agent.target_index))
                    normalized_at = buffer.added
            if step >= args.random_samples and (step % args.eval_every == 0 or step == args.total_timesteps):
                try:
                    returns, success_rate = evaluate(agent, eval_env, args.eval_episodes)
                except FloatingPointError as error:
                    raise FloatingPointError(f"{error} at env step {step}") from None
                run.eval_row(step, returns, success_rate)
                last_eval = float(np.mean(returns))
                run.scalars({"charts/eval_return": last_eval}, step)
                if success_rate is not None:
                    run.scalars({"charts/eval_success_rate": success_rate}, step)
            if progress is not None and (step % args.update_every == 0 or step == args.total_timesteps):
                progress.update(step - progress.n)
                progress.set_postfix(SPS=int(step / (time.time() - run.start)), eval=f"{last_eval:.1f}", refresh=False)
        run.save_model(agent.state_dict())
    except FloatingPointError as error:
        stopped = (f"{error}; stopped", 1)
    except KeyboardInterrupt:
        stopped = ("interrupted", 130)
    finally:
        if progress is not None:
            progress.close()
        env.close()
        eval_env.close()
        run.close()
    if stopped:
        fail(f"{stopped[0]}; what the run wrote so far is in {run.dir}", code=stopped[1])
    return run.dir


if __name__ == "__main__":
    args = resolve_args(tyro.cli(Args))
    validate(args)
    run_dir = train(args)
    if not args.quiet:
        print(f"run written to {run_dir}")
