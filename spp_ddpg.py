"""SPP-DDPG: State Planning Policy DDPG (Algorithm 1 of the SPP-RL paper), in one file.

The actor does not output an action: it plans the next state z = pi(s), in a
normalised target space u in [-1, 1]. A learned inverse-dynamics control model
CM(s, z) turns the plan into the action, and a Lagrange multiplier lambda keeps
the plans reachable, E||s' - z||^2 <= d (eq. 1b). `--vanilla` runs plain DDPG with
the same schedule, buffer, evaluation and logs, so the two compare run for run.

    python spp_ddpg.py --env Ant-v4             # SPP-DDPG, Table 2
    python spp_ddpg.py --env Ant-v4 --vanilla   # DDPG, Table 2 with exploration noise 0.1

Where to change what (the algorithm, top to bottom; the run's bookkeeping is harness.py's):
- the constraint, eq. (1b): `TargetNormalizer.consistency_distance` (a mean over the planned dims, weighted by
  `dim_weights` from `update_map`, of the squared distance) and, in `SPPDDPG.update_actor_and_lambda`, the
  Lagrangian actor loss (eq. 6) and lambda's dual step, each with its own `- d`; lambda = softplus(p) is made
  in `SPPDDPG.__init__`. d (`--consistency-threshold`, its presets) is a bound on the squared distance;
- the control model (CM): `ControlModel` (the network), `SPPDDPG.update_cm` (its loss), `train_cm` and
  `pretrain_cm` (when it learns);
- the actor: `Actor`; the plan's normalisation: `TargetNormalizer`, `planning_target_dims`;
- the critics: `QNetwork` and `SPPDDPG.td_target`, `SPPDDPG.update_critics`;
- the schedule (random phase, updates, evaluations, the authors' epochs): its conditions are in `train`, the main
  loop, which reads as Alg. 1 line by line, and the epoch's end in `end_of_step`;
- a new network, optimiser or learnable tensor on the agent: an attribute of `SPPDDPG` is checkpointed and
  restored on resume by its type (`harness.agent_state`); model.pt holds what `SPPDDPG.state_dict` names;
- hyperparameters: `Args` (each field's help names its table), the presets below it, `validate`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from typing import Annotated, Iterable, Literal, Optional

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
    """SPP-DDPG (Algorithm 1) and, with --vanilla, plain DDPG on the same schedule.

    Fields marked "preset" are filled from the paper's table unless given on the
    command line. The paper tuned SPP-DDPG on MuJoCo only: Table 2 is its one table,
    and every env gets it.
    """

    # --- experiment
    env: str = "Ant-v4"
    """gymnasium env id (Box observation and action spaces); importing envs/ registers AntPush-v0 and the safety
    tasks"""
    env_kwargs: str = "{}"
    """keyword arguments for gym.make of the training and the evaluation env, a JSON object: e.g. '{"frame_skip": 10}'
    or, on Ant-v4, '{"use_contact_forces": true}' (recorded in config.json, kept by --resume)"""
    total_timesteps: Annotated[int, harness.POSITIVE] = 1_000_000
    """env steps in all, the random phase included (the paper: 1M to 3M)"""
    vanilla: bool = False
    """run plain DDPG instead of SPP-DDPG (Table 2: "DDPG used the same hyperparameters, except exploration noise")"""
    preset: Literal["auto", "mujoco"] = "auto"
    """hyperparameter table: Table 2 (MuJoCo), the only one the paper gives for SPP-DDPG"""
    protocol: Literal["paper", "authors"] = "paper"
    """paper: the algorithm as the paper's text gives it; authors: as the authors' code and yaml configs ran it (github
    MIMUW-RL/spp-rl at 939f56b), every switch of "the authors' code" below at their value unless given on the command
    line"""
    exp_name: Optional[str] = None
    """name in the run directory; default spp_ddpg, or ddpg with --vanilla"""
    save_eval_trajectories: bool = False
    """store each evaluation's states s_t, plans z_t and s_{t+1} in run_dir/trajectories/ (Fig. 5c, 5d:
    analysis/paths.py)"""

    # --- common DDPG hyperparameters (Table 2)
    gamma: Annotated[float, harness.IN_UNIT] = 0.99
    """discount gamma (Table 2: 0.99)"""
    tau: Annotated[float, harness.ABOVE_ZERO, harness.IN_UNIT] = 0.005
    """Polyak coefficient tau of the target networks (Table 2: 0.005)"""
    learning_rate: Annotated[Optional[float], preset_help("learning_rate"), harness.ABOVE_ZERO] = None
    """actor and critic learning rate l_theta = l_phi, Adam. preset: Table 2 5e-4"""
    lambda_learning_rate: Annotated[float, harness.ABOVE_ZERO] = 1e-4
    """learning rate l_lambda of the Lagrange multiplier's parameter p (Table 2: 1e-4)"""
    eval_every: Annotated[int, harness.POSITIVE] = 5000
    """env steps between evaluations, and the normaliser's epoch (Table 2 "episode length 5000", the Spinning Up
    epoch)"""
    eval_episodes: Annotated[int, harness.POSITIVE] = 10
    """episodes per evaluation, deterministic actor (Table 2 "test episodes": 10)"""
    batch_size: Annotated[int, harness.POSITIVE] = 100
    """minibatch size of actor and critic updates (Table 2: 100)"""
    update_every: Annotated[int, harness.POSITIVE] = 50
    """env steps between update blocks (Table 2 "update freq.": 50)"""
    gradient_steps: Annotated[int, harness.POSITIVE] = 50
    """gradient steps per update block (Table 2 "grad. steps": 50)"""
    exploration_noise: Annotated[Optional[float], preset_help("exploration_noise"), harness.AT_LEAST_ZERO] = None
    """std of the Gaussian exploration noise, in normalised target space u (vanilla: in [-1, 1] action units). preset:
    Table 2 0.05, vanilla DDPG 0.1"""
    buffer_size: Annotated[Optional[int], preset_help("buffer_size", "--total-timesteps"), harness.POSITIVE] = None
    """replay buffer capacity. preset: Table 2 "same as number of env. interacts" (= total-timesteps)"""
    buffer_mode: Annotated[Optional[Literal["stop", "fifo"]], preset_help("buffer_mode")] = None
    """when full: stop collecting and only train (Alg. 1, "if buffer D is not full") or overwrite the oldest. preset:
    Table 2 stop"""

    # --- SPP: state consistency (eq. 1b) and the Lagrangian (eq. 6)
    consistency_threshold: Annotated[Optional[float], preset_help("consistency_threshold"), harness.ABOVE_ZERO] = None
    """d of the constraint E||s' - z||^2 <= d (eq. 1b), in normalised target space (Table 2: 0.2)"""
    lambda_init: Annotated[float, harness.ABOVE_ZERO] = 0.01
    """initial lambda = softplus(p) (the authors' code: 0.01)"""
    exploration_clip: Annotated[Optional[float], preset_help("exploration_clip")] = None
    """clip of the noisy plan u: inf, no clip, as Alg. 1 has it (z_t = pi(s_t) + eps); --protocol authors: 1.1, their
    ddpg_acm.py noise_action"""
    normalize_every: Annotated[Optional[int], preset_help("normalize_every", "--eval-every"), harness.POSITIVE] = None
    """env steps between recomputations of the target normaliser's bounds; default eval-every (one epoch)"""

    # --- SPP: control model CM (the "CM hyper-parameters" of Table 2)
    random_samples: Annotated[Optional[int], preset_help("random_samples"), harness.AT_LEAST_ZERO] = None
    """random-action steps that start the run (CM "init. rand. samples"; vanilla: learning starts). preset: Table 2
    20000"""
    cm_learning_rate: Annotated[float, harness.ABOVE_ZERO] = 5e-3
    """CM learning rate, Adam (Table 2: 0.005)"""
    cm_batch_size: Annotated[int, harness.POSITIVE] = 128
    """CM minibatch size (Table 2: 128)"""
    cm_update_every: Annotated[int, harness.POSITIVE] = 500
    """env steps between CM updates (Table 2 "update frequency": 500 steps)"""
    cm_update_epochs: Annotated[int, harness.AT_LEAST_ZERO] = 1
    """repeats of the CM update's batches (Table 2 "update epochs": 1)"""
    cm_update_batches: Annotated[Optional[int], preset_help("cm_update_batches"), harness.POSITIVE] = None
    """minibatches per CM update, drawn from the whole buffer (Table 2 "update batches": 100; --protocol authors: 200,
    their spp_ddpg_optimal_mujoco.yaml)"""
    cm_pretrain_epochs: Annotated[int, harness.AT_LEAST_ZERO] = 5
    """epochs over the random-phase samples before the actor starts (the authors' code: 5)"""
    target_dims: Optional[str] = None
    """the observation dims the actor plans (Sec. 4: z is a target for part of s), comma-separated indices or ranges in
    their order, e.g. "0,1,2" or "0-12,15"; default the env's own `spp_target_dims` (the safety tasks, AntPush,
    CarPush-v1's 47), else every dim. --dry-run shows the dims used; kept by --resume"""

    # --- ablations of App. E.1 (Fig. 7); "less init. sampl." is --random-samples
    no_consistency: Annotated[bool, harness.SPP_ONLY, harness.ONE_FLAG] = False
    """App. E.1 "w/o state consistency": no lambda (dist - d) term in the actor's loss (eq. 6), so lambda = 0
    throughout"""
    fixed_lambda: Annotated[Optional[float], harness.SPP_ONLY, harness.AT_LEAST_ZERO] = None
    """App. E.1 "const. lambda": this lambda (the paper: 1, 0.5, 0.1) in the actor's loss, no dual ascent on it"""
    no_target_normalization: Annotated[bool, harness.SPP_ONLY, harness.ONE_FLAG] = False
    """App. E.1 "w/o state normalization": the actor's u is the raw target state z, not mapped onto the buffer's
    bounds"""

    # --- the authors' code where it differs from the paper's text (docs/protocols.md); None: the protocol's
    consistency_dims: Annotated[Optional[Literal["varying", "all"]], preset_help("consistency_dims")] = None
    """which planned dims eq. (1b)'s distance averages over: varying (paper: those whose buffer bounds differ; a
    constant dim has nothing to plan) or all (authors, ddpg_acm.py add_custom_loss: every planned dim, a constant one
    compared raw)"""
    cm_arch: Annotated[Optional[Literal["paper", "authors"]], preset_help("cm_arch")] = None
    """the CM network: paper (App. D: 100 tanh, 50 tanh, tanh onto the action bounds) or authors (basic_acm.py: the
    50-unit layer also fed the input through a learnable gain, a learnable per-dim output scale, not bounded to the
    action range)"""
    vanilla_noise: Annotated[Optional[Literal["scaled", "absolute"]], preset_help("vanilla_noise")] = None
    """vanilla DDPG's exploration noise: scaled (paper: the std in units of the half action range) or absolute (authors,
    ddpg.py noise_action: in action units)"""
    frame_budget: Annotated[Optional[Literal["all", "after-pretraining"]], preset_help("frame_budget")] = None
    """what --total-timesteps counts: every env step (paper) or the frames after the CM pre-training samples (authors,
    ddpg_acm.py collect_batch_and_train): the pre-training steps come on top, the x axis starts after them, and a buffer
    of --buffer-size stops collecting that many frames early, so the run ends with train-only frames"""
    schedule: Annotated[Optional[Literal["steps", "episodes"]], preset_help("schedule")] = None
    """the loop's epochs: every --normalize-every steps (paper) or the authors' (rl.py train, ddpg_acm.py
    collect_batch_and_train): an epoch ends at the first episode end after --normalize-every frames, with the bounds'
    update and, every --eval-every frames' worth of epochs, the evaluation; collection stops only at an episode start (a
    ring of --buffer-size + 100 takes the overshoot); the CM updates from the second epoch; vanilla updates once D holds
    a batch, random phase or not; the run ends at the first epoch end past --total-timesteps"""


# Every value the protocol and the env family decide, concrete. A run takes its family's column (its "<family>
# vanilla" one under --vanilla, where there is one) over its protocol's "all", for each field the command line leaves
# unset (resolve_args); a None buffer_size is Table 2's "same as number of env. interacts" (--total-timesteps).
PROTOCOLS = {
    "paper": {  # the paper's text: Alg. 1, Table 2; vanilla DDPG explores with 0.1 (Table 2's caption)
        "all": dict(
            consistency_dims="varying",
            cm_arch="paper",
            vanilla_noise="scaled",
            exploration_clip=math.inf,
            frame_budget="all",
            schedule="steps",
            consistency_threshold=0.2,
            cm_update_batches=100,
            buffer_mode="stop",
        ),
        "mujoco": dict(learning_rate=5e-4, exploration_noise=0.05, random_samples=20_000, buffer_size=None),
        "mujoco vanilla": dict(learning_rate=5e-4, exploration_noise=0.1, random_samples=20_000, buffer_size=None),
    },
    # github MIMUW-RL/spp-rl at 939f56b: their code (file and line in docs/protocols.md) and yaml configs of
    # train/mujoco/configs/: SPP runs spp_ddpg_optimal_mujoco.yaml; vanilla runs: the repository has no DDPG
    # baseline config; td3_base.yaml, the one for the deterministic-policy baseline, is inferred
    "authors": {
        "all": dict(
            consistency_dims="all",
            cm_arch="authors",
            vanilla_noise="absolute",
            exploration_clip=1.1,
            frame_budget="after-pretraining",
            schedule="episodes",
            consistency_threshold=0.2,
            cm_update_batches=100,
            buffer_mode="stop",
        ),
        "mujoco": dict(
            learning_rate=5e-4, exploration_noise=0.05, random_samples=20_000, buffer_size=None, cm_update_batches=200
        ),
        "mujoco vanilla": dict(learning_rate=1e-4, exploration_noise=0.2, random_samples=0, buffer_size=None),
    },
}
TABLES = {"mujoco": "Table 2", "mujoco vanilla": "Table 2 --vanilla"}  # the paper's table of each family


def preset_help(name: str, derived: Optional[str] = None):
    """--help's default of a field PROTOCOLS fills, read from the table (harness.table_help)."""
    return harness.table_help(name, lambda: (PROTOCOLS, TABLES), derived)


def preset_for(env_id: str) -> str:
    return "mujoco"


def resolve_args(args: Args) -> Args:
    """Fill the fields left unset from the run's column of PROTOCOLS (flags given on the command line win), then
    those the tables leave to another flag."""
    preset = preset_for(args.env) if args.preset == "auto" else args.preset
    args = harness.from_table(args, PROTOCOLS, preset)
    args = dataclasses.replace(args, preset=preset)
    if args.buffer_size is None:
        args = dataclasses.replace(args, buffer_size=args.total_timesteps)
    if args.normalize_every is None:
        args = dataclasses.replace(args, normalize_every=args.eval_every)
    if args.exp_name is None:
        args = dataclasses.replace(args, exp_name="ddpg" if args.vanilla else "spp_ddpg")
    if args.target_dims is not None:  # one spelling, so that a resume compares it as the run recorded it
        args = dataclasses.replace(
            args, target_dims=",".join(map(str, harness.parse_dims("--target-dims", args.target_dims)))
        )
    return args


def validate(args: Args) -> None:
    """Numbers out of range, and an --env-kwargs that is no JSON object, are refused before anything is built."""
    harness.check_declared(args)  # --env-kwargs, the ranges and SPP-only marks declared in Args, --device
    if not args.vanilla and not args.random_samples > 0:  # SPP pre-trains its CM on them
        harness.fail(f"--random-samples must be positive, got {args.random_samples}")
    if not args.exploration_clip >= 1:
        harness.fail(f"--exploration-clip must be >= 1 (the target range's edge), got {args.exploration_clip}")
    # under --frame-budget after-pretraining an SPP run's budget starts after its random phase
    if args.random_samples >= args.total_timesteps and (args.vanilla or args.frame_budget == "all"):
        harness.fail(
            f"--random-samples ({args.random_samples}) must be below --total-timesteps ({args.total_timesteps}): "
            "the run would never train (a short run: --random-samples 1000 --eval-every 1000 --eval-episodes 1)"
        )
    if args.buffer_size < args.random_samples:
        harness.fail(
            f"--buffer-size ({args.buffer_size}) is smaller than the random phase "
            f"--random-samples ({args.random_samples})"
        )
    if not args.vanilla and (args.batch_size > args.random_samples or args.cm_batch_size > args.random_samples):
        harness.fail(
            f"--batch-size ({args.batch_size}) and --cm-batch-size ({args.cm_batch_size}) cannot exceed the "
            f"{args.random_samples} transitions stored when training starts (--random-samples)"
        )
    if args.vanilla and args.target_dims is not None:
        harness.fail("--target-dims chooses what SPP plans; plain DDPG plans nothing: drop it or --vanilla")
    if args.no_consistency and args.fixed_lambda is not None:
        harness.fail("--no-consistency already fixes lambda at 0; drop --fixed-lambda")
    if args.schedule == "episodes" and args.eval_every % args.normalize_every:
        harness.fail(
            f"--schedule episodes evaluates every few epochs of --normalize-every frames: --eval-every "
            f"({args.eval_every}) must be a multiple of --normalize-every ({args.normalize_every})"
        )


# ----------------------------------------------------------------------------- networks (App. D)
def mlp(in_dim: int, out_dim: int, hidden: tuple[int, ...], activation: type[nn.Module]) -> nn.Sequential:
    layers, width = [], in_dim
    for h in hidden:
        layers += [nn.Linear(width, h), activation()]
        width = h
    return nn.Sequential(*layers, nn.Linear(width, out_dim))


class Actor(nn.Module):
    """pi_theta: S -> 256 ReLU -> 256 ReLU -> K tanh. SPP: u in [-1, 1]^K plans the K target dims; vanilla: K =
    dim(A)."""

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
    an env leaves dims out of the plan (the safety tasks and AntPush). arch "authors" is their basic_acm.py: the
    50-unit layer also takes the input through a learnable gain g, and a learnable per-dim scale w multiplies the
    output tanh, h2 = tanh(W2 h1 + g W2' x), a = w * tanh(W3 h2), g and w starting at 1; its actions are not
    bounded to the action range (the env's actuators clip them).
    """

    def __init__(
        self, obs_dim: int, target_dim: int, action_low: np.ndarray, action_high: np.ndarray, arch: str = "paper"
    ):
        super().__init__()
        in_dim, action_dim = obs_dim + target_dim, len(action_low)
        self.arch = arch
        if arch == "paper":
            self.net = mlp(in_dim, action_dim, (100, 50), nn.Tanh)
            self.register_buffer("action_scale", torch.tensor((action_high - action_low) / 2, dtype=torch.float32))
            self.register_buffer("action_bias", torch.tensor((action_high + action_low) / 2, dtype=torch.float32))
        else:
            self.fc1, self.fc2, self.skip = nn.Linear(in_dim, 100), nn.Linear(100, 50), nn.Linear(in_dim, 50)
            self.out = nn.Linear(50, action_dim)
            self.skip_gain = nn.Parameter(torch.ones(1))
            self.out_scale = nn.Parameter(torch.ones(action_dim))

    def forward(self, obs: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        x = torch.cat([obs, target], -1)
        if self.arch == "paper":
            return self.action_bias + self.action_scale * torch.tanh(self.net(x))
        h = torch.tanh(self.fc2(torch.tanh(self.fc1(x))) + self.skip_gain * self.skip(x))
        return self.out_scale * torch.tanh(self.out(h))


# ----------------------------------------------------------------------------- replay buffer


# ------------------------------------------------------------------- the planned dims and their normalisation (Sec. 4)
def planning_target_dims(env: gym.Env, given: Optional[str] = None) -> list[int]:
    """Observation dims the planner targets: --target-dims where given, else the env's `spp_target_dims` if it
    declares them, else all."""
    obs_dim = env.observation_space.shape[0]
    if given is not None:
        dims = harness.parse_dims("--target-dims", given)
        if max(dims) >= obs_dim:
            harness.fail(
                f"--target-dims names dim {max(dims)}; {env.spec.id} has {obs_dim} observation dims, 0 to {obs_dim - 1}"
            )
        return dims
    dims = getattr(env.unwrapped, "spp_target_dims", None)
    if dims is None:
        return list(range(obs_dim))
    dims = [int(i) for i in dims]
    if not dims or len(set(dims)) != len(dims) or not all(0 <= i < obs_dim for i in dims):
        harness.fail(f"env declares spp_target_dims {dims}, not distinct indices into its {obs_dim} observation dims")
    return dims


class TargetNormalizer:
    """The map between the actor's u in [-1, 1]^K and raw target states z: z = mid + u * half.

    mid = (hi + lo) / 2, half = (hi - lo) / 2, with lo, hi the 1st and 99th percentiles of the
    buffer's states per target dim. The bounds only widen. Dims with hi == lo are masked out of
    the consistency distance (a constant dim, such as a goal, has nothing to plan); with all_dims
    (the authors' code) such a dim stays in the mean, its target left raw: (u - s_{t+1})^2.
    """

    def __init__(self, dim: int, device: torch.device, identity: bool = False, all_dims: bool = False):
        # identity (App. E.1 "w/o state normalization"): z = u, bounds fixed at [-1, 1] and never recomputed
        self.identity, self.all_dims = identity, all_dims
        self.lo = torch.full((dim,), -1.0 if identity else float("inf"), device=device)
        self.hi = torch.full((dim,), 1.0 if identity else float("-inf"), device=device)
        self.update_map()
        self.forget()

    def state_dict(self) -> dict:
        """The bounds: all a resume needs (what lies beyond them is read back from the restored buffer)."""
        return {"lo": self.lo.cpu(), "hi": self.hi.cpu()}

    def load_state_dict(self, state: dict) -> None:
        self.lo, self.hi = state["lo"].to(self.lo.device), state["hi"].to(self.hi.device)
        self.update_map()
        self.forget()  # its next update reads the restored buffer whole

    def forget(self) -> None:
        """Drop what was read of D (after a resume: the next update reads all of the restored buffer once)."""
        # per end and dim, D's values beyond the bound with the transition t of each, oldest first; the top
        # end's values negated, so that both ends count from below
        self.beyond = [[[(np.zeros(0, np.int64), np.zeros(0, np.float32))] for _ in self.lo] for _ in range(2)]
        self.seen = 0  # transitions t < seen have been read

    def update_map(self) -> None:
        bounded = torch.isfinite(self.lo) & torch.isfinite(self.hi)
        self.mid = torch.where(bounded, (self.hi + self.lo) / 2, 0.0)
        self.half = torch.where(bounded, (self.hi - self.lo) / 2, 0.0)
        self.mask = (self.half > 0).float()
        self.safe_half = torch.where(self.half > 0, self.half, 1.0)
        self.dim_weights = self.mask / self.mask.sum().clamp(min=1.0)  # a mean over the unmasked dims
        if self.all_dims:
            self.dim_weights = torch.full_like(self.mask, 1.0 / len(self.mask))

    def update(self, new: torch.Tensor | Iterable[tuple[int, torch.Tensor]], stored: Optional[range] = None) -> None:
        """Widen the bounds to the 1st and 99th percentiles of D's target states, per dim.

        new: what D gained since the last update, as (t, chunk) pairs (chunk: the target states s_{t+1} of
        transitions t, t + 1, ..., from ReplayBuffer.next_states(since=self.seen)); stored: the transitions D
        holds now. A tensor instead is all of D.
        Exact, and without a pass over D: the bounds only widen, so only the values beyond them matter. Sorted,
        a dim's n values start with the c that lie below lo; its 1st percentile (0-based rank k) is the k-th of
        those where c > k, and lo stays where c <= k; likewise from the top with hi. So each dim keeps its
        values beyond the bounds (about 1% of D at each end after an update), adds those of new transitions
        and drops those of transitions a fifo ring overwrote.
        """
        if self.identity:
            return
        if isinstance(new, torch.Tensor):
            new, stored = [(self.seen, new)], range(self.seen, self.seen + len(new))
        n = len(stored)
        ranks = (round(0.01 * (n - 1)), n - 1 - round(0.99 * (n - 1)))  # where a sort puts them, from each end
        for beyond in self.beyond:  # drop the values of transitions overwritten since (a dim holds one part here)
            for d, [(t, v)] in enumerate(beyond):
                live = np.searchsorted(t, stored.start)
                beyond[d] = [(t[live:], v[live:])]
        edges = (self.lo, -self.hi)
        limits = [edge.cpu().numpy().copy() for edge in edges]
        for first, chunk in new:
            for beyond, limit, values, rank in zip(self.beyond, limits, (chunk, -chunk), ranks):
                self.read(beyond, limit, first, values, rank)
            self.seen = first + len(chunk)
        self.lo, top = (self.select(beyond, edge, rank) for beyond, edge, rank in zip(self.beyond, edges, ranks))
        self.hi = -top
        self.update_map()

    @staticmethod
    def read(beyond: list, limit: np.ndarray, first: int, values: torch.Tensor, rank: int) -> None:
        """Keep each dim's values (of transitions first, first + 1, ...) below its limit. A dim holding more
        than 2 (rank + 1) keeps its rank + 1 smallest: the rest can be neither the percentile nor below it,
        and from then on its limit is the largest of them (this keeps a first update on a large D small)."""
        below = values.T < torch.from_numpy(limit).to(values.device)[:, None]
        dim, row = below.nonzero().T.cpu().numpy()  # dim by dim, oldest first
        counts = np.bincount(dim, minlength=len(limit)).cumsum()[:-1]
        rows, kept = np.split(first + row, counts), np.split(values.T[below].cpu().numpy(), counts)
        for d, (parts, t, v) in enumerate(zip(beyond, rows, kept)):
            parts.append((t, v))
            if sum(len(v) for _, v in parts) > 2 * (rank + 1):
                t, v = (np.concatenate(column) for column in zip(*parts))
                smallest = np.sort(np.argpartition(v, rank)[: rank + 1])  # in t order
                parts[:] = [(t[smallest], v[smallest])]
                limit[d] = v[smallest].max()

    @staticmethod
    def select(beyond: list, edge: torch.Tensor, rank: int) -> torch.Tensor:
        """Per dim, the value at 0-based `rank` among its values below `edge`, where there are more than rank;
        the values the new edge takes in are dropped."""
        new = edge.cpu().numpy().copy()
        for d, parts in enumerate(beyond):
            t, v = (np.concatenate(column) for column in zip(*parts))
            if rank < len(v):
                new[d] = np.partition(v, rank)[rank]
                t, v = t[v < new[d]], v[v < new[d]]
            beyond[d] = [(t, v)]
        return torch.from_numpy(new).to(edge.device)

    def to_state(self, u: torch.Tensor) -> torch.Tensor:
        return self.mid + u * self.half

    def to_unit(self, z: torch.Tensor) -> torch.Tensor:
        u = (z - self.mid) / self.safe_half * self.mask
        return u + z * (1.0 - self.mask) if self.all_dims else u

    def consistency_distance(self, u: torch.Tensor, next_targets: torch.Tensor) -> torch.Tensor:
        """E ||s_{t+1} - z_t||^2 of eq. (1b), as a mean square over the unmasked dims of the normalised space."""
        return ((u - self.to_unit(next_targets)) ** 2 @ self.dim_weights).mean()


# ----------------------------------------------------------------------------- the agent and its updates


class SPPDDPG:
    """Actor pi_theta, critic Q_phi, CM_psi, the actor's and critic's targets and optimisers, and lambda = softplus(p).

    The actor's u becomes an env action through `to_action`: SPP plans z = mid + u * half and asks the CM;
    vanilla DDPG scales u onto the action bounds. Everything else is shared, so the two modes compare like for like."""

    def __init__(
        self, args: Args, obs_dim: int, action_space: gym.spaces.Box, target_dims: list[int], device: torch.device
    ):
        self.args, self.vanilla, self.device = args, args.vanilla, device
        low, high = action_space.low.astype(np.float64), action_space.high.astype(np.float64)
        action_dim = len(low)
        self.action_scale = torch.tensor((high - low) / 2, dtype=torch.float32, device=device)
        self.action_bias = torch.tensor((high + low) / 2, dtype=torch.float32, device=device)
        self.target_index = torch.tensor(target_dims, dtype=torch.long, device=device)
        self.plans_every_dim = list(target_dims) == list(range(obs_dim))
        plan_dim = action_dim if self.vanilla else len(target_dims)
        self.actor, self.actor_target = Actor(obs_dim, plan_dim).to(device), Actor(obs_dim, plan_dim).to(device)
        self.qf, self.qf_target = QNetwork(obs_dim, action_dim).to(device), QNetwork(obs_dim, action_dim).to(device)
        for target, online in [(self.actor_target, self.actor), (self.qf_target, self.qf)]:
            target.load_state_dict(online.state_dict())
        self.online_params = [*self.actor.parameters(), *self.qf.parameters()]
        self.target_params = [*self.actor_target.parameters(), *self.qf_target.parameters()]
        self.q_optimizer = harness.FusedAdam(self.qf.parameters(), args.learning_rate)
        self.actor_params = list(self.actor.parameters())
        actor_groups = [{"params": self.actor_params, "lr": args.learning_rate}]
        self.cm = self.normalizer = self.lambda_param = self.fixed_lambda = None
        if not self.vanilla:
            self.cm = ControlModel(obs_dim, len(target_dims), low, high, args.cm_arch).to(device)
            self.cm_optimizer = harness.FusedAdam(self.cm.parameters(), args.cm_learning_rate)
            self.normalizer = TargetNormalizer(
                len(target_dims), device, identity=args.no_target_normalization, all_dims=args.consistency_dims == "all"
            )
            # lambda = softplus(p) keeps lambda >= 0 (Sec. 4); p starts where lambda = lambda_init.
            p0 = float(np.log(np.expm1(args.lambda_init)))
            self.lambda_param = torch.tensor(p0, device=device, requires_grad=True)
            # App. E.1 ablations: lambda fixed (at 0 without the consistency term), so no dual ascent
            fixed = 0.0 if args.no_consistency else args.fixed_lambda
            self.fixed_lambda = None if fixed is None else torch.tensor(float(fixed), device=device)
            if self.fixed_lambda is None:
                actor_groups.append({"params": [self.lambda_param], "lr": args.lambda_learning_rate})
        # theta and p step in one Adam call, one group per learning rate: see update_actor_and_lambda
        self.actor_optimizer = harness.FusedAdam(actor_groups, args.learning_rate)
        self.actor_and_lambda_params = [p for group in actor_groups for p in group["params"]]
        self.zero = torch.zeros((), device=device)
        self.obs_buffer = torch.zeros(obs_dim, device=device)
        self.noise_buffer = torch.zeros(plan_dim, device=device)
        # vanilla_noise "absolute" (the authors' ddpg.py): the std in action units, i.e. divided by the half range
        # in the actor's u units
        self.noise_unit = 1.0 / self.action_scale if self.vanilla and args.vanilla_noise == "absolute" else None

    @property
    def lam(self) -> torch.Tensor:
        if self.vanilla:
            return self.zero
        return F.softplus(self.lambda_param) if self.fixed_lambda is None else self.fixed_lambda

    def targets_of(self, states: torch.Tensor) -> torch.Tensor:
        """The K planned dims of states (n x S): the states themselves, not a copy, where every dim is planned."""
        return states if self.plans_every_dim else states.index_select(1, self.target_index)

    def to_action(self, obs: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """SPP: a = CM(s, z) with z = mid + u * half (Alg. 1 "a_t = CM(s_t, z_t)"); vanilla: u on the action bounds."""
        if self.vanilla:
            return self.action_bias + self.action_scale * u
        return self.cm(obs, self.normalizer.to_state(u))

    @torch.inference_mode()
    def explore(self, obs: np.ndarray) -> np.ndarray:
        """Alg. 1: z_t = pi(s_t) + eps, eps ~ N(0, sigma) in u-space (clipped at --exploration-clip); a_t = CM(s_t,
        z_t)."""
        s = self.obs_buffer.copy_(torch.from_numpy(obs))
        clip = 1.0 if self.vanilla else self.args.exploration_clip
        noise = self.noise_buffer.normal_(0.0, self.args.exploration_noise)
        if self.noise_unit is not None:
            noise.mul_(self.noise_unit)
        u = (self.actor(s) + noise).clamp_(-clip, clip)
        return self.to_action(s, u).cpu().numpy()

    @torch.inference_mode()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic policy of evaluation: a = CM(s, z(pi(s))), no noise."""
        s = self.obs_buffer.copy_(torch.from_numpy(obs))
        return self.to_action(s, self.actor(s)).cpu().numpy()

    @torch.inference_mode()
    def planned_state(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic policy's z = mid + u * half: where it plans s_{t+1} to be (Fig. 5c, 5d); vanilla: NaN."""
        if self.vanilla:
            return np.full(len(self.target_index), np.nan, dtype=np.float32)
        s = self.obs_buffer.copy_(torch.from_numpy(obs))
        return self.normalizer.to_state(self.actor(s)).cpu().numpy()

    @torch.no_grad()
    def td_target(self, b: harness.Batch) -> torch.Tensor:
        # Alg. 1: a~_{t+1} = CM(s_{t+1}, pi(s_{t+1})), with the target actor as DDPG has it (theta_target is kept for
        # this)
        a_next = self.to_action(b.next_obs, self.actor_target(b.next_obs))
        # Alg. 1: y = r_{t+1} + gamma * Q_phi_target(s_{t+1}, a~_{t+1}); a terminal s_{t+1} has no future, a truncated
        # one has
        return b.rewards + self.args.gamma * (1.0 - b.terminations) * self.qf_target(b.next_obs, a_next)

    def update_critics(self, b: harness.Batch) -> dict[str, torch.Tensor]:
        y = self.td_target(b)
        # Alg. 1: phi = phi - l_phi / |B| * grad sum (y - Q_phi(s_t, a_t))^2, on the executed actions (eq. 3)
        q = self.qf(b.obs, b.actions)
        qf_loss = F.mse_loss(q, y)
        self.q_optimizer.zero_grad()
        qf_loss.backward()
        self.q_optimizer.step()
        return {"losses/qf_loss": qf_loss.detach(), "losses/qf_values": q.detach().mean()}

    def update_actor_and_lambda(self, b: harness.Batch) -> dict[str, torch.Tensor]:
        args = self.args
        u = self.actor(b.obs)
        q = self.qf(b.obs, self.to_action(b.obs, u))
        if self.vanilla:
            actor_loss, dist, lambda_loss = -q.mean(), self.zero, self.zero
        else:
            # eq. (1b): the consistency distance of the plan to the state actually reached
            dist = self.normalizer.consistency_distance(u, self.targets_of(b.next_obs))
            # Alg. 1: theta += l_theta * grad[(1/|B|) sum Q(s_t, CM(s_t, pi(s_t))) - lambda (dist - d)]  (eq. 6)
            lam = self.lam
            actor_loss = -q.mean() + lam.detach() * (dist - args.consistency_threshold)
            # Alg. 1: lambda += l_lambda * (dist - d): dual ascent, lambda grows while the constraint (1b) is violated
            lambda_loss = self.zero
            if self.fixed_lambda is None:
                lambda_loss = -lam * (dist.detach() - args.consistency_threshold)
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

    def update_cm(self, b: harness.Batch) -> torch.Tensor:
        """Alg. 1: "SGD train CM using the batches and MSE loss": CM(s_t, s_{t+1}) should give a_t."""
        loss = F.mse_loss(self.cm(b.obs, self.targets_of(b.next_obs)), b.actions)
        self.cm_optimizer.zero_grad()
        loss.backward()
        self.cm_optimizer.step()
        return loss.detach()

    def state_dict(self) -> dict:
        model = {name: getattr(self, name).state_dict() for name in ["actor", "actor_target", "qf", "qf_target"]}
        model["target_dims"] = self.target_index.tolist()
        if not self.vanilla:
            model["cm"] = self.cm.state_dict()
            model["normalizer"] = {"lo": self.normalizer.lo.cpu(), "hi": self.normalizer.hi.cpu()}
            model["lambda_param"] = self.lambda_param.detach().cpu()
        return model


def update_block(agent: SPPDDPG, buffer: harness.ReplayBuffer, args: Args) -> dict[str, torch.Tensor]:
    """Alg. 1, "for update steps do": gradient_steps steps of the critic, the actor, lambda and the targets."""
    stats = {}
    for batch in buffer.sample(args.gradient_steps * args.batch_size).split(args.batch_size):
        stats.update(agent.update_critics(batch))
        stats.update(agent.update_actor_and_lambda(batch))
        agent.update_targets()
    stats["spp/lambda"] = agent.lam.detach()
    return stats


def train_cm(agent: SPPDDPG, buffer: harness.ReplayBuffer, args: Args) -> torch.Tensor:
    """Alg. 1, "if it's time to update CM": cm_update_batches random batches from the whole buffer, cm_update_epochs
    times."""
    loss = agent.zero
    for _ in range(args.cm_update_epochs):
        for batch in buffer.sample(args.cm_update_batches * args.cm_batch_size).split(args.cm_batch_size):
            loss = agent.update_cm(batch)
    return loss


def pretrain_cm(agent: SPPDDPG, buffer: harness.ReplayBuffer, args: Args) -> torch.Tensor:
    """CM pre-training: cm_pretrain_epochs shuffled passes over the random-phase samples."""
    loss = agent.zero
    for _ in range(args.cm_pretrain_epochs):
        for age in torch.randperm(buffer.size, device=buffer.device).split(args.cm_batch_size):
            loss = agent.update_cm(buffer.get(age))
    return loss


# ----------------------------------------------------------------------------- main loop (Alg. 1)
@dataclass
class Loop:
    """The main loop's counters, saved in every checkpoint."""

    step: int = 0
    episode_return: float = 0.0
    episode_length: int = 0
    normalized_at: int = 0  # buffer.added when the bounds were last computed: a stopped buffer needs no recompute
    last_eval: float = float("nan")
    # --schedule episodes: epochs completed, frames into the current one, and whether this episode collects
    epochs: int = 0
    epoch_frames: int = 0
    collecting: bool = True


def env_step(
    env: gym.Env, buffer: harness.ReplayBuffer, obs: np.ndarray, action: np.ndarray, step: int
) -> tuple[np.ndarray, float, bool]:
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


def make_buffer(args: Args, obs_dim: int, action_dim: int, device: torch.device) -> harness.ReplayBuffer:
    """D. --schedule episodes: the authors' ring, which their loop stops filling only at an episode start: --buffer-size
    + 100 long (off_policy.py's REPLAY_BUFFER_OFFSET), a last episode past the stop overwriting the oldest, as there."""
    if args.schedule == "episodes":
        extra = 100 if args.buffer_mode == "stop" and not args.vanilla else 0
        return harness.ReplayBuffer(args.buffer_size + extra, obs_dim, action_dim, "fifo", device)
    return harness.ReplayBuffer(args.buffer_size, obs_dim, action_dim, args.buffer_mode, device)


@dataclass
class Learner:
    """One agent of the run with what it collects on and is evaluated on (the loop runs over a list of them:
    here one; spp_td3.py's --shadow runs three)."""

    name: str  # "spp_ddpg" or "ddpg"
    agent: SPPDDPG
    eval_env: gym.Env
    env: Optional[harness.EpisodeRecorder] = None  # None: a learner that collects nothing (spp_td3.py's shadow)
    buffer: Optional[harness.ReplayBuffer] = None
    obs: Optional[np.ndarray] = None
    loop: Loop = dataclasses.field(default_factory=Loop)
    files: str = ""  # the suffix of its eval and model files: eval.csv and model.pt for the first, eval_td3.csv, ...

    def scalars(self, run: harness.RunLog, values: dict[str, float], step: int) -> None:
        prefix = f"{self.name}/" if self.files else ""
        run.scalars({prefix + k: v for k, v in values.items()}, step)


def make_learners(args: Args, device: torch.device) -> tuple[list[Learner], list[int]]:
    """The run's agent with its env, replay buffer D and evaluation env."""
    env = harness.EpisodeRecorder(harness.make_env(args.env, env_kwargs=args.env_kwargs))
    eval_env = harness.make_env(args.env, "rgb_array" if args.capture_video else None, args.env_kwargs)
    if args.capture_video:
        harness.check_rendering(eval_env, args.env)
    target_dims = planning_target_dims(env, args.target_dims)
    obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
    harness.seed_everything(args.seed, env, eval_env)
    agent = SPPDDPG(args, obs_dim, env.action_space, target_dims, device)
    buffer = make_buffer(args, obs_dim, action_dim, device)
    obs, _ = env.reset(seed=args.seed)
    return [Learner("ddpg" if args.vanilla else "spp_ddpg", agent, eval_env, env, buffer, obs)], target_dims


def end_of_step(args: Args, loop: Loop, frame: int, step: int, ended: bool, offset: int) -> tuple[bool, bool, bool]:
    """(epoch_end, evaluating, finished) after an env step. The paper's schedule (--schedule steps): an epoch every
    --normalize-every frames, an evaluation every --eval-every, the end at --total-timesteps. The authors' (--schedule
    episodes, off_policy.py; counters in the first learner's Loop): an epoch ends at the first episode end after
    --normalize-every frames (at once when collecting has stopped), every (eval_every // normalize_every)-th is
    evaluated, and the first past --total-timesteps ends the run."""
    if args.schedule == "steps":
        evaluating = step >= args.random_samples and (
            frame % args.eval_every == 0 and (frame > 0 or not offset) or frame == args.total_timesteps
        )
        return frame > 0 and frame % args.normalize_every == 0, evaluating, frame == args.total_timesteps
    loop.epoch_frames += frame > 0
    if not (frame > 0 and loop.epoch_frames >= args.normalize_every and (ended or not loop.collecting)):
        return False, False, False
    evaluating = loop.epochs % (args.eval_every // args.normalize_every) == 0 or frame >= args.total_timesteps
    loop.epochs, loop.epoch_frames = loop.epochs + 1, 0
    return True, evaluating, frame >= args.total_timesteps


def act_and_store(learner: Learner, action: np.ndarray, run: harness.RunLog, step: int, shown: int) -> bool:
    """One env step of a collector, stored in its D; at an episode's end its return and length are logged. Whether
    the episode ended."""
    learner.obs, reward, ended = env_step(learner.env, learner.buffer, learner.obs, action, step)
    loop = learner.loop
    loop.episode_return, loop.episode_length = loop.episode_return + reward, loop.episode_length + 1
    if ended:
        episode = {"charts/episodic_return": loop.episode_return, "charts/episodic_length": loop.episode_length}
        learner.scalars(run, episode, shown)
        loop.episode_return, loop.episode_length = 0.0, 0
    return ended


def renormalize(learner: Learner) -> None:
    """Sec. 4: widen the target bounds to D's percentiles, reading only the transitions stored since the last time;
    the buffer position they were computed at is kept, so that a stopped buffer is not read again."""
    agent, buffer = learner.agent, learner.buffer
    if buffer.added == learner.loop.normalized_at:  # D took nothing new since
        return
    new = ((first, agent.targets_of(states)) for first, states in buffer.next_states(since=agent.normalizer.seen))
    agent.normalizer.update(new, stored=range(buffer.added - buffer.size, buffer.added))
    learner.loop.normalized_at = buffer.added


def pretrain(learner: Learner, run: harness.RunLog, args: Args, shown: int) -> None:
    """CM pre-training on the random phase's samples, then the target bounds' first computation."""
    cm_loss = pretrain_cm(learner.agent, learner.buffer, args)
    renormalize(learner)
    learner.scalars(run, {"losses/cm_loss": cm_loss.item()}, shown)


def update(learner: Learner, run: harness.RunLog, args: Args, step: int, frame: int, shown: int) -> None:
    """One update block, its statistics checked finite (one host sync) and logged."""
    stats = harness.to_floats(update_block(learner.agent, learner.buffer, args))
    if not all(np.isfinite(v) for v in stats.values()):
        of = f" of {learner.name}" if learner.files else ""
        raise FloatingPointError(f"non-finite loss{of} at env step {step}: {stats}")
    if learner.agent.vanilla:
        stats = {k: v for k, v in stats.items() if not k.startswith("spp/")}
    stats["charts/SPS"] = step / (time.time() - run.start)
    learner.scalars(run, stats, shown)


def train(args: Args) -> str:
    """Alg. 1 (SPP-DDPG, or DDPG with --vanilla), one loop over the run's learners. --schedule episodes runs the
    loop on the authors' epochs (off_policy.py)."""
    torch.set_num_threads(args.torch_threads)
    learners, target_dims = make_learners(args, torch.device(args.device))
    first, collectors = learners[0], [learner for learner in learners if learner.env is not None]
    obs_dim, action_dim = first.env.observation_space.shape[0], first.env.action_space.shape[0]
    run = harness.RunLog(args, {"obs_dim": obs_dim, "action_dim": action_dim, "target_dims": target_dims})
    checkpoints, episodes = harness.Checkpoints(run.dir, "spp_ddpg"), args.schedule == "episodes"
    # --frame-budget after-pretraining: an SPP run's random phase is no frames (off the budget and the x axis)
    offset = args.random_samples if args.frame_budget == "after-pretraining" and not args.vanilla else 0
    elapsed = harness.resumed(args, run, checkpoints, learners, offset) if args.resume else 0.0
    if elapsed is None:
        return run.dir
    finished, step = False, first.loop.step
    # how the run ends, however it comes (a signal's checkpoint, a non-finite loss, a full disk): harness.Session
    with harness.Session(run, checkpoints, learners, __file__) as session:
        run.open(max(step - offset, 0), elapsed, evals=tuple(f"eval{x.files}" for x in learners), env_step=step)
        progress = session.progress = harness.Progress(args, step, run, args.update_every, offset)
        while not finished and session.stop.signal is None:
            step += 1  # ---- the algorithm: Alg. 1, its lines quoted
            frame, shown = step - offset, max(step - offset, 0)  # shown: the x axis (the pre-training at 0)
            random_phase = step <= args.random_samples  # Alg. 1: "repeat ... until random exploration is done"
            ended = dict.fromkeys((c.name for c in collectors), False)
            for c in collectors:  # each collects its own experience, on its own env
                # Alg. 1: "if buffer D is not full then" (the random phase: always); the authors' loop decides it at
                # each episode's start, so an episode under way runs on into their longer ring (make_buffer)
                if random_phase or (c.loop.collecting if episodes else not c.buffer.full):
                    # "Sample random action a ~ U" (z_t = s_{t+1}), then: "Compute actor prediction z_t = pi(s_t) +
                    # eps", "Compute action a_t = CM(s_t, z_t)"
                    action = c.env.action_space.sample() if random_phase else c.agent.explore(c.obs)
                    # "observe reward r_{t+1} and next state s_{t+1}", "Store experience (s_t, z_t, a_t, s_{t+1},
                    # r_{t+1}) in D"
                    ended[c.name] = act_and_store(c, action, run, step, shown)
                    if ended[c.name]:  # whether the next episode collects (read by the authors' loop only)
                        c.loop.collecting = args.buffer_mode == "fifo" or c.buffer.added < args.buffer_size
            for learner in learners:
                spp = not learner.agent.vanilla
                if spp and step == args.random_samples:  # "until random exploration is done": pre-train the CM
                    pretrain(learner, run, args, shown)
                # Alg. 1, second loop: "repeat ... until convergence" (the authors' vanilla agents from the first step)
                if random_phase and not (episodes and not spp):
                    continue
                # "if it's time to update CM then": "SGD train CM using the batches and MSE loss" (the authors': from
                # the second epoch on)
                if spp and frame % args.cm_update_every == 0 and not (episodes and learner.loop.epochs == 0):
                    cm_loss = train_cm(learner.agent, learner.buffer, args)
                    learner.scalars(run, {"losses/cm_loss": cm_loss.item()}, shown)
                # "if it's time to update actor and critic then": "for update steps do" (update_block)
                if frame % args.update_every == 0 and learner.buffer.size > args.batch_size:
                    update(learner, run, args, step, frame, shown)
            epoch_end, evaluating, finished = end_of_step(args, first.loop, frame, step, ended[first.name], offset)
            for learner in learners:  # Sec. 4: the bounds once per epoch after the random phase
                if epoch_end and not random_phase and not learner.agent.vanilla:
                    renormalize(learner)
            for learner in learners if evaluating else []:  # ---- bookkeeping (harness): evaluation, logs, ...
                harness.evaluate_learner(learner, run, args, shown, step, target_dims)
            progress.show(step, first.loop, finished)
            for learner in learners:
                learner.loop.step = step
            run.timing(step, frame, last=finished)
            if not finished and (step % args.checkpoint_every == 0 or session.stop.signal is not None):
                harness.save_checkpoint(checkpoints, learners, run)
        if finished:
            for learner in learners:
                run.save_model(learner.agent.state_dict(), f"model{learner.files}.pt")
            harness.save_checkpoint(checkpoints, learners, run, finished=True)
    return run.dir


def parse_args(argv: list[str]) -> Args:
    """The command line, resolved (harness.parse_args: tyro's flags, one-line errors, --resume's checks)."""
    return harness.parse_args(argv, Args, resolve_args)


if __name__ == "__main__":
    harness.portable_mode(sys.argv[1:])  # --portable: the kernels pinned before numpy and torch compute
    args = parse_args(sys.argv[1:])
    validate(args)
    if args.dry_run:  # the resolved config, and the dims the actor would plan (--target-dims, or the env's)
        env = harness.make_env(args.env, env_kwargs=args.env_kwargs)
        planned = None if args.vanilla else planning_target_dims(env, args.target_dims)
        print(json.dumps({**dataclasses.asdict(args), "planned_dims": planned}, indent=2))
        sys.exit(0)
    train(args)  # a run that ends says where it wrote (harness.Session), unless --quiet
