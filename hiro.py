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

Where to change what (the algorithm comes first, top to bottom; the harness is the marked block at the end):
- the goal transition h, the intrinsic reward, the low level's `done`: `goal_transition`, `intrinsic_reward`,
  `low_done`;
- the off-policy correction (its candidate goals and the choice among them): `candidate_goals`, `HIRO.correct_goal`;
- the two TD3 updates: `HIRO.update_low`, `HIRO.update_high`; exploration: `HIRO.explore_low`, `HIRO.explore_high`;
- the networks: `Actor`, `TwinQNetwork`; the replay buffer of both levels: `ReplayBuffer`;
- the schedule (random phase, segments of c steps, one low and, at a segment's end, one high update):
  `StepSchedule`, asked by `train`, the main loop;
- a new network, optimiser or learnable tensor on the agent: an attribute of `HIRO` is checkpointed and restored on
  resume by its type (`agent_state` in the harness); model.pt holds what `HIRO.state_dict` names;
- hyperparameters: `Args` (each field's help names the HIRO code's default), `validate`.
"""

from __future__ import annotations

import contextlib
import csv
import ctypes
import dataclasses
import difflib
import fcntl
import glob
import io
import json
import math
import os
import pickle
import platform
import random
import re
import shutil
import signal
import subprocess
import sys
import time
import warnings
import weakref
import zipfile
from dataclasses import dataclass
from typing import Iterator, Literal, NamedTuple, NoReturn, Optional

# ----------------------------------------------------------------------------- portable mode (before numpy and torch)
# A run's low bits depend on the kernels ATen, MKL, oneDNN and numpy choose for the CPU they find: an AVX-512 Xeon
# and an AVX2 EPYC part ways from the first network update. --portable pins those choices to code that x86-64 CPUs
# with AVX2 run alike, at a cost in speed (docs/runs.md, "Portable results"); by default each library chooses. The
# libraries read these variables as they load, so they are set here, before the imports below.
PORTABLE_SETTINGS = {
    # ATen picks its vectorised kernels by the CPU it finds (AVX-512 on a Xeon), and wider vectors reduce in another
    # order, so the low bits part: avx2's kernels are the widest that every AVX2 CPU, Intel or AMD, runs alike
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_CBWR": "COMPATIBLE",  # MKL's reproducible branch that Intel and AMD CPUs compute alike (its AVX2 one is not)
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",  # numpy's dispatch: nothing beyond AVX2
}


def recorded_kernel_settings(run_dir: str) -> Optional[dict[str, Optional[str]]]:
    """The four variables as a run's config.json recorded them (None: unset); None where it holds no record (a run
    from before the record, or a config.json parse_args refuses)."""
    with contextlib.suppress(OSError, ValueError, KeyError, TypeError, AttributeError):
        with open(os.path.join(run_dir, "config.json")) as f:
            recorded = json.load(f)["machine"]["kernel_settings"]
        return {name: recorded.get(name) for name in PORTABLE_SETTINGS}
    return None


def kernel_settings(argv: list[str]) -> dict[str, Optional[str]]:
    """The four variables as this run is to have them (None: unset). A resume takes what its run recorded in
    config.json, so it keeps its mode; a run from before the record was not pinned, and gets nothing."""
    resume = next((argv[i + 1] for i, flag in enumerate(argv[:-1]) if flag == "--resume"), None)
    resume = next((flag.split("=", 1)[1] for flag in argv if flag.startswith("--resume=")), resume)
    if resume is not None:  # parse_args says what is wrong with the run directory or its record
        recorded = recorded_kernel_settings(resume) or {}
        return recorded if all(value is None or isinstance(value, str) for value in recorded.values()) else {}
    portable = [flag == "--portable" for flag in argv if flag in ("--portable", "--no-portable")]
    return dict(PORTABLE_SETTINGS) if (portable or [False])[-1] else {}


if __name__ == "__main__":  # an importer (a test, a benchmark) has loaded numpy and torch already: its choice
    for name, value in kernel_settings(sys.argv[1:]).items():
        os.environ.pop(name, None) if value is None else os.environ.__setitem__(name, value)
KERNEL_SETTINGS = {name: os.environ.get(name) for name in PORTABLE_SETTINGS}  # as the libraries read them

import gymnasium as gym  # noqa: E402  (after the settings above: numpy, torch, MKL and oneDNN read them on load)
import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn as nn  # noqa: E402
import torch.nn.functional as F  # noqa: E402
import tyro  # noqa: E402

try:
    import envs  # noqa: F401  registers AntPush-v0 and the safety-gym level-0 tasks
except ModuleNotFoundError as error:
    if error.name != "envs":
        raise


# ----------------------------------------------------------------------------- arguments
@dataclass
class Args:
    """HIRO on any gymnasium env with Box spaces, every default the HIRO code's AntPush row (ziangqin-stu/rl_hiro
    40ab566, train_param_hiro.csv row 1, read by run.py:156-209); the experiment and harness flags are spp_td3.py's."""

    # --- experiment
    env: str = "AntPush-v0"
    """gymnasium env id (Box observation and action spaces); importing envs/ registers AntPush-v0 and the safety
    tasks"""
    env_kwargs: str = "{}"
    """keyword arguments for gym.make of the training and the evaluation env, a JSON object: e.g. '{"frame_skip": 10}'
    (recorded in config.json, kept by --resume)"""
    seed: int = 1
    """seed of torch, numpy, python, the envs and the action space"""
    total_timesteps: int = 3_000_000
    """env steps in all, the random phase included (max_timestep 3e6; the loop of hiro.py:415); with --frame-budget
    after-pretraining the frames after it"""
    frame_budget: Literal["all", "after-pretraining"] = "all"
    """all: --total-timesteps and the x axis count every env step (their budget, hiro.py:415); after-pretraining:
    both count the env steps after the random phase (their logs' axis, step=t - start_timestep, hiro.py:459, 476;
    SPP-TD3's --frame-budget under --protocol authors)"""
    exp_name: str = "hiro"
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
    """store each evaluation's states s_t, the low level's targets s_t + g_t (goal dims) and s_{t+1} in
    run_dir/trajectories/"""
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

    # --- the hierarchy (the SPP-RL paper gives none: the HIRO code's AntPush row)
    c: int = 10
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
    correction_std: float = 0.5
    """their std, in units of max_goal (std = 0.5 * max_goal, hiro.py:257)"""

    # --- both levels' TD3 (one setting for both, as theirs)
    gamma: float = 0.99
    """discount of both levels (discount 0.99; hiro.py:285, 323)"""
    tau: float = 0.005
    """Polyak coefficient of every target (tau 5e-3; hiro.py:301-304, 339-342)"""
    actor_learning_rate: float = 1e-4
    """Adam learning rate of both actors (actor_lr 1e-4; hiro.py:194, 202)"""
    critic_learning_rate: float = 1e-3
    """Adam learning rate of both twin critics (critic_lr 1e-3; hiro.py:197, 205)"""
    batch_size: int = 100
    """minibatch of every update (batch_size 100; hiro.py:276, 314)"""
    policy_delay: int = 1
    """the low actor and the low targets move every policy_delay low-level updates (hiro.py:294); the high actor and
    the high targets at a high update where int(low updates / c) % policy_delay == 0 (hiro.py:332), the high level
    updating once a segment (policy_freq 1)"""
    policy_noise: float = 0.2
    """std of the target smoothing noise, one vector for a whole minibatch, in action and goal units (policy_noise_std
    1 * policy_noise_scale 0.2; hiro.py:279, 317)"""
    noise_clip: float = 0.5
    """clip of that noise (policy_noise_clip 0.5; hiro.py:280, 318)"""
    exploration_noise_low: float = 1.0
    """std of the Gaussian noise on the low level's action, in action units (expl_noise_std_l 1; hiro.py:420; the
    ant's actions are +-30 in theirs, environments/assets/ant.xml:72-79, and ours)"""
    exploration_noise_high: float = 1.0
    """std of the Gaussian noise on the high level's goal, in goal units (expl_noise_std_h 1; hiro.py:449)"""
    reward_scale_low: float = 1.0
    """the intrinsic reward's factor in the low level's TD target (reward_scal_l 1; hiro.py:285)"""
    reward_scale_high: float = 0.1
    """the segment's summed reward's factor in the high level's TD target (reward_scal_h 0.1; hiro.py:323)"""
    random_samples: int = 100_000
    """env steps of uniform random actions and random goals that start the run; updates begin after them
    (start_timestep 1e5; hiro.py:417-418, 445-447, 468)"""
    buffer_size: Optional[int] = None
    """replay capacity in env steps, a ring once full; default: every env step of the run, as theirs (max_timestep,
    hiro.py:198, 206)"""
    eval_every: int = 5000
    """frames between evaluations: the harness's, as SPP-TD3's on AntPush (Table 5; theirs evaluation_interval 1e4)"""
    eval_episodes: int = 10
    """episodes of the deterministic hierarchy per evaluation (Table 5, as SPP-TD3's; theirs 50, hiro.py:353-355)"""
    log_every: int = 1000
    """env steps between two logged updates' losses (one host sync each)"""


def resolve_args(args: Args) -> Args:
    """The replay capacity, where --buffer-size is not given: the run's env steps, its random phase included."""
    if args.buffer_size is None:
        offset = args.random_samples if args.frame_budget == "after-pretraining" else 0
        args = dataclasses.replace(args, buffer_size=args.total_timesteps + max(offset, 0))
    return args


def validate(args: Args) -> None:
    """Numbers out of range, and an --env-kwargs that is no JSON object, are refused before anything is built."""
    parse_env_kwargs(args.env_kwargs)
    positive = [
        "total_timesteps",
        "checkpoint_every",
        "torch_threads",
        "c",
        "actor_learning_rate",
        "critic_learning_rate",
        "batch_size",
        "policy_delay",
        "buffer_size",
        "eval_every",
        "eval_episodes",
        "log_every",
    ]
    for name in positive:
        if getattr(args, name) <= 0:
            fail(f"--{name.replace('_', '-')} must be positive, got {getattr(args, name)}")
    if not 0 < args.gamma <= 1 or not 0 < args.tau <= 1:
        fail(f"--gamma and --tau must lie in (0, 1], got {args.gamma} and {args.tau}")
    if not args.goal_dims or len(args.max_goal) != len(args.goal_dims):
        fail(
            f"--goal-dims {list(args.goal_dims)} and --max-goal {list(args.max_goal)} must name as many dims, at "
            "least one"
        )
    if len(set(args.goal_dims)) < len(args.goal_dims) or min(args.goal_dims) < 0:
        fail(f"--goal-dims must be distinct dims >= 0, got {list(args.goal_dims)}")
    if not all(bound > 0 and math.isfinite(bound) for bound in args.max_goal):
        fail(f"--max-goal must be positive and finite, got {list(args.max_goal)}")
    for name in ["exploration_noise_low", "exploration_noise_high", "policy_noise", "noise_clip", "correction_std"]:
        if getattr(args, name) < 0:
            fail(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")
    if args.correction_samples < 0:
        fail(f"--correction-samples must be >= 0, got {args.correction_samples}")
    if args.random_samples < 0:
        fail(f"--random-samples must be >= 0, got {args.random_samples}")
    if args.frame_budget == "all" and args.random_samples >= args.total_timesteps:
        fail(
            f"--random-samples ({args.random_samples}) must be below --total-timesteps ({args.total_timesteps}): "
            "the run would never train (or count only the frames after it: --frame-budget after-pretraining)"
        )
    if args.device == "cuda" and not torch.cuda.is_available():
        fail("--device cuda: no CUDA device here")
    if args.resume is not None and args.frame_budget == "after-pretraining":
        # the harness refuses to extend a run whose buffer is its length; here that length has the random phase too
        saved = load_run_args(args.resume)
        if args.total_timesteps > saved.total_timesteps and saved.buffer_size == saved.total_timesteps + max(
            saved.random_samples, 0
        ):
            fail(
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
class FusedAdam(torch.optim.Adam):
    """torch.optim.Adam(fused=True) whose step() calls the fused kernel itself.

    spp_td3.py's: the same kernel with the same arguments and state (checkpoints are torch.optim.Adam's), without
    Optimizer.step's per-call bookkeeping. Their code's Adam (hiro.py:194-205) is torch's default: the same update,
    computed by a Python loop over the tensors, which took a fifth of a HIRO step's time here (cProfile).
    """

    def __init__(self, params, lr: float):
        super().__init__(params, lr=lr, fused=True)

    @torch.no_grad()
    def step(self) -> None:
        groups = [[p for p in group["params"] if p.grad is not None] for group in self.param_groups]
        if any(not self.state[p] for params in groups for p in params):
            return super().step()  # the first step creates the moments
        for group, params in zip(self.param_groups, groups):
            if not params:
                continue
            states = [self.state[p] for p in params]
            steps = [state["step"] for state in states]
            torch._foreach_add_(steps, 1)
            torch._fused_adam_(
                params,
                [p.grad for p in params],
                [state["exp_avg"] for state in states],
                [state["exp_avg_sq"] for state in states],
                [],
                steps,
                amsgrad=False,
                lr=group["lr"],
                beta1=group["betas"][0],
                beta2=group["betas"][1],
                weight_decay=group["weight_decay"],
                eps=group["eps"],
                maximize=False,
            )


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
        self.actor_low_optimizer = FusedAdam(self.actor_low.parameters(), lr_actor)
        self.critic_low_optimizer = FusedAdam(self.critic_low.parameters(), lr_critic)
        self.actor_high_optimizer = FusedAdam(self.actor_high.parameters(), lr_actor)
        self.critic_high_optimizer = FusedAdam(self.critic_high.parameters(), lr_critic)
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
    env: Optional[EpisodeRecorder] = None
    buffer: Optional[ReplayBuffer] = None
    obs: Optional[np.ndarray] = None
    loop: Loop = dataclasses.field(default_factory=Loop)
    files: str = ""  # the suffix of its eval and model files: eval.csv and model.pt

    def scalars(self, run: RunLog, values: dict[str, float], step: int) -> None:
        prefix = f"{self.name}/" if self.files else ""
        run.scalars({prefix + k: v for k, v in values.items()}, step)


def evaluate_learner(learner: Learner, run: RunLog, args: Args, shown: int, step: int, target_dims: list[int]) -> None:
    """The evaluation of the learner (10 episodes of its deterministic hierarchy), into its eval file and scalars."""
    try:
        result = evaluate(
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


def next_goal(agent: HIRO, obs: np.ndarray, random_phase: bool) -> np.ndarray:
    """The high level's goal at a segment's start: at random in the random phase, else its actor's with noise
    (hiro.py:444-451)."""
    return agent.random_goal() if random_phase else agent.explore_high(obs)


def make_learners(args: Args, device: torch.device) -> tuple[list[Learner], list[int]]:
    """The run's agent with its env, replay buffer D (both levels, a ring) and evaluation env."""
    env = EpisodeRecorder(make_env(args.env, env_kwargs=args.env_kwargs))
    eval_env = make_env(args.env, "rgb_array" if args.capture_video else None, args.env_kwargs)
    if args.capture_video:
        check_rendering(eval_env, args.env)
    obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
    if max(args.goal_dims) >= obs_dim:
        fail(f"--goal-dims {list(args.goal_dims)}: {args.env} observes {obs_dim} dims (0..{obs_dim - 1})")
    seed_everything(args.seed, env, eval_env)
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
    learner: Learner, action: np.ndarray, run: RunLog, step: int, shown: int, random_phase: bool, c: int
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


def update(learner: Learner, run: RunLog, args: Args, step: int, shown: int, segment_ended: bool) -> None:
    """hiro.py:467-473: the low level's update and, at a segment's end, the high level's; every --log-every steps
    their statistics checked finite (one host sync) and logged."""
    agent, buffer = learner.agent, learner.buffer
    stats = agent.update_low(buffer.sample_low(args.batch_size))
    if segment_ended:
        stats.update(agent.update_high(buffer.sample_high(args.batch_size)))
    if step % args.log_every == 0:
        stats = to_floats(stats)
        if not all(np.isfinite(v) for v in stats.values()):
            raise FloatingPointError(f"non-finite loss at env step {step}: {stats}")
        stats["charts/SPS"] = step / (time.time() - run.start)
        learner.scalars(run, stats, shown)


def resumed(args: Args, run: RunLog, checkpoints: Checkpoints, learners: list[Learner], offset: int) -> Optional[float]:
    """--resume: the learners as their last checkpoint left them; the run's elapsed seconds, None where it is done."""
    state = checkpoints.load(buffers_of(learners), like=checkpoint_state(learners, 0.0))
    if not run.goes_on(state, args, offset):
        return None
    if state is None:
        print(f"{run.dir} has no checkpoint yet: the run starts again from env step 0", file=sys.stderr)
    else:
        with checkpoints.refusing():
            restore(state, learners, args.env)
    run.extend(state, args)  # only now: a refused restore leaves the run directory as it was
    return 0.0 if state is None else state["elapsed"]


class Progress:
    """The progress bar on stderr (none with --quiet): env steps, steps per second and the last evaluation."""

    def __init__(self, args: Args, total: int, step: int, run: RunLog, every: int):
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
    """hiro.py's loop (train, hiro.py:375-505): random actions and goals for --random-samples steps, then at every
    env step one low-level update and, where a segment ends, one high-level update (hiro.py:467-473); an evaluation
    every --eval-every frames. When each runs is the schedule's (StepSchedule)."""
    torch.set_num_threads(args.torch_threads)
    learners, target_dims = make_learners(args, torch.device(args.device))
    learner = learners[0]
    obs_dim, action_dim = learner.env.observation_space.shape[0], learner.env.action_space.shape[0]
    run = RunLog(args, {"obs_dim": obs_dim, "action_dim": action_dim, "target_dims": target_dims})
    checkpoints, schedule = Checkpoints(run.dir), make_schedule(args)
    offset = schedule.offset  # --frame-budget after-pretraining: the random phase's steps are no frames
    elapsed = resumed(args, run, checkpoints, learners, offset) if args.resume else 0.0
    if elapsed is None:
        return run.dir
    progress, stop, stopped = None, StopRequests(), None  # stopped: (message, exit code) of a run that cannot go on
    finished, step, loop, agent = False, learner.loop.step, learner.loop, learner.agent
    try:
        run.open(max(step - offset, 0), elapsed, env_step=step)
        progress = Progress(args, offset + args.total_timesteps, step, run, 100)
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
                evaluate_learner(learner, run, args, shown, step, target_dims)
            progress.show(step, loop, finished)
            loop.step = step
            run.timing(step, frame, last=finished)
            if not finished and (step % args.checkpoint_every == 0 or stop.signal is not None):
                save_checkpoint(checkpoints, learners, run)
        if finished:
            run.save_model(agent.state_dict(), "model.pt")
            save_checkpoint(checkpoints, learners, run, finished=True)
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
        fail(f"{stopped[0]}; what the run wrote so far is in {run.dir}", code=stopped[1])
    if stop.signal is not None:
        print(
            f"stopped by {stop.signal.name} at env step {step} with a checkpoint; continue with: "
            f"python {os.path.basename(__file__)} --resume {run.dir}",
            file=sys.stderr,
        )
        sys.exit(128 + stop.signal.value)
    return run.dir


# =============================================================================================================
# The harness: what a run does beyond the algorithm. The command line, the envs and the replay of an episode,
# evaluation and video, the run directory and its logs, checkpoints and exact resume, signals. This block is the
# same in spp_ddpg.py, spp_td3.py, spp_sac.py and d3g.py but for the agent's class name and the algorithm's name
# and number (tests/test_harness_sync.py holds them to it): a change here is made in all four.
# =============================================================================================================


# ----------------------------------------------------------------------------- command line
def fail(message: str, code: int = 2) -> NoReturn:
    """Bad input ends the run with one line on stderr, never a traceback."""
    print(f"error: {message}", file=sys.stderr)
    sys.exit(code)


# Flags a resumed run may change: none of them alters what the run computes.
RESUME_MAY_CHANGE = {
    "resume",
    "run_dir",
    "overwrite",
    "quiet",
    "dry_run",
    "track",
    "wandb_project_name",
    "wandb_entity",
}


def parse_cli(argv: list[str], default: Optional[Args] = None) -> Args:
    """tyro's parse, its boxed usage errors turned into one `error:` line."""
    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            return tyro.cli(Args, args=argv, default=default)
    except SystemExit as exit_:
        if not exit_.code:  # --help
            raise
        box = [line.strip().strip("\u2502").strip() for line in captured.getvalue().splitlines()[1:]]
        message = []
        for line in box:  # the message runs from below the title to the box's first rule
            if not line or set(line) <= set("\u2500\u2570\u256f"):
                break
            message.append(line)
        fail(f"{' '.join(message) or 'cannot parse the command line'} (see --help)")


def parse_args(argv: list[str]) -> Args:
    """The command line. With --resume DIR the defaults are DIR's config: a flag left out keeps the run's value,
    and a flag that contradicts it is refused, so a resumed run computes what the uninterrupted one would."""
    resume = next((argv[i + 1] for i, flag in enumerate(argv[:-1]) if flag == "--resume"), None)
    resume = next((flag.split("=", 1)[1] for flag in argv if flag.startswith("--resume=")), resume)
    if resume is None:
        return check_kernels(resolve_args(parse_cli(argv)))
    saved = load_run_args(resume)
    args = resolve_args(parse_cli(argv, default=saved))
    differing = [
        f"--{f.name.replace('_', '-')} (run: {getattr(saved, f.name)}, given: {getattr(args, f.name)})"
        for f in dataclasses.fields(Args)
        if f.name not in RESUME_MAY_CHANGE | {"total_timesteps"} and getattr(args, f.name) != getattr(saved, f.name)
    ]
    if differing:
        fail(f"--resume {resume}: flags contradict the run's config: {', '.join(differing)}")
    if args.total_timesteps != saved.total_timesteps:
        check_extension(resume, saved, args.total_timesteps)
    recorded = recorded_kernel_settings(resume)
    for name, value in (recorded or {}).items():
        if not (value is None or isinstance(value, str)):
            fail(f"--resume {resume}: config.json's machine.kernel_settings.{name} is {value!r}, not a string or null")
    if recorded is not None and recorded != KERNEL_SETTINGS:
        fail(
            f"--resume {resume}: the run computed with the kernel settings {recorded}, this process has "
            f"{KERNEL_SETTINGS} (numpy and torch were loaded before the script could set them, as when train() is "
            f"called from another program): resume it by running {os.path.basename(__file__)} itself"
        )
    return check_kernels(dataclasses.replace(args, resume=resume, run_dir=resume))


def check_kernels(args: Args) -> Args:
    """--portable's pins are set before numpy and torch load, where the script runs as __main__: an importer that
    calls train() has loaded them under its own settings, and the run would compute unpinned while its config.json
    says --portable. The settings in force must be the mode's where it is asked for."""
    if args.portable and KERNEL_SETTINGS != PORTABLE_SETTINGS:
        fail(
            f"--portable: this process computes with the kernel settings {KERNEL_SETTINGS}, not the mode's "
            f"{PORTABLE_SETTINGS} (numpy and torch were loaded before the script could set them, as when train() is "
            f"called from another program): run {os.path.basename(__file__)} itself, or set them before the import"
        )
    return args


def check_extension(run_dir: str, saved: Args, frames: int) -> None:
    """--resume RUN --total-timesteps N carries the run on to N frames, finished or not, and it then writes what a
    run started with N writes (eval.csv, model.pt), so that each budget is a prefix of the next. Of what the planned
    length decides, the buffer is checked here: the presets size it to --total-timesteps, so a run started with N
    would hold N transitions where this one holds its own length (a --buffer-size given at the start stays, as in
    a run started with N and that --buffer-size). A finished run's last evaluation is checked at its checkpoint
    (RunLog.goes_on)."""
    if frames < saved.total_timesteps:
        fail(
            f"--resume {run_dir}: --total-timesteps {frames} is below the run's {saved.total_timesteps}: a run is "
            f"extended, never shortened"
        )
    if saved.buffer_size == saved.total_timesteps:
        fail(
            f"--resume {run_dir}: its buffer is its length ({saved.buffer_size}, the preset's size where "
            f"--buffer-size is not given), and a run started with --total-timesteps {frames} would hold {frames}: "
            f"only a run started with a --buffer-size of its full length extends to the same bytes"
        )


def load_run_args(run_dir: str) -> Args:
    """The resolved Args a run recorded in its config.json."""
    if not os.path.isdir(run_dir):
        fail(f"--resume {run_dir}: no such run directory")
    path = os.path.join(run_dir, "config.json")
    if not os.path.isfile(path):
        fail(f"--resume {run_dir}: no run there (it has no config.json)")
    try:
        with open(path) as f:  # a run from before --portable had nothing pinned
            return Args(**{"portable": False, **json.load(f)["args"]})
    except (OSError, ValueError, KeyError, TypeError) as error:
        fail(f"--resume {run_dir}: config.json is unreadable ({type(error).__name__}: {error})")


# ----------------------------------------------------------------------------- environment and episode replay
def parse_env_kwargs(text: str) -> dict:
    """--env-kwargs: a JSON object of keyword arguments for gym.make, or one line saying what is wrong with it."""
    try:
        kwargs = json.loads(text)
    except ValueError as error:
        fail(f"--env-kwargs {text!r} is not JSON ({error})")
    if not isinstance(kwargs, dict):
        fail(f"--env-kwargs {text!r} is not a JSON object like '{{\"use_contact_forces\": true}}'")
    if "render_mode" in kwargs:
        fail("--env-kwargs cannot set render_mode: the evaluation env renders under --capture-video")
    return kwargs


def make_env(env_id: str, render_mode: Optional[str] = None, env_kwargs: str = "{}") -> gym.Env:
    """gym.make with --env-kwargs, and a one-line error for unknown ids, kwargs the env does not take and spaces SPP
    cannot plan in."""
    kwargs = parse_env_kwargs(env_kwargs)
    try:
        env = gym.make(env_id, **kwargs, **({"render_mode": render_mode} if render_mode else {}))  # not every env
    except (gym.error.Error, ImportError) as error:  # ImportError: an id "module:Env-v0" whose module is missing
        close = difflib.get_close_matches(env_id, list(gym.registry.keys()), n=3, cutoff=0.6)
        hint = f"; close ids: {', '.join(close)}" if close else ""
        fail(f"cannot make env {env_id!r}: {str(error).splitlines()[0]}{hint}")
    except TypeError as error:  # a keyword the env's constructor does not take
        unknown = re.search(r"unexpected keyword argument '(\w+)'", str(error))
        what = f"keyword argument {unknown.group(1)!r}" if unknown else f"--env-kwargs ({error})"
        fail(f"env {env_id!r} does not take the {what} of --env-kwargs {env_kwargs}")
    obs_space, act_space = env.observation_space, env.action_space
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        fail(f"env {env_id!r} has observation space {obs_space}; SPP needs a flat Box")
    if not isinstance(act_space, gym.spaces.Box) or len(act_space.shape) != 1:
        fail(f"env {env_id!r} has action space {act_space}; HIRO needs a flat Box")
    if not (np.isfinite(act_space.low).all() and np.isfinite(act_space.high).all()):
        fail(f"env {env_id!r} has unbounded actions {act_space}; the actor needs finite bounds")
    return env


class EpisodeRecorder(gym.Wrapper):
    """Records what brings the env back to this point of its episode: its RNG state before the episode's reset
    and the actions taken since. A resumed run replays them, which is exact for any env that is deterministic
    given its seed and actions (MuJoCo is) and reaches what a copy of the simulator's arrays would miss: the
    solver's warm start, the time limit's counter, an env's own Python state.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.reset_seed, self.reset_rng = None, None
        self.actions = np.zeros((1024, env.action_space.shape[0]), dtype=np.float64)
        self.single = np.zeros(1024, dtype=bool)  # the action came as float32 (an env may compute in its dtype)
        self.taken = 0

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        if options is not None:
            raise ValueError("EpisodeRecorder replays resets without options only")
        self.reset_seed = seed
        self.reset_rng = None if seed is not None else self.env.unwrapped.np_random.bit_generator.state
        self.taken = 0
        return self.env.reset(seed=seed)

    def step(self, action: np.ndarray):
        if self.taken == len(self.actions):  # a longer episode than any before: double the record
            self.actions = np.concatenate([self.actions, np.zeros_like(self.actions)])
            self.single = np.concatenate([self.single, np.zeros_like(self.single)])
        self.actions[self.taken] = action
        self.single[self.taken] = action.dtype == np.float32
        self.taken += 1
        return self.env.step(action)

    def state(self) -> dict:
        return {
            "reset_seed": self.reset_seed,
            "reset_rng": self.reset_rng,
            "actions": self.actions[: self.taken].copy(),
            "single": self.single[: self.taken].copy(),
        }

    def replay(self, state: dict) -> np.ndarray:
        """Reset as the episode began and take its actions again; the observation reached."""
        if state["reset_seed"] is None:
            self.env.unwrapped.np_random.bit_generator.state = state["reset_rng"]
        obs, _ = self.reset(seed=state["reset_seed"])
        for action, single in zip(state["actions"], state["single"]):
            obs = self.step(action.astype(np.float32) if single else action)[0]
        return obs


def seed_everything(seed: int, env: gym.Env, eval_env: gym.Env) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    env.action_space.seed(seed)
    eval_env.action_space.seed(seed + 1)
    eval_env.reset(seed=seed + 1)  # later evaluation resets continue from this seed's stream


# ----------------------------------------------------------------------------- evaluation and video
class Evaluation(NamedTuple):
    returns: list[float]
    success_rate: Optional[float]  # where the env reports info["success"]
    trajectory: Optional[dict[str, np.ndarray]]  # every step's s_t, planned z_t, s_{t+1} and episode index


def evaluate(
    agent: HIRO, env: gym.Env, episodes: int, trajectories: bool = False, video: Optional[str] = None
) -> Evaluation:
    """The deterministic actor on its own env, `episodes` times; the first episode filmed to `video` (MP4)."""
    returns, successes, steps = [], [], []
    for episode in range(episodes):
        obs, _ = env.reset()
        film = open_video(video, env) if video and episode == 0 else None
        if film is not None:
            film.append_data(env.render())
        done, total, info = False, 0.0, {}
        while not done:
            next_obs, reward, terminated, truncated, info = env.step(agent.act(obs))
            if trajectories:
                steps.append((episode, obs, agent.planned_state(obs), next_obs))
            if film is not None:
                film.append_data(env.render())
            obs, total, done = next_obs, total + float(reward), terminated or truncated
        if film is not None:
            film.close()
        if not np.isfinite(total):
            raise FloatingPointError("non-finite return in evaluation")
        returns.append(total)
        if "success" in info:
            successes.append(float(info["success"]))
    trajectory = None
    if trajectories:
        episode, obs, planned, next_obs = zip(*steps)
        trajectory = {
            "episode": np.array(episode, dtype=np.int64),
            "obs": np.array(obs, dtype=np.float64),
            "targets": np.array(planned, dtype=np.float32),
            "next_obs": np.array(next_obs, dtype=np.float64),
        }
    return Evaluation(returns, float(np.mean(successes)) if successes else None, trajectory)


def open_video(path: str, env: gym.Env):
    """An MP4 writer at the env's frame rate (imageio's ffmpeg); frames go to disk as they come, not to memory."""
    import imageio.v2 as imageio

    os.makedirs(os.path.dirname(path), exist_ok=True)
    return imageio.get_writer(path, fps=env.metadata.get("render_fps", 30), macro_block_size=1)


def check_rendering(env: gym.Env, env_id: str) -> None:
    """--capture-video needs an OpenGL context: say so at the start, not at the first evaluation."""
    try:
        with warnings.catch_warnings():  # GLFW warns on its way to failing: the one line below says it all
            warnings.simplefilter("ignore")
            env.reset(seed=0)  # harmless: seed_everything seeds the evaluation env afresh afterwards
            env.render()
    except Exception as error:  # GLFW, EGL and OSMesa each fail in their own way
        first_line = (str(error).splitlines() or [""])[0]
        fail(
            f"--capture-video: {env_id} cannot render here ({type(error).__name__}: {first_line}); without a display, "
            f"set MUJOCO_GL=egl (or osmesa)"
        )


# ----------------------------------------------------------------------------- run directory and logs
def versions() -> dict:
    import mujoco

    try:
        commit = (
            subprocess.run(
                ["git", "rev-parse", "HEAD"],
                cwd=os.path.dirname(os.path.abspath(__file__)),
                capture_output=True,
                text=True,
                timeout=5,
            ).stdout.strip()
            or None
        )
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "gymnasium": gym.__version__,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "git_commit": commit,
    }


def machine() -> dict:
    """The CPU and the kernels this run computes with: what its low bits depend on (docs/runs.md)."""
    cpu = {}
    with contextlib.suppress(OSError):
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                cpu.setdefault(key.strip(), value.strip())
    build = torch.__config__.show()
    blas = re.search(r"BLAS_INFO=(\w+)", build)
    libraries = [line.strip(" -") for line in build.splitlines() if re.search(r"Math Kernel|OpenBLAS|MKL-DNN", line)]
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

        numpy_dispatch = [name for name in __cpu_dispatch__ if __cpu_features__.get(name)]
    except ImportError:
        numpy_dispatch = None
    return {
        "cpu": cpu.get("model name") or platform.processor() or platform.machine(),
        "cpu_flags": cpu.get("flags") or cpu.get("Features"),  # x86 / arm
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "blas": blas.group(1) if blas else None,
        "blas_libraries": libraries,  # torch's BLAS and oneDNN with their versions, as torch was built
        "numpy_dispatch": numpy_dispatch,
        "portable": KERNEL_SETTINGS == PORTABLE_SETTINGS,
        "kernel_settings": KERNEL_SETTINGS,  # the variables the mode pins, as this run had them (None: unset)
    }


def note_machine_change(run_dir: str) -> None:
    """A resume on another machine (a requeue to another node) says in one line whether its bytes can still be the
    uninterrupted run's: they can where the run is portable and the packages are the same."""
    with contextlib.suppress(OSError, ValueError, KeyError, TypeError, AttributeError):
        with open(os.path.join(run_dir, "config.json")) as f:
            config = json.load(f)
        then, now = config["machine"], machine()
        before, after = config["versions"], versions()
        same_cpu = all(then[k] == now[k] for k in ("cpu", "cpu_flags", "torch_cpu_capability", "blas_libraries"))
        packages = [f"{k} {before.get(k)} -> {v}" for k, v in after.items() if k != "git_commit" and before.get(k) != v]
        if same_cpu and not packages:
            return
        where = (
            f"this resume runs on {now['cpu']} ({now['torch_cpu_capability']}), "
            f"the run began on {then['cpu']} ({then['torch_cpu_capability']})"
        )
        if packages:
            verdict = f"with other packages ({', '.join(packages)}) its bytes may differ from an uninterrupted run's"
        elif then["portable"] and "avx2" in (now["cpu_flags"] or "").split():
            verdict = "the run is portable, so its bytes can still equal an uninterrupted run's"
        elif then["portable"]:
            verdict = "this CPU lacks AVX2, which the portable mode's kernels need: its bytes may differ from here on"
        else:
            verdict = "the run is not portable (no --portable), so its bytes may differ from an uninterrupted run's"
        print(f"note: {where}: {verdict}", file=sys.stderr)


class RunLog:
    """runs/<name>/: config.json, TensorBoard scalars, eval.csv (flushed per evaluation), checkpoint/ and model.pt.

    eval.csv holds only what the seed determines (TensorBoard's events carry the wall time), so a resumed run
    and an uninterrupted one compare byte for byte.
    """

    EVAL_HEADER = ["env_step", "return_mean", "return_std", "success_rate"]
    # timing.csv: what the frames cost, a row every TIMING_EVERY frames and at the run's last. wall_s counts from the
    # start, across resumes (a resumed run's clock goes on from its checkpoint's); cpu_s is this process's CPU time
    # since the row before (empty where that row came from another process), load1 the 1-minute load average: a
    # window whose cpu_s is below its wall time ran beside other work.
    TIMING_HEADER = ["env_step", "frame", "wall_s", "cpu_s", "load1"]
    TIMING_EVERY = 25_000
    RUN_FILES = [
        "config.json",
        "eval*.csv",
        "timing.csv",
        "model*.pt",
        "checkpoint",
        "trajectories",
        "videos",
        "events.out.tfevents.*",
        "wandb",
        "wandb_id",
    ]

    def __init__(self, args: Args, extra: dict):
        env_name = args.env.replace("/", "_").replace(":", "_")
        self.dir = args.run_dir or os.path.join("runs", f"{env_name}__{args.exp_name}__{args.seed}__{int(time.time())}")
        self.resumed, self.writer, self.eval_files, self.eval_csvs = args.resume is not None, None, {}, {}
        self.timing_file = None
        self.track, self.wandb = (args.wandb_project_name, args.wandb_entity) if args.track else None, None
        if self.resumed:
            self.lock = DirLock(self.dir)
            note_machine_change(self.dir)
        else:
            self.claim(args, extra)

    def claim(self, args: Args, extra: dict) -> None:
        """A new run's directory: refused where an earlier run left its files, unless --overwrite says replace them.
        Other files (a launcher's log, say) are left alone."""
        try:
            os.makedirs(self.dir, exist_ok=True)
        except OSError as error:
            fail(f"cannot write the run directory {self.dir}: {error.strerror}")
        self.lock = DirLock(self.dir)  # before anything in it is looked at or replaced
        here = glob.escape(self.dir)
        earlier = sorted(p for pattern in self.RUN_FILES for p in glob.glob(os.path.join(here, pattern)))
        if earlier and not args.overwrite:
            names = dict.fromkeys(
                "events.out.tfevents.*" if ".tfevents." in p else os.path.basename(p) for p in earlier
            )
            fail(
                f"run directory {self.dir} already holds a run ({', '.join(names)}); "
                f"continue it with --resume {self.dir} or replace it with --overwrite"
            )
        try:
            for path in earlier:
                shutil.rmtree(path) if os.path.isdir(path) else os.remove(path)
            config = {"args": dataclasses.asdict(args), **extra, "versions": versions(), "machine": machine()}
            # atomically: a run killed while writing it must leave no half a config for --resume to trip on
            text = json.dumps(config, indent=2).encode()
            write_atomically(os.path.join(self.dir, "config.json"), lambda f: f.write(text))
        except OSError as error:
            fail(f"cannot write the run directory {self.dir}: {error.strerror}")

    def goes_on(self, state: Optional[dict], args: Args, offset: int) -> bool:
        """At a resume, before anything is restored: whether the run trains on. A finished run does where
        --total-timesteps asks for more frames (check_extension checked the buffer); its last evaluation, at the
        frame it ended on, must be one a run started with the new length makes on its own schedule too. Only checks:
        the run directory changes in extend(), once the checkpoint is restored, so a refusal leaves the run as it
        was."""
        here = glob.escape(self.dir)
        if state is None and any(glob.glob(os.path.join(here, name)) for name in ("FINISHED", "model*.pt")):
            # a finished run copied without its checkpoint (results/ keeps none): training it again from step 0
            # would rewrite its eval.csv
            fail(
                f"--resume {self.dir}: the run finished, and its checkpoint/ is not here (it stays on the machine "
                f"that ran it): there is nothing to carry on from"
            )
        if state is not None and state["finished"]:
            frame = state["step"] - offset
            if frame >= args.total_timesteps:
                print(f"the run in {self.dir} finished at env step {state['step']}; nothing to resume")
                return False
            if getattr(args, "schedule", "steps") == "episodes":  # evaluated at the epoch that ended the run
                epochs = max(learner["loop"]["epochs"] for learner in state["learners"].values())
                on_schedule = (epochs - 1) % (args.eval_every // args.normalize_every) == 0
            else:
                on_schedule = frame % args.eval_every == 0
            if not on_schedule:
                fail(
                    f"--resume {self.dir}: the run ended with an evaluation at frame {frame}, off the --eval-every "
                    f"{args.eval_every} schedule, which a run started with --total-timesteps {args.total_timesteps} "
                    f"does not make (it draws on the evaluation env's random stream): it cannot be extended to the "
                    f"same bytes"
                )
        return True

    def extend(self, state: Optional[dict], args: Args) -> None:
        """After goes_on() and a restore that succeeded: the new length goes into config.json, then model*.pt and
        benchmark.py's FINISHED marker of a finished run go (the run is unfinished). In that order, so a kill in
        between leaves a run that says its new length and still holds the old end's files, which the next resume
        removes, never one at its old length without its model.pt."""
        path = os.path.join(self.dir, "config.json")
        with open(path) as f:
            config = json.load(f)
        if config["args"]["total_timesteps"] != args.total_timesteps:
            extended = {"from": config["args"]["total_timesteps"], "to": args.total_timesteps}
            config["args"]["total_timesteps"] = args.total_timesteps
            config["extended"] = [*config.get("extended", []), extended]
            text = json.dumps(config, indent=2).encode()
            write_atomically(path, lambda f: f.write(text))
        if state is not None and state["finished"]:
            for name in ["FINISHED", *(os.path.basename(p) for p in glob.glob(os.path.join(self.dir, "model*.pt")))]:
                with contextlib.suppress(FileNotFoundError):
                    os.remove(os.path.join(self.dir, name))

    def open(
        self, step: int, elapsed: float, evals: tuple[str, ...] = ("eval",), env_step: Optional[int] = None
    ) -> None:
        """Start the logs, or continue them at a checkpoint's step: each eval file keeps its rows up to `step` (and
        timing.csv up to `env_step`, the same where no pre-training comes before the frames), and TensorBoard drops
        the events a killed run logged after it."""
        from torch.utils.tensorboard import SummaryWriter

        env_step = step if env_step is None else env_step
        path, rows = os.path.join(self.dir, "timing.csv"), []
        if self.resumed and os.path.exists(path):
            with open(path, newline="") as f:
                rows = [r for r in list(csv.reader(f))[1:] if r and r[0].isdigit() and int(r[0]) <= env_step]
        write_atomically(path, lambda f: f.write(csv_text([self.TIMING_HEADER, *rows]).encode()))
        self.timing_file, self.timed, self.cpu_at = open(path, "a", newline=""), env_step, None
        for name in evals:
            path, rows = os.path.join(self.dir, f"{name}.csv"), []
            if self.resumed and os.path.exists(path):
                with open(path, newline="") as f:
                    rows = [r for r in list(csv.reader(f))[1:] if r and r[0].isdigit() and int(r[0]) <= step]
            write_atomically(path, lambda f: f.write(csv_text([self.EVAL_HEADER, *rows]).encode()))
            self.eval_files[name] = open(path, "a", newline="")
            self.eval_csvs[name] = csv.writer(self.eval_files[name])
        self.writer = SummaryWriter(self.dir, purge_step=step + 1 if self.resumed else None)
        if self.track:
            self.wandb = start_wandb(self.dir, *self.track)
        if not self.resumed:
            with open(os.path.join(self.dir, "config.json")) as f:
                args = json.load(f)["args"]
            table = "\n".join(f"|{k}|{v}|" for k, v in args.items())
            self.writer.add_text("hyperparameters", f"|param|value|\n|-|-|\n{table}")
        self.start = time.time() - elapsed
        if not rows:
            self.timing_row(env_step, step)

    def timing(self, env_step: int, frame: int, last: bool = False) -> None:
        """Called at every env step: timing.csv's rows at frame 0 (after any pre-training), at each multiple of
        TIMING_EVERY frames and at the run's last step. It reads clocks only, so eval.csv and model.pt are as
        without it."""
        if env_step > self.timed and (last or frame >= 0 and frame % self.TIMING_EVERY == 0):
            self.timing_row(env_step, max(frame, 0))

    def timing_row(self, env_step: int, frame: int) -> None:
        cpu, load = time.process_time(), f"{os.getloadavg()[0]:.2f}" if hasattr(os, "getloadavg") else ""
        window = "" if self.cpu_at is None else f"{cpu - self.cpu_at:.1f}"
        self.timing_file.write(csv_text([[env_step, frame, f"{time.time() - self.start:.1f}", window, load]]))
        self.timing_file.flush()
        self.timed, self.cpu_at = env_step, cpu

    def scalars(self, values: dict[str, float], step: int) -> None:
        for name, value in values.items():
            self.writer.add_scalar(name, value, step)
        if self.wandb is not None:
            self.wandb.log(values, step=step)

    def eval_row(self, step: int, returns: list[float], success_rate: Optional[float], name: str = "eval") -> None:
        row = [step, float(np.mean(returns)), float(np.std(returns)), "" if success_rate is None else success_rate]
        self.eval_csvs[name].writerow(row)
        self.eval_files[name].flush()
        if self.wandb is not None:  # the row as eval.csv has it; the summary keeps the last one
            self.wandb.log(
                {f"{name}/{column}": value for column, value in zip(self.EVAL_HEADER[1:], row[1:])}, step=step
            )

    def attach_video(self, path: str, step: int, files: str = "") -> None:
        if self.wandb is not None and os.path.exists(path):
            import wandb

            self.wandb.log({f"videos{files}": wandb.Video(path, format="mp4")}, step=step)

    def save_trajectory(
        self, step: int, trajectory: dict[str, np.ndarray], target_dims: list[int], files: str = ""
    ) -> None:
        os.makedirs(os.path.join(self.dir, "trajectories"), exist_ok=True)
        path = os.path.join(self.dir, "trajectories", f"step_{step:09d}{files}.npz")
        write_atomically(path, lambda f: np.savez(f, target_dims=np.array(target_dims, dtype=np.int64), **trajectory))

    def video_path(self, step: int, files: str = "") -> str:
        return os.path.join(self.dir, "videos", f"step_{step:09d}{files}.mp4")

    def save_model(self, model: dict, name: str = "model.pt") -> None:
        write_atomically(os.path.join(self.dir, name), lambda f: torch.save(model, f))

    def close(self) -> None:
        with contextlib.suppress(OSError):  # a full disk must not hide the error that stopped the run
            if self.writer is not None:
                self.writer.close()
            for f in [*self.eval_files.values(), *([self.timing_file] if self.timing_file else [])]:
                f.close()
        if self.wandb is not None:
            with contextlib.suppress(Exception):  # nor may wandb's upload: the run's own files are written
                self.wandb.finish()
        self.lock.release()


def start_wandb(run_dir: str, project: str, entity: Optional[str]):
    """--track: a wandb run of the TensorBoard scalars, the eval rows, the config and the videos. Its id is kept in
    run_dir/wandb_id, so a resumed run goes on in the same wandb run. wandb is imported only here."""
    try:
        import wandb
    except ImportError:
        fail("--track needs wandb (pip install wandb)", code=1)
    id_path = os.path.join(run_dir, "wandb_id")
    if os.path.exists(id_path):
        with open(id_path) as f:
            run_id = f.read().strip()
    else:
        run_id = os.urandom(4).hex()  # wandb ids: lowercase letters and digits
        write_atomically(id_path, lambda f: f.write(run_id.encode()))
    with open(os.path.join(run_dir, "config.json")) as f:
        saved = json.load(f)
    config = {**saved["args"], **{k: v for k, v in saved.items() if k != "args"}}  # the resolved Args, versions
    try:
        return wandb.init(
            project=project,
            entity=entity,
            id=run_id,
            resume="allow",
            name=os.path.basename(os.path.abspath(run_dir)),
            dir=run_dir,
            config=config,
        )
    except Exception as error:  # no login, no network: say so in one line; the run directory is kept
        fail(f"--track: wandb did not start ({type(error).__name__}: {str(error).splitlines()[0]})", code=1)


class DirLock:
    """An flock on the run directory itself, held for the run's lifetime: a second process on the same directory
    (a resume while the run goes on, two launches by hand) refuses in one line before it reads or writes anything
    there. The kernel releases it when the process ends, however it ends, so a killed run's resume takes it."""

    def __init__(self, path: str):
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            holder = lock_holder(path)
            fail(
                f"run directory {path} is in use by another run "
                f"({f'pid {holder}' if holder else 'it holds the lock'}); "
                f"wait for it to end, or stop it (SIGTERM: it checkpoints and exits)",
                code=1,
            )
        self.release = weakref.finalize(self, os.close, fd)  # also when a run ends by an exception


def lock_holder(path: str) -> Optional[int]:
    """The pid that holds an flock on `path`, from Linux's /proc/locks; None where that cannot be told."""
    try:
        st = os.stat(path)
        inode = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
        with open("/proc/locks") as f:
            for fields in map(str.split, f):
                if "FLOCK" in fields and inode in fields:
                    return int(fields[fields.index(inode) - 1])
    except (OSError, ValueError):
        pass
    return None


def csv_text(rows: list[list]) -> str:
    text = io.StringIO()
    csv.writer(text).writerows(rows)
    return text.getvalue()


def write_atomically(path: str, write) -> None:
    """Write to a temporary name, flush it to disk, then rename: `path` is the old file or the new, never half."""
    temporary = path + ".tmp"
    with open(temporary, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(temporary, path)


# ----------------------------------------------------------------------------- checkpoints and exact resume
# state.pt holds tensors and plain values only, read back with torch.load(weights_only=True): a checkpoint from
# anywhere (a shared folder, a download) cannot run code on the machine that resumes it. The format names the
# algorithm, so that another script's checkpoint, or an older format, is refused by name.
CHECKPOINT_FORMAT = {"algorithm": os.path.splitext(os.path.basename(__file__))[0], "version": 4}


class BadCheckpoint(ValueError):
    """A checkpoint that is not what this script writes, with the first entry that differs."""


def to_plain(value):
    """The checkpoint's form of `value`: numpy arrays (the obs, numpy's RNG state, the episode's actions) become
    tagged tensors, so that torch.load(weights_only=True) can read everything back."""
    if isinstance(value, np.ndarray):
        return {"numpy": torch.from_numpy(np.array(value, copy=True))}
    if isinstance(value, dict):
        return {key: to_plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(to_plain(item) for item in value)
    return value


def from_plain(value):
    if isinstance(value, dict):
        if value.keys() == {"numpy"} and isinstance(value["numpy"], torch.Tensor):
            return value["numpy"].numpy()
        return {key: from_plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(from_plain(item) for item in value)
    return value


def check_like(value, like, where: str, any_rows: bool = False) -> None:
    """Raise BadCheckpoint at the first entry of `value` (loaded) that differs in kind from `like` (what this run
    would save): dict keys, tensor and array dtypes and shapes (any length along dim 0 where `like` has none, or
    with any_rows), tuple lengths, the types of numbers and strings. A list may have any length, each item like
    like's first; None on either side stands for an entry that is sometimes empty (a seed, a state not yet set)."""
    if like is None or value is None:
        return
    if isinstance(like, dict):
        if not isinstance(value, dict):
            raise BadCheckpoint(f"{where} is a {type(value).__name__}, not a dict")
        if like and value.keys() != like.keys():
            odd = sorted(map(str, like.keys() - value.keys())) or sorted(map(str, value.keys() - like.keys()))
            raise BadCheckpoint(
                f"{where} {'lacks' if like.keys() - value.keys() else 'has an unknown'} entry {odd[0]!r}"
            )
        for key in like:
            check_like(value[key], like[key], f"{where}.{key}", any_rows)
    elif isinstance(like, (torch.Tensor, np.ndarray)):
        if type(value) is not type(like):
            raise BadCheckpoint(f"{where} is a {type(value).__name__}, not a {type(like).__name__}")
        rows = any_rows or (like.ndim > 0 and like.shape[0] == 0)
        shape, expected = tuple(value.shape), tuple(like.shape)
        if value.dtype != like.dtype or len(shape) != len(expected) or shape[rows:] != expected[rows:]:
            raise BadCheckpoint(f"{where} is {value.dtype} {list(shape)}, not {like.dtype} {list(expected)}")
    elif isinstance(like, tuple):
        if not isinstance(value, tuple) or len(value) != len(like):
            raise BadCheckpoint(f"{where} is not a tuple of {len(like)}")
        for i, (item, template) in enumerate(zip(value, like)):
            check_like(item, template, f"{where}[{i}]", any_rows)
    elif isinstance(like, list):
        if not isinstance(value, list):
            raise BadCheckpoint(f"{where} is a {type(value).__name__}, not a list")
        for i, item in enumerate(value if like else []):
            check_like(item, like[0], f"{where}[{i}]", any_rows)
    elif type(value) is not type(like) and not (type(like) is float and type(value) is int):
        raise BadCheckpoint(f"{where} is a {type(value).__name__}, not a {type(like).__name__}")


def check_moments(optimizer: torch.optim.Optimizer, saved: dict, where: str) -> None:
    """An optimiser's saved moments must have their parameters' shapes and dtypes: torch would cast or fail later."""
    params = [p for group in optimizer.param_groups for p in group["params"]]
    for index, moments in saved["state"].items():
        if not (isinstance(index, int) and 0 <= index < len(params) and isinstance(moments, dict)):
            raise BadCheckpoint(f"{where}.state has an entry {index!r} for no parameter")
        for key, moment in moments.items():
            p = params[index]
            if (
                not isinstance(moment, torch.Tensor)
                or moment.ndim
                and (moment.shape != p.shape or moment.dtype != p.dtype)
            ):
                raise BadCheckpoint(
                    f"{where}.state.{index}.{key} does not match its parameter {p.dtype} {list(p.shape)}"
                )


class Checkpoints:
    """run_dir/checkpoint/: state.pt (everything but the replay buffers' rows) and the rows in chunks, buffer/*.npz.

    A checkpoint writes only the rows stored since the one before, so its cost does not grow with the buffer;
    state.pt names the chunks that rebuild each buffer, oldest first. Files are written atomically and state.pt
    last, so a crash at any moment leaves the previous checkpoint whole. Loading trusts nothing in them: state.pt
    is read with weights_only=True and checked against what this run would save, each chunk against the buffer's
    rows (np.load without pickles), and any difference is refused in one line before the run directory changes.
    """

    def __init__(self, run_dir: str):
        self.dir = os.path.join(run_dir, "checkpoint")
        self.state_path, self.chunk_dir = os.path.join(self.dir, "state.pt"), os.path.join(self.dir, "buffer")
        self.chunks: dict[str, list[tuple[str, int]]] = {}  # per buffer: (file, transitions stored when written)
        self.saved_added: dict[str, int] = {}
        self.step = 0

    def save(self, state: dict, buffers: dict[str, ReplayBuffer]) -> None:
        os.makedirs(self.chunk_dir, exist_ok=True)
        for name, buffer in buffers.items():
            chunks, saved = self.chunks.setdefault(name, []), self.saved_added.get(name, 0)
            if buffer.added > saved or not chunks:
                chunk = buffer.rows_since(saved)
                file = f"{name}-{int(chunk['first']):012d}-{buffer.added:012d}.npz"
                write_atomically(os.path.join(self.chunk_dir, file), lambda f: np.savez(f, **chunk))
                chunks.append((file, buffer.added))
            # a chunk whose every row has been written again since is needed no more
            self.chunks[name] = [(file, added) for file, added in chunks if buffer.added - added <= buffer.slots]
        counters = {name: buffer.counters() for name, buffer in buffers.items()}
        payload = to_plain({"format": CHECKPOINT_FORMAT, **state, "buffers": counters, "chunks": self.chunks})
        write_atomically(self.state_path, lambda f: torch.save(payload, f))
        directory = os.open(self.dir, os.O_RDONLY)
        try:  # the renames themselves reach the disk
            os.fsync(directory)
        finally:
            os.close(directory)
        self.step, self.saved_added = state["step"], {name: b.added for name, b in buffers.items()}
        needed = {file for chunks in self.chunks.values() for file, _ in chunks}
        for file in set(os.listdir(self.chunk_dir)) - needed:  # replaced chunks, and those of a killed write
            os.remove(os.path.join(self.chunk_dir, file))

    def load(self, buffers: dict[str, ReplayBuffer], like: Optional[dict] = None) -> Optional[dict]:
        """The last checkpoint's state, its rows written into `buffers`; None where there is none yet. like: the
        state this run would save now (what save() is given), which the loaded one must match entry for entry
        (without it, as analysis/ reads a buffer, only the buffers' part is checked)."""
        if not os.path.exists(self.state_path):
            return None
        try:
            plain = torch.load(self.state_path, map_location="cpu", weights_only=True)
        except Exception as error:  # a truncated or foreign file fails in many ways, all of them the same to a user
            if isinstance(error, pickle.UnpicklingError) and zipfile.is_zipfile(self.state_path):  # torch.save's
                fail(
                    f"checkpoint {self.state_path} holds objects beyond tensors and plain values (a checkpoint of "
                    f"an older version of this script, or not one it wrote); nothing in it was run. Start the run "
                    f"again with --overwrite",
                    code=1,
                )
            fail(
                f"checkpoint {self.state_path} is unreadable ({type(error).__name__}: {first_line(error)}); start "
                f"the run again with --overwrite",
                code=1,
            )
        rows_like = {name: buffer.rows_since(buffer.added) for name, buffer in buffers.items()}
        with self.refusing():
            written = plain.get("format") if isinstance(plain, dict) else None
            if written != CHECKPOINT_FORMAT:
                raise BadCheckpoint(
                    f"its format is {written!r}, not {CHECKPOINT_FORMAT!r}: another script's "
                    f"checkpoint, or another version's"
                )
            template = {
                "format": CHECKPOINT_FORMAT,
                **(like or {}),
                "buffers": {name: buffer.counters() for name, buffer in buffers.items()},
                "chunks": {name: [] for name in buffers},
            }
            if like is None:  # a reader of some of the buffers (analysis/): their entries alone

                def only(part):
                    return {name: part.get(name) for name in buffers} if isinstance(part, dict) else part

                plain = {
                    "format": written,
                    "buffers": only(plain.get("buffers")),
                    "chunks": only(plain.get("chunks")),
                    "step": plain.get("step"),
                }
                template["step"] = 0
            check_like(plain, to_plain(template), "state")
            state = from_plain(plain)
            for name, buffer in buffers.items():
                counters = state["buffers"][name]
                if not (
                    0 <= counters["ptr"] < buffer.slots
                    and 0 <= counters["size"] <= min(buffer.slots, counters["added"])
                    and all(0 <= i < counters["finals_rows"] for i in counters["free_finals"])
                ):
                    raise BadCheckpoint(
                        f"state.buffers.{name} does not fit a buffer of {buffer.slots} rows: {counters}"
                    )
                buffer.load_counters(counters)
                for entry in state["chunks"][name]:
                    if not (
                        isinstance(entry, tuple)
                        and len(entry) == 2
                        and isinstance(entry[0], str)
                        and re.fullmatch(rf"{re.escape(name)}-\d{{12}}-\d{{12}}\.npz", entry[0])
                    ):
                        raise BadCheckpoint(f"state.chunks.{name} names {entry!r}, not a chunk file of its own")
                    with np.load(os.path.join(self.chunk_dir, entry[0]), allow_pickle=False) as chunk:
                        rows = dict(chunk)
                    check_like(rows, rows_like[name], f"chunk {entry[0]}", any_rows=True)
                    buffer.write_rows(rows)
            self.chunks, self.step = state["chunks"], state["step"]
        self.saved_added = {name: buffer.added for name, buffer in buffers.items()}
        return state

    @contextlib.contextmanager
    def refusing(self) -> Iterator[None]:
        """Any error while a loaded checkpoint is checked or put back (restore()) refuses it in one line: a foreign,
        crafted or damaged checkpoint, caught before the run directory changes."""
        try:
            yield
        except Exception as error:
            fail(
                f"checkpoint {self.state_path} is not one this version of {os.path.basename(__file__)} resumes "
                f"({type(error).__name__}: {first_line(error)}); start the run again with --overwrite",
                code=1,
            )


def first_line(error: BaseException) -> str:
    return (str(error).splitlines() or [""])[0]


def rng_states(envs: list[gym.Env], eval_envs: list[gym.Env]) -> dict:
    """Every random stream the run draws from; a training env's own comes back with its episode's replay."""
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_initialized() else None,
        "action_spaces": [env.action_space.np_random.bit_generator.state for env in envs + eval_envs],
        "eval_envs": [env.unwrapped.np_random.bit_generator.state for env in eval_envs],
    }


def set_rng_states(states: dict, envs: list[gym.Env], eval_envs: list[gym.Env]) -> None:
    random.setstate(states["python"])
    np.random.set_state(states["numpy"])
    torch.set_rng_state(states["torch"])
    if states["cuda"] is not None:
        torch.cuda.set_rng_state_all(states["cuda"])
    for env, state in zip(envs + eval_envs, states["action_spaces"], strict=True):
        env.action_space.np_random.bit_generator.state = state
    for env, state in zip(eval_envs, states["eval_envs"], strict=True):
        env.unwrapped.np_random.bit_generator.state = state


def agent_state(agent) -> dict:
    """What a resume brings back of the agent, found by type over its attributes, so that a network, optimiser or
    learnable tensor added to the agent is checkpointed without being named anywhere: the state_dict of every
    module, optimiser and other object that has one (the normaliser), every tensor that requires grad (lambda's p,
    SAC's log alpha), every int counter (TD3's critic steps). Constants and scratch tensors the constructor
    rebuilds. (model.pt, the networks a user loads, is the agent's own state_dict().)"""
    state = {"modules": {}, "optimizers": {}, "tensors": {}, "counters": {}}
    for name, value in vars(agent).items():
        if isinstance(value, torch.optim.Optimizer):
            state["optimizers"][name] = value.state_dict()
        elif isinstance(value, nn.Module) or hasattr(value, "load_state_dict"):
            state["modules"][name] = value.state_dict()
        elif isinstance(value, torch.Tensor) and value.requires_grad:
            state["tensors"][name] = value.detach().cpu().clone()
        elif type(value) is int:
            state["counters"][name] = value
    return state


@torch.no_grad()
def load_agent_state(agent, state: dict) -> None:
    """Put agent_state() back (its names were checked against this agent's own by Checkpoints.load)."""
    for name, value in state["modules"].items():
        getattr(agent, name).load_state_dict(value)
    for name, value in state["tensors"].items():
        getattr(agent, name).copy_(value)  # in place: the optimiser holds this tensor
    for name, value in state["optimizers"].items():
        check_moments(getattr(agent, name), value, f"state.agent.optimizers.{name}")
        getattr(agent, name).load_state_dict(value)
    for name, value in state["counters"].items():
        setattr(agent, name, value)


def buffers_of(learners: list) -> dict:
    """The replay buffers a checkpoint saves, by name: "replay" for a run's one, else each collector's name."""
    collectors = [learner for learner in learners if learner.env is not None]
    return {("replay" if len(collectors) == 1 else learner.name): learner.buffer for learner in collectors}


def checkpoint_state(learners: list, elapsed: float, finished: bool = False) -> dict:
    """What a checkpoint holds besides the buffers; at a resume, what the loaded one is checked against."""
    collectors = [learner for learner in learners if learner.env is not None]
    saved = {
        learner.name: {
            "agent": agent_state(learner.agent),
            "loop": dataclasses.asdict(learner.loop),
            "obs": learner.obs,
            "episode": learner.env.state() if learner.env is not None else None,
        }
        for learner in learners
    }
    return {
        "step": learners[0].loop.step,
        "finished": finished,
        "elapsed": elapsed,
        "learners": saved,
        "rng": rng_states([learner.env for learner in collectors], [learner.eval_env for learner in learners]),
    }


def save_checkpoint(checkpoints: Checkpoints, learners: list, run: RunLog, finished: bool = False) -> None:
    checkpoints.save(checkpoint_state(learners, time.time() - run.start, finished), buffers_of(learners))


def restore(state: dict, learners: list, env_id: str) -> None:
    """Bring agents, envs and random streams back to the checkpoint (the buffers are back already)."""
    for learner in learners:
        saved = state["learners"][learner.name]
        load_agent_state(learner.agent, saved["agent"])
        learner.loop = Loop(**saved["loop"])
        if learner.env is not None:
            learner.obs = learner.env.replay(saved["episode"])
            if not np.array_equal(learner.obs, saved["obs"]):
                fail(
                    f"replaying the episode's {len(saved['episode']['actions'])} actions did not bring {env_id} "
                    f"back to its checkpointed state: the env is not deterministic given its seed and actions, so "
                    f"it cannot resume exactly",
                    code=1,
                )
    collectors = [learner for learner in learners if learner.env is not None]
    set_rng_states(state["rng"], [learner.env for learner in collectors], [learner.eval_env for learner in learners])


# ----------------------------------------------------------------------------- signals
class StopRequests:
    """SIGTERM, SIGUSR1 (what SLURM sends before it preempts a job) and Ctrl-C ask the run to stop after the
    current env step with a checkpoint, rather than die mid-write. A second Ctrl-C stops at once."""

    SIGNALS = (signal.SIGTERM, signal.SIGUSR1, signal.SIGINT)

    def __init__(self):
        self.signal: Optional[signal.Signals] = None
        self.previous = {}
        with contextlib.suppress(ValueError):  # signal handlers can only be set from the main thread
            self.previous = {sig: signal.signal(sig, self.handle) for sig in self.SIGNALS}
        if self.previous:
            self.watch_launcher()

    def watch_launcher(self) -> None:
        """benchmark.py's local launchers give their pid in SPP_LAUNCHER_PID: the kernel then sends this run SIGTERM
        when that process dies, even by SIGKILL (Linux's parent-death signal), and the run checkpoints and exits as
        on any SIGTERM rather than train on with no one to report to."""
        launcher = os.environ.get("SPP_LAUNCHER_PID", "")
        if not launcher.isdigit() or not sys.platform.startswith("linux"):
            return
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # 1: PR_SET_PDEATHSIG
        if os.getppid() != int(launcher):  # it died before the request was made
            self.signal = signal.SIGTERM

    def handle(self, signum: int, frame) -> None:
        if signum == signal.SIGINT and self.signal == signal.SIGINT:
            raise KeyboardInterrupt
        self.signal = signal.Signals(signum)

    def restore(self) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    args = parse_args(sys.argv[1:])
    validate(args)
    if args.dry_run:
        print(json.dumps(dataclasses.asdict(args), indent=2))
        sys.exit(0)
    run_dir = train(args)
    if not args.quiet:
        print(f"run written to {run_dir}")
