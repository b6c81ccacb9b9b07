"""HIRO: data-efficient hierarchical RL (Nachum et al., NeurIPS 2018), the baseline of the SPP-RL paper's Fig. 5a.

Two TD3 agents, one above the other. Every c env steps the high level looks at the state s and sets a goal g: a
desired change of the goal dims of the state (the ant's x, y, z). The low level acts on (s, g) for c steps, rewarded
by how close it brings the state to s + g, while the goal moves with it (g' = s + g - s', so it keeps pointing at the
same place). The high level is rewarded by the env's reward summed over the c steps. Its transitions are relabelled:
the goal kept for (s_t, R, s_{t+c}) is the candidate under which the low level would most likely have taken the
actions it took, which keeps the high level's experience valid while the low level changes. As in their code, the
relabelling is done once, as a transition is stored, by the low level's target actor (hiro.py:453-454; the HIRO
paper does not say when it is done).

The SPP-RL paper ran "the implementation by Qin (2021)" (Sec. 5.3): github ziangqin-stu/rl_hiro at commit 40ab566.
Every default here is that code's, at its AntPush row (row 1 of `train_param_hiro.csv`), cited below by file:line
(hiro.py, network.py, experience_buffer.py, run.py of that commit). That code runs on gym 0.x and mujoco-py; this
file is a new implementation of it on gymnasium 1.x, with the harness of spp_td3.py.

    python hiro.py --env AntPush-v0
    python hiro.py --env AntPush-v0 --total-timesteps 300000 --frame-budget after-pretraining

Their AntPush and ours (`envs/antpush.py`, the paper's task, Table 5; `AntPush-v1` under `benchmark.py --protocol
authors`, the same task in the physics of MuJoCo before 2.1.1) differ; this file keeps our task and their agent:
- observation: theirs 30 dims (the ant's qpos and qvel, 29, environments/ant.py:66-72, and the time t * 0.001,
  environments/maze_env.py:410-412), ours 32 (the same 30 and the goal (0, 19), constant).
  Both levels see the whole observation; the goal dims are ours 0-2, the torso's x, y, z, as theirs (the first 3,
  hiro.py:215, run.py:169), with their bounds (10, 10, 0.5) (run.py:69).
- episode: theirs 1000 steps (episode_len), ours the env's 500 (Table 5). Both divide by c = 10.
- the high level's reward: theirs its own, -||(x, y, z) - (0, 19, 0.5)|| of the state before each step
  (hiro.py:228-232, 425), the env's reward unused (hiro.py:423); ours the env's reward, -||(x, y) - (0, 19)|| of the
  state after it, so that HIRO learns what SPP-TD3 learns. Their high-level `done` (within distance 5 of that point,
  hiro.py:243-247, 426) is ours the env's termination (AntPush never terminates).
- evaluation: theirs 50 episodes of the target actors, a success wherever an episode comes within 3-D distance 5 of
  (0, 19, 0.5) (hiro.py:347-372, 505); ours the harness's, as for every script: --eval-episodes episodes of the online
  actors every --eval-every frames, and the env's info["success"] at an episode's last step (distance < 5 in the
  plane), so that both algorithms are judged alike. (Theirs also asks the high level for a goal at every step of an
  evaluation, hiro.py:366; ours every c steps, as in training.)
- frames: their logs count env steps after the random phase (`step=t - start_timestep`, hiro.py:459, 476), as the
  authors' SPP-TD3 axes do. `--frame-budget after-pretraining` makes --total-timesteps and the x axis of eval.csv
  count those frames (SPP-TD3's flag of the same name under --protocol authors); `all` (the default, their
  max_timestep, hiro.py:415) counts every env step for both.
- the first goal of an episode: theirs is the one drawn at the last state of the previous episode (an episode ends
  on a segment's end: `episode_timestep_h >= episode_len` at hiro.py:479, episode_len 1000 a multiple of c; and the
  goal survives the reset, hiro.py:465, 488); ours is drawn at the new episode's first state (in the random phase,
  as theirs, at random). Theirs starts training with randn(3) (hiro.py:412); ours with that first draw.

Where to change what (the algorithm, top to bottom; the run's bookkeeping is harness.py's):
- the goal transition h, the intrinsic reward, the low level's `done`: `goal_transition`, `intrinsic_reward`,
  `low_done`;
- the off-policy correction (its candidate goals and the choice among them): `candidate_goals`, `HIRO.correct_goal`;
- the two TD3 updates: `HIRO.update_low`, `HIRO.update_high`; exploration: `HIRO.explore_low`, `HIRO.explore_high`;
- the networks: `Actor`, `TwinQNetwork`; the replay buffer of both levels: `ReplayBuffer`;
- the schedule (random phase, segments of c steps, one low and, at a segment's end, one high update):
  `StepSchedule`, asked by `train`, the main loop;
- a new network, optimiser or learnable tensor on the agent: an attribute of `HIRO` is checkpointed and restored on
  resume by its type (`harness.agent_state`); model.pt holds what `HIRO.state_dict` names;
- hyperparameters: `Args` (each field's help names the HIRO code's default), `validate`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from typing import Annotated, Literal, NamedTuple, Optional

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
    """HIRO on any gymnasium env with Box spaces, every default the HIRO code's AntPush row (ziangqin-stu/rl_hiro
    40ab566, train_param_hiro.csv row 1, read by run.py:156-209); the experiment and harness flags are spp_td3.py's."""

    # --- experiment
    env: str = "AntPush-v0"
    """gymnasium env id (Box observation and action spaces); importing envs/ registers AntPush-v0 and the safety
    tasks"""
    env_kwargs: str = "{}"
    """keyword arguments for gym.make of the training and the evaluation env, a JSON object: e.g. '{"frame_skip": 10}'
    (recorded in config.json, kept by --resume)"""
    total_timesteps: Annotated[int, harness.POSITIVE] = 3_000_000
    """env steps in all, the random phase included (max_timestep 3e6; the loop of hiro.py:415); with --frame-budget
    after-pretraining the frames after it"""
    frame_budget: Literal["all", "after-pretraining"] = "all"
    """all: --total-timesteps and the x axis count every env step (their budget, hiro.py:415); after-pretraining:
    both count the env steps after the random phase (their logs' axis, step=t - start_timestep, hiro.py:459, 476;
    SPP-TD3's --frame-budget under --protocol authors)"""
    exp_name: str = "hiro"
    """name of the run, in its directory name and config"""
    save_eval_trajectories: bool = False
    """store each evaluation's states s_t, the low level's targets s_t + g_t (goal dims) and s_{t+1} in
    run_dir/trajectories/"""

    # --- the hierarchy (the SPP-RL paper gives none: the HIRO code's AntPush row)
    c: Annotated[int, harness.POSITIVE] = 10
    """env steps between two goals of the high level, a segment (c 10; hiro.py:443)"""
    goal_dims: tuple[int, ...] = (0, 1, 2)
    """observation dims the goals live in: AntPush's torso x, y, z (their state[:goal_dim], hiro.py:215, goal_dim 3,
    run.py:169)"""
    max_goal: tuple[float, ...] = (10.0, 10.0, 0.5)
    """bounds of the goals, +-max_goal per goal dim (run.py:69; the high actor's tanh scale, network.py:150-159)"""
    low_done_distance: float = 1.5
    """the low level's transition counts as done where ||g|| <= this (done_judge_low, hiro.py:235-240)"""
    correction_samples: int = 8
    """goals drawn around s_{t+c} - s_t for the off-policy correction (hiro.py:258)"""
    correction_std: Annotated[float, harness.AT_LEAST_ZERO] = 0.5
    """their std, in units of max_goal (std = 0.5 * max_goal, hiro.py:257)"""

    # --- both levels' TD3 (one setting for both, as theirs)
    gamma: float = 0.99
    """discount of both levels (discount 0.99; hiro.py:285, 323)"""
    tau: float = 0.005
    """Polyak coefficient of every target (tau 5e-3; hiro.py:301-304, 339-342)"""
    actor_learning_rate: Annotated[float, harness.POSITIVE] = 1e-4
    """Adam learning rate of both actors (actor_lr 1e-4; hiro.py:194, 202)"""
    critic_learning_rate: Annotated[float, harness.POSITIVE] = 1e-3
    """Adam learning rate of both twin critics (critic_lr 1e-3; hiro.py:197, 205)"""
    batch_size: Annotated[int, harness.POSITIVE] = 100
    """minibatch of every update (batch_size 100; hiro.py:276, 314)"""
    policy_delay: Annotated[int, harness.POSITIVE] = 1
    """the low actor and the low targets move every policy_delay low-level updates (hiro.py:294); the high actor and
    the high targets at a high update where int(low updates / c) % policy_delay == 0 (hiro.py:332), the high level
    updating once a segment (policy_freq 1)"""
    policy_noise: Annotated[float, harness.AT_LEAST_ZERO] = 0.2
    """std of the target smoothing noise, one vector for a whole minibatch, in action and goal units (policy_noise_std
    1 * policy_noise_scale 0.2; hiro.py:279, 317)"""
    noise_clip: Annotated[float, harness.AT_LEAST_ZERO] = 0.5
    """clip of that noise (policy_noise_clip 0.5; hiro.py:280, 318)"""
    exploration_noise_low: Annotated[float, harness.AT_LEAST_ZERO] = 1.0
    """std of the Gaussian noise on the low level's action, in action units (expl_noise_std_l 1; hiro.py:420; the
    ant's actions are +-30 in theirs, environments/assets/ant.xml:72-79, and ours)"""
    exploration_noise_high: Annotated[float, harness.AT_LEAST_ZERO] = 1.0
    """std of the Gaussian noise on the high level's goal, in goal units (expl_noise_std_h 1; hiro.py:449)"""
    reward_scale_low: float = 1.0
    """the intrinsic reward's factor in the low level's TD target (reward_scal_l 1; hiro.py:285)"""
    reward_scale_high: float = 0.1
    """the segment's summed reward's factor in the high level's TD target (reward_scal_h 0.1; hiro.py:323)"""
    random_samples: int = 100_000
    """env steps of uniform random actions and random goals that start the run; updates begin after them
    (start_timestep 1e5; hiro.py:417-418, 445-447, 468)"""
    buffer_size: Annotated[Optional[int], harness.POSITIVE] = None
    """replay capacity in env steps, a ring once full; default: every env step of the run, as theirs (max_timestep,
    hiro.py:198, 206)"""
    eval_every: Annotated[int, harness.POSITIVE] = 5000
    """frames between evaluations: the harness's, as SPP-TD3's on AntPush (Table 5; theirs evaluation_interval 1e4)"""
    eval_episodes: Annotated[int, harness.POSITIVE] = 10
    """episodes of the deterministic hierarchy per evaluation (Table 5, as SPP-TD3's; theirs 50, hiro.py:353-355)"""
    log_every: Annotated[int, harness.POSITIVE] = 1000
    """env steps between two logged updates' losses (one host sync each)"""


def resolve_args(args: Args) -> Args:
    """The replay capacity, where --buffer-size is not given: the run's env steps, its random phase included."""
    if args.buffer_size is None:
        offset = args.random_samples if args.frame_budget == "after-pretraining" else 0
        args = dataclasses.replace(args, buffer_size=args.total_timesteps + max(offset, 0))
    return args


def validate(args: Args) -> None:
    """Numbers out of range, and an --env-kwargs that is no JSON object, are refused before anything is built."""
    harness.check_declared(args)  # --env-kwargs, the ranges and SPP-only marks declared in Args, --device
    if not 0 < args.gamma <= 1 or not 0 < args.tau <= 1:
        harness.fail(f"--gamma and --tau must lie in (0, 1], got {args.gamma} and {args.tau}")
    if not args.goal_dims or len(args.max_goal) != len(args.goal_dims):
        harness.fail(
            f"--goal-dims {list(args.goal_dims)} and --max-goal {list(args.max_goal)} must name as many dims, at "
            "least one"
        )
    if len(set(args.goal_dims)) < len(args.goal_dims) or min(args.goal_dims) < 0:
        harness.fail(f"--goal-dims must be distinct dims >= 0, got {list(args.goal_dims)}")
    if not all(bound > 0 and math.isfinite(bound) for bound in args.max_goal):
        harness.fail(f"--max-goal must be positive and finite, got {list(args.max_goal)}")
    if args.correction_samples < 0:
        harness.fail(f"--correction-samples must be >= 0, got {args.correction_samples}")
    if args.random_samples < 0:
        harness.fail(f"--random-samples must be >= 0, got {args.random_samples}")
    if args.frame_budget == "all" and args.random_samples >= args.total_timesteps:
        harness.fail(
            f"--random-samples ({args.random_samples}) must be below --total-timesteps ({args.total_timesteps}): "
            "the run would never train (or count only the frames after it: --frame-budget after-pretraining)"
        )
    if args.resume is not None and args.frame_budget == "after-pretraining":
        # the harness refuses to extend a run whose buffer is its length; here that length has the random phase too
        saved = harness.load_run_args(args.resume, Args)
        if args.total_timesteps > saved.total_timesteps and saved.buffer_size == saved.total_timesteps + max(
            saved.random_samples, 0
        ):
            harness.fail(
                f"--resume {args.resume}: its buffer is its length ({saved.buffer_size} env steps, the default where "
                f"--buffer-size is not given), and a run started with --total-timesteps {args.total_timesteps} would "
                f"hold {args.total_timesteps + args.random_samples}: only a run started with a --buffer-size of its "
                f"full length extends to the same bytes"
            )


# ----------------------------------------------------------------------------- the hierarchy's formulas (hiro.py)
def goal_transition(obs: torch.Tensor, goal: torch.Tensor, next_obs: torch.Tensor, dims: list[int]) -> torch.Tensor:
    """h(s, g, s') = s + g - s' on the goal dims: the goal keeps pointing at the same place as the state moves
    (h_function, hiro.py:213-215, applied at every step, hiro.py:429)."""
    return obs[..., dims] + goal - next_obs[..., dims]


def intrinsic_reward(obs: torch.Tensor, goal: torch.Tensor, next_obs: torch.Tensor, dims: list[int]) -> torch.Tensor:
    """The low level's reward -||s + g - s'||_2 on the goal dims (intrinsic_reward_simple, hiro.py:223-225, the one
    the loop uses, hiro.py:428)."""
    return -torch.linalg.vector_norm(obs[..., dims] + goal - next_obs[..., dims], dim=-1)


def low_done(goal: torch.Tensor, distance: float) -> torch.Tensor:
    """1.0 where the goal the low level acted on was within `distance` of the state already (done_judge_low,
    hiro.py:235-240; the goal before the step, hiro.py:430)."""
    return (torch.linalg.vector_norm(goal, dim=-1) <= distance).float()


def candidate_goals(
    original: torch.Tensor, start: torch.Tensor, end: torch.Tensor, max_goal: torch.Tensor, samples: int, std: float
) -> torch.Tensor:
    """The off-policy correction's candidates (hiro.py:256-260), in their order: `samples` goals drawn from
    N(s_{t+c} - s_t, (std * max_goal)^2) and clipped to +-max_goal, then s_{t+c} - s_t itself (not clipped), then the
    goal the high level set; all on the goal dims (start and end already are)."""
    mean = end - start
    drawn = mean + std * max_goal * torch.randn(samples, len(mean), device=mean.device)
    drawn = torch.minimum(torch.maximum(drawn, -max_goal), max_goal)
    return torch.cat([drawn, mean[None], original[None]])


# ----------------------------------------------------------------------------- networks (network.py)
def mlp(in_dim: int, out_dim: int, hidden: tuple[int, ...], activation: type[nn.Module]) -> nn.Sequential:
    layers, width = [], in_dim
    for h in hidden:
        layers += [nn.Linear(width, h), activation()]
        width = h
    return nn.Sequential(*layers, nn.Linear(width, out_dim))


class Actor(nn.Module):
    """in -> 300 ReLU -> 300 ReLU -> out tanh, mapped onto [low, high]: the low level's (s, g) -> a (ActorLow,
    network.py:59-84, max_action * tanh) and the high level's s -> g (ActorHigh, network.py:138-160, max_goal * tanh);
    the same as theirs where the bounds are +-max."""

    def __init__(self, in_dim: int, low: np.ndarray, high: np.ndarray):
        super().__init__()
        self.net = mlp(in_dim, len(low), (300, 300), nn.ReLU)
        self.register_buffer("scale", torch.tensor((high - low) / 2, dtype=torch.float32))
        self.register_buffer("bias", torch.tensor((high + low) / 2, dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.bias + self.scale * torch.tanh(self.net(x))


class TwinQNetwork(nn.Module):
    """Q_1(x), Q_2(x): each in -> 300 ReLU -> 300 ReLU -> 1, x the concatenated input: (s, g, a) at the low level
    (CriticLow, network.py:87-135), (s, g) at the high level (CriticHigh, network.py:163-202).

    The twins are one batched network: a layer holds both critics' weights as one (2, in, out) tensor, so it costs
    one batched matmul instead of two. Each critic starts as nn.Linear layers do (as theirs), U(+-1/sqrt(fan_in)).
    """

    def __init__(self, in_dim: int, hidden: tuple[int, ...] = (300, 300), critics: int = 2):
        super().__init__()
        sizes = [in_dim, *hidden, 1]
        self.weights, self.biases = nn.ParameterList(), nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            bound = 1 / math.sqrt(fan_in)
            self.weights.append(nn.Parameter(torch.empty(critics, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(critics, 1, fan_out).uniform_(-bound, bound)))

    def forward(self, x: torch.Tensor, critics: Optional[slice] = None) -> torch.Tensor:
        """(critics, B): every critic's (or the selected ones') Q of every input of the batch."""
        layers = list(zip(self.weights, self.biases))
        if critics is not None:  # only then: a sliced parameter's backward writes its gradient into a zeroed copy
            layers = [(w[critics], b[critics]) for w, b in layers]
        x = x.expand(len(layers[0][0]), -1, -1)
        for layer, (w, b) in enumerate(layers):
            x = torch.baddbmm(b, x, w)
            if layer < len(layers) - 1:
                x = F.relu(x)
        return x.squeeze(-1)

    def q1(self, x: torch.Tensor) -> torch.Tensor:
        """Q_1 alone, at the cost of one critic: each actor climbs its critic's Q_1 (hiro.py:296, 334)."""
        return self(x, slice(0, 1))[0]


# ----------------------------------------------------------------------------- replay buffer
class LowBatch(NamedTuple):
    obs: torch.Tensor  # s_t
    goals: torch.Tensor  # g_t, the goal the low level acted on
    actions: torch.Tensor  # a_t
    next_obs: torch.Tensor  # s_{t+1}
    terminations: torch.Tensor  # 1.0 where the env terminated at s_{t+1}


class HighBatch(NamedTuple):
    obs: torch.Tensor  # s_t, a segment's first state
    goals: torch.Tensor  # the corrected goal
    rewards: torch.Tensor  # the env's rewards summed over the segment
    next_obs: torch.Tensor  # s_{t+c}, its last state
    terminations: torch.Tensor  # 1.0 where the env terminated at s_{t+c}


class ReplayBuffer:
    """Preallocated replay of both levels on the run's device: one row per env step, a ring once full.

    A row holds the low level's transition (s_t, g_t, a_t, s_{t+1}, terminated), from which its reward, next goal
    and done follow (they are functions of these, as theirs are when stored: hiro.py:428-432, so they are computed
    at sampling), and, in the row of a segment's last step, the high level's transition (s_t, corrected goal, summed
    reward, terminated; its s_{t+c} is the row's s_{t+1}) and a flag. The high level samples among the flagged rows
    (their two buffers, experience_buffer.py:55-144, are one here, so that one checkpoint chunk holds both). Both
    levels sample uniformly from what is stored (theirs draw from offset + 1 rows, one of them not yet written,
    experience_buffer.py:93, 137).
    """

    def __init__(self, capacity: int, obs_dim: int, goal_dim: int, action_dim: int, device: torch.device):
        self.capacity, self.mode, self.device, self.slots = capacity, "fifo", device, capacity
        # s_t, g_t, a_t, s_{t+1}, terminated; the high level's s_t, goal, summed reward, terminated; flag
        widths = [obs_dim, goal_dim, action_dim, obs_dim, 1, obs_dim, goal_dim, 1, 1, 1]
        self.rows = torch.zeros((self.slots, sum(widths)), dtype=torch.float32, device=device)
        ends = np.cumsum(widths).tolist()
        self.fields = [slice(end - width, end) for end, width in zip(ends, widths)]
        self.staging = torch.zeros(sum(widths), dtype=torch.float32)  # a step's row, copied to D in one go
        self.staged = [self.staging.numpy()[field] for field in self.fields]  # numpy views: writing allocates nothing
        self.flag = self.fields[-1].start
        # the flagged rows' positions in the ring, oldest first (a ring of its own): the high level's sample space
        self.high_rows = torch.zeros(self.slots, dtype=torch.long, device=device)
        self.flagged = np.zeros(self.slots, dtype=bool)  # host copy: the bookkeeping reads no device memory
        self.high_first, self.high_size = 0, 0
        self.ptr, self.size, self.added = 0, 0, 0  # added: env steps ever stored

    full = False  # a ring: collection never stops

    def add(self, obs, goal, action, next_obs, terminated: bool, high: Optional[tuple]) -> None:
        """One env step; `high` = (segment's first state, corrected goal, summed reward) where a segment ended."""
        i = self.ptr
        if self.flagged[i]:  # the ring overwrites the oldest flagged row, the first of high_rows
            self.high_first, self.high_size = (self.high_first + 1) % self.slots, self.high_size - 1
        staged = self.staged
        staged[0][:], staged[1][:], staged[2][:], staged[3][:], staged[4][:] = obs, goal, action, next_obs, terminated
        if high is None:
            for view in staged[5:]:
                view[:] = 0.0
        else:
            staged[5][:], staged[6][:], staged[7][:], staged[8][:], staged[9][:] = (*high, terminated, 1.0)
            self.high_rows[(self.high_first + self.high_size) % self.slots] = i
            self.high_size += 1
        self.flagged[i] = high is not None
        self.rows[i].copy_(self.staging)
        self.ptr = (i + 1) % self.slots
        self.size = min(self.size + 1, self.capacity)
        self.added += 1

    def sample_low(self, n: int) -> LowBatch:
        picked = self.rows[torch.randint(0, self.size, (n,), device=self.device)]
        obs, goals, actions, next_obs, terminations = (picked[:, field] for field in self.fields[:5])
        return LowBatch(obs, goals, actions, next_obs, terminations.squeeze(1))

    def sample_high(self, n: int) -> HighBatch:
        j = torch.randint(0, self.high_size, (n,), device=self.device)
        picked = self.rows[self.high_rows[(self.high_first + j) % self.slots]]
        obs, goals, rewards, terminations = (picked[:, field] for field in self.fields[5:9])
        return HighBatch(obs, goals, rewards.squeeze(1), picked[:, self.fields[3]], terminations.squeeze(1))

    def rows_since(self, added: int) -> dict[str, np.ndarray]:
        """What a checkpoint adds to the one taken when `added` steps were stored: the rows written since."""
        first = max(added, self.added - self.slots)  # rows before it were overwritten since
        ring = np.arange(first, self.added) % self.slots
        return {"first": np.array(first), "rows": self.rows[torch.from_numpy(ring).to(self.device)].cpu().numpy()}

    def write_rows(self, chunk: dict[str, np.ndarray]) -> None:
        """Put a checkpoint chunk of rows_since() back where it was, and the flagged rows' ring with it."""
        ring = (int(chunk["first"]) + np.arange(len(chunk["rows"]))) % self.slots
        self.rows[torch.from_numpy(ring).to(self.device)] = torch.from_numpy(chunk["rows"]).to(self.device)
        order = (self.ptr - self.size + np.arange(self.size)) % self.slots  # the stored rows, oldest first
        self.flagged[:] = False
        self.flagged[order] = self.rows[torch.from_numpy(order).to(self.device), self.flag].cpu().numpy() > 0.5
        positions = order[self.flagged[order]]
        self.high_first, self.high_size = 0, len(positions)
        self.high_rows[: len(positions)] = torch.from_numpy(positions).to(self.device)

    def counters(self) -> dict:
        # finals_rows and free_finals: the harness checks them (the side table of final states of spp_td3.py's
        # buffer); this one stores each s_{t+1} in its row and has none
        return {"ptr": self.ptr, "size": self.size, "added": self.added, "finals_rows": 0, "free_finals": []}

    def load_counters(self, state: dict) -> None:
        """Counters first, then the chunks (write_rows)."""
        self.ptr, self.size, self.added = state["ptr"], state["size"], state["added"]


# ----------------------------------------------------------------------------- the agent and its updates


class HIRO:
    """Both levels' TD3: the low actor (s, g) -> a and its twin critic Q(s, g, a), the high actor s -> g and its twin
    critic Q(s, g), a target copy and an Adam optimiser each (create_rl_components, hiro.py:185-210)."""

    def __init__(self, args: Args, obs_dim: int, action_space: gym.spaces.Box, device: torch.device):
        self.args, self.device = args, device
        self.dims = list(args.goal_dims)
        goal_dim = len(self.dims)
        low, high = action_space.low.astype(np.float64), action_space.high.astype(np.float64)
        max_goal = np.array(args.max_goal, dtype=np.float64)
        self.action_low = torch.tensor(low, dtype=torch.float32, device=device)
        self.action_high = torch.tensor(high, dtype=torch.float32, device=device)
        self.max_goal = torch.tensor(max_goal, dtype=torch.float32, device=device)
        self.actor_low = Actor(obs_dim + goal_dim, low, high).to(device)
        self.critic_low = TwinQNetwork(obs_dim + goal_dim + len(low)).to(device)
        self.actor_high = Actor(obs_dim, -max_goal, max_goal).to(device)
        self.critic_high = TwinQNetwork(obs_dim + goal_dim).to(device)
        # the targets start as copies (copy.deepcopy, hiro.py:193, 196, 201, 204)
        self.actor_low_target = Actor(obs_dim + goal_dim, low, high).to(device)
        self.critic_low_target = TwinQNetwork(obs_dim + goal_dim + len(low)).to(device)
        self.actor_high_target = Actor(obs_dim, -max_goal, max_goal).to(device)
        self.critic_high_target = TwinQNetwork(obs_dim + goal_dim).to(device)
        for name in ["actor_low", "critic_low", "actor_high", "critic_high"]:
            getattr(self, f"{name}_target").load_state_dict(getattr(self, name).state_dict())
        lr_actor, lr_critic = args.actor_learning_rate, args.critic_learning_rate
        # their Adam (hiro.py:194-205) is torch's default; FusedAdam is the same update in one fused kernel
        self.actor_low_optimizer = harness.FusedAdam(self.actor_low.parameters(), lr_actor)
        self.critic_low_optimizer = harness.FusedAdam(self.critic_low.parameters(), lr_critic)
        self.actor_high_optimizer = harness.FusedAdam(self.actor_high.parameters(), lr_actor)
        self.critic_high_optimizer = harness.FusedAdam(self.critic_high.parameters(), lr_critic)
        self.low_params = [*self.actor_low.parameters(), *self.critic_low.parameters()]
        self.low_target_params = [*self.actor_low_target.parameters(), *self.critic_low_target.parameters()]
        self.high_params = [*self.actor_high.parameters(), *self.critic_high.parameters()]
        self.high_target_params = [*self.actor_high_target.parameters(), *self.critic_high_target.parameters()]
        self.updates = 0  # low-level updates, their total_it (hiro.py:274); the high level's delay reads it too
        self.obs_buffer = torch.zeros(obs_dim, device=device)
        self.goal_buffer = torch.zeros(goal_dim, device=device)
        self.action_noise = torch.zeros(len(low), device=device)
        self.goal_noise = torch.zeros(goal_dim, device=device)
        # the evaluation's hierarchy: its current goal, the state it was set or moved at, steps into the episode
        self.eval_goal = torch.zeros(goal_dim, device=device)
        self.eval_obs = torch.zeros(obs_dim, device=device)
        self.eval_step = np.zeros(1, dtype=np.int64)  # not an int attribute: checkpoints keep no evaluation state

    # --- acting
    def low_input(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return torch.cat([obs, goal], -1)

    @torch.inference_mode()
    def explore_low(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """hiro.py:420-421: a = clip(mu_low(s, g) + N(0, expl_noise_std_l), +-max_action), the noise in action units."""
        s, g = self.obs_buffer.copy_(torch.from_numpy(obs)), self.goal_buffer.copy_(torch.from_numpy(goal))
        noise = self.action_noise.normal_(0.0, self.args.exploration_noise_low)
        action = self.actor_low(self.low_input(s, g)) + noise
        return torch.maximum(torch.minimum(action, self.action_high), self.action_low).cpu().numpy()

    @torch.inference_mode()
    def explore_high(self, obs: np.ndarray) -> np.ndarray:
        """hiro.py:449-451: g = clip(mu_high(s) + N(0, expl_noise_std_h), +-max_goal), the noise in goal units."""
        s = self.obs_buffer.copy_(torch.from_numpy(obs))
        goal = self.actor_high(s) + self.goal_noise.normal_(0.0, self.args.exploration_noise_high)
        return torch.maximum(torch.minimum(goal, self.max_goal), -self.max_goal).cpu().numpy()

    def random_goal(self) -> np.ndarray:
        """The random phase's goal, clip(N(0, 1) * max_goal, +-max_goal) (hiro.py:445-447)."""
        goal = torch.randn(len(self.dims), device=self.device) * self.max_goal
        return torch.maximum(torch.minimum(goal, self.max_goal), -self.max_goal).cpu().numpy()

    def begin_episode(self) -> None:
        """An evaluation episode starts: the high level sets a goal at its first act()."""
        self.eval_step[0] = 0

    @torch.inference_mode()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic hierarchy of evaluation: a goal mu_high(s) every c steps, moved by h in between, and the
        action mu_low(s, g) (the online actors; theirs evaluated the targets and set a goal every step,
        hiro.py:362-366, 505)."""
        s = self.obs_buffer.copy_(torch.from_numpy(obs))
        if self.eval_step[0] % self.args.c == 0:
            self.eval_goal.copy_(self.actor_high(s))
        else:
            self.eval_goal.copy_(goal_transition(self.eval_obs, self.eval_goal, s, self.dims))
        self.eval_obs.copy_(s)
        self.eval_step[0] += 1
        return self.actor_low(self.low_input(s, self.eval_goal)).cpu().numpy()

    @torch.inference_mode()
    def planned_state(self, obs: np.ndarray) -> np.ndarray:
        """Where the low level is sent, s_t + g_t on the goal dims, for the state of the last act() (the harness asks
        right after it, with the same obs)."""
        return (self.eval_obs[self.dims] + self.eval_goal).cpu().numpy()

    # --- the off-policy correction
    @torch.no_grad()
    def correct_goal(self, states: torch.Tensor, actions: torch.Tensor, goal: torch.Tensor, end: torch.Tensor):
        """off_policy_correction, hiro.py:250-267: of the candidate goals, the one under which the low level's target
        actor, given the segment's states s_t..s_{t+k-1} and the goal each would have seen (s_t + g - s_i, the goal
        moved by h), comes closest to the actions taken (the largest -mse over the segment's actions). Ties go to the
        first candidate (np.argmax), so the original goal wins only where no other does as well. Returns the goal and
        its index among the candidates (the last is the original)."""
        dims, args = self.dims, self.args
        candidates = candidate_goals(
            goal, states[0, dims], end[dims], self.max_goal, args.correction_samples, args.correction_std
        )
        goals = states[0, dims] + candidates[:, None, :] - states[None, :, dims]  # (candidates, k, goal dims)
        inputs = self.low_input(states.expand(len(candidates), -1, -1), goals)
        squared = (self.actor_low_target(inputs) - actions) ** 2
        best = torch.argmax(-squared.mean((1, 2)))
        return candidates[best], best

    # --- the updates
    def update_low(self, b: LowBatch) -> dict[str, torch.Tensor]:
        """step_update_l, hiro.py:270-306: TD3 on (s, g, a, r, s', g', done), r the intrinsic reward, g' = h(s, g, s'),
        done where ||g|| <= low_done_distance (or where the env terminated, which AntPush never does)."""
        args, dims = self.args, self.dims
        self.updates += 1
        with torch.no_grad():
            rewards = intrinsic_reward(b.obs, b.goals, b.next_obs, dims)
            next_goals = goal_transition(b.obs, b.goals, b.next_obs, dims)
            done = torch.maximum(low_done(b.goals, args.low_done_distance), b.terminations)
            # one smoothing vector for the whole minibatch, in action units (hiro.py:279-281)
            noise = (torch.randn(len(self.action_low), device=self.device) * args.policy_noise).clamp(
                -args.noise_clip, args.noise_clip
            )
            next_inputs = self.low_input(b.next_obs, next_goals)
            next_actions = torch.maximum(
                torch.minimum(self.actor_low_target(next_inputs) + noise, self.action_high), self.action_low
            )
            q_next = self.critic_low_target(torch.cat([next_inputs, next_actions], -1)).min(0).values
            y = args.reward_scale_low * rewards + (1.0 - done) * args.gamma * q_next  # hiro.py:285
        inputs = self.low_input(b.obs, b.goals)
        q1, q2 = self.critic_low(torch.cat([inputs, b.actions], -1))
        critic_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)  # hiro.py:287-291
        self.critic_low_optimizer.zero_grad()
        critic_loss.backward()
        self.critic_low_optimizer.step()
        stats = {"losses/low_critic_loss": critic_loss.detach(), "losses/low_q": q1.detach().mean()}
        stats["charts/intrinsic_reward"] = rewards.mean()
        if self.updates % args.policy_delay == 0:  # hiro.py:294-304
            actor_loss = -self.critic_low.q1(torch.cat([inputs, self.actor_low(inputs)], -1)).mean()
            self.actor_low_optimizer.zero_grad()
            actor_loss.backward(inputs=list(self.actor_low.parameters()))
            self.actor_low_optimizer.step()
            with torch.no_grad():
                torch._foreach_lerp_(self.low_target_params, self.low_params, args.tau)
            stats["losses/low_actor_loss"] = actor_loss.detach()
        return stats

    def update_high(self, b: HighBatch) -> dict[str, torch.Tensor]:
        """step_update_h, hiro.py:309-344: TD3 on (s_t, goal, R, s_{t+c}, done), the goal the corrected one, R the
        segment's summed reward; its actor and targets move where int(low updates / c) % policy_delay == 0."""
        args = self.args
        with torch.no_grad():
            noise = (torch.randn(len(self.dims), device=self.device) * args.policy_noise).clamp(
                -args.noise_clip, args.noise_clip
            )  # one vector for the minibatch, in goal units (hiro.py:317-318)
            next_goals = torch.maximum(
                torch.minimum(self.actor_high_target(b.next_obs) + noise, self.max_goal), -self.max_goal
            )
            q_next = self.critic_high_target(torch.cat([b.next_obs, next_goals], -1)).min(0).values
            y = args.reward_scale_high * b.rewards + (1.0 - b.terminations) * args.gamma * q_next  # hiro.py:323
        q1, q2 = self.critic_high(torch.cat([b.obs, b.goals], -1))
        critic_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)  # hiro.py:325-329
        self.critic_high_optimizer.zero_grad()
        critic_loss.backward()
        self.critic_high_optimizer.step()
        stats = {"losses/high_critic_loss": critic_loss.detach(), "losses/high_q": q1.detach().mean()}
        if (self.updates // args.c) % args.policy_delay == 0:  # hiro.py:332-342
            actor_loss = -self.critic_high.q1(torch.cat([b.obs, self.actor_high(b.obs)], -1)).mean()
            self.actor_high_optimizer.zero_grad()
            actor_loss.backward(inputs=list(self.actor_high.parameters()))
            self.actor_high_optimizer.step()
            with torch.no_grad():
                torch._foreach_lerp_(self.high_target_params, self.high_params, args.tau)
            stats["losses/high_actor_loss"] = actor_loss.detach()
        return stats

    def state_dict(self) -> dict:
        names = ["actor_low", "critic_low", "actor_high", "critic_high"]
        names += [f"{name}_target" for name in names]
        return {name: getattr(self, name).state_dict() for name in names}


# ----------------------------------------------------------------------------- main loop (hiro.py:375-505)
def empty() -> np.ndarray:
    return np.zeros(0, dtype=np.float32)


@dataclass
class Loop:
    """The main loop's counters and the segment under way, saved in every checkpoint."""

    step: int = 0
    episode_return: float = 0.0
    episode_length: int = 0
    last_eval: float = float("nan")
    goal: np.ndarray = dataclasses.field(default_factory=empty)  # g_t, the goal the low level acts on now
    segment_goal: np.ndarray = dataclasses.field(default_factory=empty)  # the goal the high level set at its start
    segment_states: np.ndarray = dataclasses.field(default_factory=empty)  # (c, obs dims): s_t, ..., s_{t+k-1}
    segment_actions: np.ndarray = dataclasses.field(default_factory=empty)  # (c, action dims)
    segment_length: int = 0  # k: steps taken in the segment
    segment_reward: float = 0.0  # the env's rewards summed over them


class EpisodeStarts(gym.Wrapper):
    """The evaluation env tells the agent where an episode starts (the harness's evaluate() only calls act(obs)), so
    that the high level sets a goal at every episode's first state."""

    def __init__(self, env: gym.Env, agent: HIRO):
        super().__init__(env)
        self.agent = agent

    def reset(self, **kwargs):
        self.agent.begin_episode()
        return self.env.reset(**kwargs)


@dataclass
class Learner:
    """The run's agent with what it collects on and is evaluated on (the harness's unit of a checkpoint)."""

    name: str  # "hiro"
    agent: HIRO
    eval_env: gym.Env
    env: Optional[harness.EpisodeRecorder] = None
    buffer: Optional[ReplayBuffer] = None
    obs: Optional[np.ndarray] = None
    loop: Loop = dataclasses.field(default_factory=Loop)
    files: str = ""  # the suffix of its eval and model files: eval.csv and model.pt

    def scalars(self, run: harness.RunLog, values: dict[str, float], step: int) -> None:
        prefix = f"{self.name}/" if self.files else ""
        run.scalars({prefix + k: v for k, v in values.items()}, step)


def next_goal(agent: HIRO, obs: np.ndarray, random_phase: bool) -> np.ndarray:
    """The high level's goal at a segment's start: at random in the random phase, else its actor's with noise
    (hiro.py:444-451)."""
    return agent.random_goal() if random_phase else agent.explore_high(obs)


def make_learners(args: Args, device: torch.device) -> tuple[list[Learner], list[int]]:
    """The run's agent with its env, replay buffer D (both levels, a ring) and evaluation env."""
    env = harness.EpisodeRecorder(harness.make_env(args.env, env_kwargs=args.env_kwargs))
    eval_env = harness.make_env(args.env, "rgb_array" if args.capture_video else None, args.env_kwargs)
    if args.capture_video:
        harness.check_rendering(eval_env, args.env)
    obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
    if max(args.goal_dims) >= obs_dim:
        harness.fail(f"--goal-dims {list(args.goal_dims)}: {args.env} observes {obs_dim} dims (0..{obs_dim - 1})")
    harness.seed_everything(args.seed, env, eval_env)
    agent = HIRO(args, obs_dim, env.action_space, device)
    buffer = ReplayBuffer(args.buffer_size, obs_dim, len(args.goal_dims), action_dim, device)
    obs, _ = env.reset(seed=args.seed)
    goal = next_goal(agent, obs, args.random_samples > 0)
    loop = Loop(
        goal=goal,
        segment_goal=goal.copy(),
        segment_states=np.zeros((args.c, obs_dim), dtype=np.float32),
        segment_actions=np.zeros((args.c, action_dim), dtype=np.float32),
    )
    learner = Learner("hiro", agent, EpisodeStarts(eval_env, agent), env, buffer, obs, loop)
    return [learner], list(args.goal_dims)


def env_step(learner: Learner, action: np.ndarray, step: int, random_phase: bool, c: int) -> tuple[float, bool, bool]:
    """Act once, store the step in D and, where a segment ends, its corrected high-level transition; the env's
    reward, whether the episode ended and whether the segment did.

    A segment ends after c steps (hiro.py:443) or with its episode; its transition is (s_t, the corrected goal, the
    rewards summed, s_{t+k}) (hiro.py:441, 453-454), and the next goal is drawn first (hiro.py:444-451, the order of
    theirs). gymnasium 1.x: the stored s_{t+1} is the real last state even at a truncation, and only termination marks
    it terminal.
    """
    agent, loop, obs = learner.agent, learner.loop, learner.obs
    next_obs, reward, terminated, truncated, _ = learner.env.step(action)
    if not (np.isfinite(next_obs).all() and np.isfinite(reward)):
        raise FloatingPointError(f"non-finite observation or reward from the env at env step {step}")
    k = loop.segment_length
    loop.segment_states[k], loop.segment_actions[k] = obs, action
    loop.segment_length, loop.segment_reward = k + 1, loop.segment_reward + float(reward)
    ended = terminated or truncated
    goal = loop.goal
    # the low level's next goal, h(s, g, s') (hiro.py:429, 465), computed as the stored row's will be: in float32
    moved = obs.astype(np.float32)[agent.dims] + goal - next_obs.astype(np.float32)[agent.dims]
    high, after = None, next_obs  # after: the state the low level acts on next
    if loop.segment_length == c or ended:
        if ended:
            after = learner.env.reset()[0]
        moved = next_goal(agent, after, random_phase)
        segment = slice(0, loop.segment_length)
        corrected, _ = agent.correct_goal(
            torch.from_numpy(loop.segment_states[segment]).to(agent.device),
            torch.from_numpy(loop.segment_actions[segment]).to(agent.device),
            torch.from_numpy(loop.segment_goal).to(agent.device),
            torch.from_numpy(next_obs.astype(np.float32)).to(agent.device),
        )
        high = (loop.segment_states[0], corrected.cpu().numpy(), loop.segment_reward)
        loop.segment_goal, loop.segment_length, loop.segment_reward = moved.copy(), 0, 0.0
    learner.buffer.add(obs, goal, action, next_obs, terminated, high)
    learner.obs, loop.goal = after, moved
    return float(reward), ended, high is not None


class StepSchedule:
    """hiro.py's schedule (train, hiro.py:375-505): random actions and goals for --random-samples env steps, then at
    every env step one low-level update and, where a segment ends, one high-level update (hiro.py:467-473); an
    evaluation every --eval-every frames and at the end; the run ends at --total-timesteps frames. --frame-budget
    after-pretraining counts no frames in the random phase (offset)."""

    def __init__(self, args: Args):
        self.args = args
        self.offset = args.random_samples if args.frame_budget == "after-pretraining" else 0

    def updates(self, learner: Learner, step: int) -> bool:
        return step > self.args.random_samples

    def end_of_step(self, loop: Loop, frame: int) -> tuple[bool, bool]:
        """(evaluating, finished) after this env step."""
        finished = frame == self.args.total_timesteps
        return frame % self.args.eval_every == 0 and (frame > 0 or not self.offset) or finished, finished


def make_schedule(args: Args) -> StepSchedule:
    return StepSchedule(args)


def act_and_store(
    learner: Learner, action: np.ndarray, run: harness.RunLog, step: int, shown: int, random_phase: bool, c: int
) -> bool:
    """One env step of the learner, stored in its D with, where a segment ends, its high-level transition (env_step);
    at an episode's end its return and length are logged. Whether the segment ended."""
    reward, ended, segment_ended = env_step(learner, action, step, random_phase, c)
    loop = learner.loop
    loop.episode_return += reward
    loop.episode_length += 1
    if ended:
        episode = {"charts/episodic_return": loop.episode_return, "charts/episodic_length": loop.episode_length}
        learner.scalars(run, episode, shown)
        loop.episode_return, loop.episode_length = 0.0, 0
    return segment_ended


def update(learner: Learner, run: harness.RunLog, args: Args, step: int, shown: int, segment_ended: bool) -> None:
    """hiro.py:467-473: the low level's update and, at a segment's end, the high level's; every --log-every steps
    their statistics checked finite (one host sync) and logged."""
    agent, buffer = learner.agent, learner.buffer
    stats = agent.update_low(buffer.sample_low(args.batch_size))
    if segment_ended:
        stats.update(agent.update_high(buffer.sample_high(args.batch_size)))
    if step % args.log_every == 0:
        stats = harness.to_floats(stats)
        if not all(np.isfinite(v) for v in stats.values()):
            raise FloatingPointError(f"non-finite loss at env step {step}: {stats}")
        stats["charts/SPS"] = step / (time.time() - run.start)
        learner.scalars(run, stats, shown)


def train(args: Args) -> str:
    """hiro.py's loop (train, hiro.py:375-505): random actions and goals for --random-samples steps, then at every
    env step one low-level update and, where a segment ends, one high-level update (hiro.py:467-473); an evaluation
    every --eval-every frames. When each runs is the schedule's (StepSchedule)."""
    torch.set_num_threads(args.torch_threads)
    learners, target_dims = make_learners(args, torch.device(args.device))
    learner = learners[0]
    obs_dim, action_dim = learner.env.observation_space.shape[0], learner.env.action_space.shape[0]
    run = harness.RunLog(args, {"obs_dim": obs_dim, "action_dim": action_dim, "target_dims": target_dims})
    checkpoints, schedule = harness.Checkpoints(run.dir, "hiro"), make_schedule(args)
    offset = schedule.offset  # --frame-budget after-pretraining: the random phase's steps are no frames
    elapsed = harness.resumed(args, run, checkpoints, learners, offset) if args.resume else 0.0
    if elapsed is None:
        return run.dir
    # how the run ends, however it comes (a signal's checkpoint, a non-finite loss, a full disk): harness.Session
    session = harness.Session(run, checkpoints, learners, __file__)
    stop = session.stop
    finished, step, loop, agent = False, learner.loop.step, learner.loop, learner.agent
    with session:
        run.open(max(step - offset, 0), elapsed, env_step=step)
        progress = session.progress = harness.Progress(args, step, run, 100, offset)
        while not finished and stop.signal is None:
            step += 1
            frame, shown = step - offset, max(step - offset, 0)  # shown: the x axis (the random phase at 0)
            # hiro.py:417-421: a random action in the random phase, then mu_low(s, g) + noise
            random_phase = step <= args.random_samples
            action = learner.env.action_space.sample() if random_phase else agent.explore_low(learner.obs, loop.goal)
            segment_ended = act_and_store(learner, action, run, step, shown, random_phase, args.c)
            if schedule.updates(learner, step):  # hiro.py:467-473: after the random phase
                update(learner, run, args, step, shown, segment_ended)
            evaluating, finished = schedule.end_of_step(loop, frame)
            if evaluating:
                harness.evaluate_learner(learner, run, args, shown, step, target_dims)
            progress.show(step, loop, finished)
            loop.step = step
            run.timing(step, frame, last=finished)
            if not finished and (step % args.checkpoint_every == 0 or stop.signal is not None):
                harness.save_checkpoint(checkpoints, learners, run)
        if finished:
            run.save_model(agent.state_dict(), "model.pt")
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
