"""The harness: what a run does beyond its algorithm, written once for spp_ddpg.py, spp_td3.py, spp_sac.py, d3g.py
and hiro.py. The paper describes none of it; each script holds its whole algorithm and calls this module for the
bookkeeping around it, inside its own loop (as CleanRL's scripts import their buffer and helpers).

What a script uses, in the order a run meets it:

    harness.portable_mode(sys.argv[1:])            # first in `if __name__ == "__main__"`: --portable's pins (re-exec)
    args = harness.parse_args(argv, Args, resolve_args)   # tyro, one-line errors, --resume's checks
    args = harness.from_table(args, PROTOCOLS, family)   # in resolve_args: each flag left unset, from the table
    harness.check_declared(args)                   # in validate: what Args declares (ranges, SPP_ONLY), --device
    env = harness.EpisodeRecorder(harness.make_env(args.env, env_kwargs=args.env_kwargs))
    harness.seed_everything(args.seed, env, eval_env)
    buffer = harness.ReplayBuffer(size, obs_dim, action_dim, "stop", device)   # D, preallocated; .add(), .sample()
    optimizer = harness.FusedAdam(params, lr)      # torch's Adam, one fused kernel call a step
    run = harness.RunLog(args, extra)              # run dir, config.json, the lock; .open() starts eval.csv,
                                                   # timing.csv, TensorBoard, wandb; .scalars(), .save_model()
    checkpoints = harness.Checkpoints(run.dir, "spp_td3")   # checkpoint/: state.pt and the buffer's chunks
    elapsed = harness.resumed(args, run, checkpoints, learners, offset)   # --resume: agents, envs, RNGs back
    with harness.Session(run, checkpoints, learners, __file__) as session:   # how the run ends: signals, errors
        ... the script's loop, until session.stop.signal ...
        harness.evaluate_learner(learner, run, args, shown, step, target_dims)   # eval.csv's row, video
        harness.save_checkpoint(checkpoints, learners, run)
    harness.fail("one line")                       # bad input: one line on stderr, exit 2, never a traceback

A "learner" is what a script's loop keeps per agent: attributes name, agent, loop (a dataclass of counters), env
(an EpisodeRecorder, or None for an agent that collects nothing), eval_env, obs, buffer and files (its eval and
model files' suffix). A checkpoint holds every agent's state found by type (`agent_state`), so a script adds a
network or an optimiser without naming it here. The bytes a run writes (eval.csv, model.pt) depend on the script's
algorithm and seed only: nothing here draws a random number or changes the order the script draws them in.
"""

from __future__ import annotations

import contextlib
import csv
import ctypes
import dataclasses
import difflib
import fcntl
import glob
import inspect
import io
import itertools
import json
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
import typing
import warnings
import weakref
import zipfile
from typing import Annotated, Any, Callable, Iterator, Literal, NamedTuple, NoReturn, Optional

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import tyro

# gymnasium colours its warnings: a run's log (benchmark.py's logs/) gets them without the terminal's escape codes
warnings.formatwarning = lambda *a, _format=warnings.formatwarning, **k: re.sub(r"\x1b\[[\d;]*m", "", _format(*a, **k))

# ----------------------------------------------------------------------------- portable mode
# A run's low bits depend on the kernels ATen, MKL, oneDNN and numpy choose for the CPU they find: an AVX-512 Xeon and
# an AVX2 EPYC part ways from the first network update (--portable pins them, RunFlags.portable). The libraries read
# these variables as they load, which in a script is before this module is imported (ruff sorts numpy and torch
# first): `portable_mode` therefore starts the script again with them set where they differ.
PORTABLE_SETTINGS = {
    # wider vectors reduce in another order, so the low bits part: avx2's are the widest every AVX2 CPU runs alike
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_CBWR": "COMPATIBLE",  # MKL's reproducible branch that Intel and AMD CPUs compute alike (its AVX2 one is not)
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",  # numpy's dispatch: nothing beyond AVX2
}


def recorded_kernel_settings(run_dir: str) -> Optional[dict[str, Optional[str]]]:
    """The four variables as a run's config.json recorded them (None: unset); None where it holds no record (a run
    from before the record, or a config.json parse_args refuses)."""
    with contextlib.suppress(OSError, ValueError, KeyError, TypeError, AttributeError):
        recorded = read_config(run_dir)["machine"]["kernel_settings"]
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


KERNEL_SETTINGS = {name: os.environ.get(name) for name in PORTABLE_SETTINGS}  # as the libraries read them
REEXEC_MARK = "SPP_KERNELS_SET"  # set in the process portable_mode starts, so that it never starts another


def portable_mode(argv: list[str]) -> None:
    """At a script's start: where this run is to compute with other kernel settings than numpy and torch loaded with
    (--portable, or the resume of a portable run), exec the script again with them set (the same pid, so a launcher's
    and SLURM's signals still reach it); otherwise go on at once. check_kernels refuses what is still wrong."""
    wanted = kernel_settings(argv)
    if all(KERNEL_SETTINGS[name] == value for name, value in wanted.items()) or os.environ.get(REEXEC_MARK):
        return
    environment = {k: v for k, v in os.environ.items() if k not in wanted}
    environment.update({name: value for name, value in wanted.items() if value is not None} | {REEXEC_MARK: "1"})
    sys.stdout.flush(), sys.stderr.flush()
    os.execve(sys.executable, [sys.executable, *sys.orig_argv[1:]], environment)


# ----------------------------------------------------------------------------- command line
def fail(message: str, code: int = 2) -> NoReturn:
    """Bad input ends the run with one line on stderr, never a traceback."""
    print(f"error: {message}", file=sys.stderr)
    sys.exit(code)


# tyro 1.0.17 joins a docstring's lines before it dedents them and keeps a break before any line not starting with a
# letter, so our wrapped field docstrings broke mid-sentence in --help: dedent, then join every line but a blank one,
# an indented one and a "- " item
tyro._strings.remove_single_line_breaks = lambda text: re.sub(r"(?<=\S)\n(?!\s|- )", " ", inspect.cleandoc(text))
RESUME_MAY_CHANGE = {"resume", "run_dir", "overwrite", "quiet", "dry_run", "track", "wandb_project_name"}
RESUME_MAY_CHANGE |= {"wandb_entity"}  # the flags a resume may change: none of them alters what the run computes


def parse_cli(argv: list[str], args_type: type, default: Any = None) -> Any:
    """tyro's parse into the script's Args, its boxed usage errors turned into one `error:` line."""
    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            return tyro.cli(args_type, args=argv, default=default)
    except SystemExit as exit_:
        if not exit_.code:  # --help
            raise
        box = [line.strip().strip("\u2502").strip() for line in captured.getvalue().splitlines()[1:]]
        # the message runs from below the title to the box's first rule
        message = list(itertools.takewhile(lambda line: line and not set(line) <= set("\u2500\u2570\u256f"), box))
        fail(f"{' '.join(message) or 'cannot parse the command line'} (see --help)")


def script_name(args_type: type) -> str:
    """The file of the script whose Args this is (`spp_td3.py`), for messages that say what to run."""
    module = sys.modules.get(args_type.__module__)
    return os.path.basename(getattr(module, "__file__", None) or f"{args_type.__module__}.py")


def parse_args(argv: list[str], args_type: type, resolve: Callable[[Any], Any]) -> Any:
    """The command line, parsed into the script's Args and resolved by its `resolve` (the protocol's presets).
    With --resume DIR the defaults are DIR's config: a flag left out keeps the run's value, and a flag that
    contradicts it is refused, so a resumed run computes what the uninterrupted one would."""
    resume = next((argv[i + 1] for i, flag in enumerate(argv[:-1]) if flag == "--resume"), None)
    resume = next((flag.split("=", 1)[1] for flag in argv if flag.startswith("--resume=")), resume)
    if resume is None:
        return check_kernels(resolve(parse_cli(argv, args_type)))
    saved = load_run_args(resume, args_type)
    args = resolve(parse_cli(argv, args_type, default=saved))
    differing = [
        f"--{f.name.replace('_', '-')} (run: {getattr(saved, f.name)}, given: {getattr(args, f.name)})"
        for f in dataclasses.fields(args_type)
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
            f"called from another program): resume it by running {script_name(args_type)} itself"
        )
    return check_kernels(dataclasses.replace(args, resume=resume, run_dir=resume))


def check_kernels(args: Any) -> Any:
    """An importer that calls train() loaded numpy and torch under its settings: --portable would compute unpinned."""
    if args.portable and KERNEL_SETTINGS != PORTABLE_SETTINGS:
        fail(
            f"--portable: this process computes with the kernel settings {KERNEL_SETTINGS}, not the mode's "
            f"{PORTABLE_SETTINGS} (numpy and torch were loaded before the script could set them, as when train() is "
            f"called from another program): run {script_name(type(args))} itself, or set them before the import"
        )
    return args


def check_extension(run_dir: str, saved: Any, frames: int) -> None:
    """--resume RUN --total-timesteps N carries the run on to N frames, finished or not, writing what a run started with
    N writes (eval.csv, model.pt): each budget is a prefix of the next. The buffer is checked here (the presets size it
    to --total-timesteps), a finished run's last evaluation in RunLog.goes_on."""
    if frames < saved.total_timesteps:
        below = f"--total-timesteps {frames} is below the run's {saved.total_timesteps}"
        fail(f"--resume {run_dir}: {below}: a run is extended, never shortened")
    if saved.buffer_size == saved.total_timesteps:
        fail(
            f"--resume {run_dir}: its buffer is its length ({saved.buffer_size}, the preset's size where "
            f"--buffer-size is not given), and a run started with --total-timesteps {frames} would hold {frames}: "
            f"only a run started with a --buffer-size of its full length extends to the same bytes"
        )


def load_run_args(run_dir: str, args_type: type) -> Any:
    """The resolved Args a run recorded in its config.json."""
    if not os.path.isdir(run_dir):
        fail(f"--resume {run_dir}: no such run directory")
    if not os.path.isfile(os.path.join(run_dir, "config.json")):
        fail(f"--resume {run_dir}: no run there (it has no config.json)")
    try:  # a run from before --portable had nothing pinned
        return args_type(**{"portable": False, **read_config(run_dir)["args"]})
    except (OSError, ValueError, KeyError, TypeError) as error:
        fail(f"--resume {run_dir}: config.json is unreadable ({type(error).__name__}: {error})")


# ----------------------------------------------------------------------------- a flag's declaration
class Declared:
    """What an Args field's annotation declares beside its type, e.g. `Annotated[int, harness.POSITIVE] = 50`: a range
    that check_declared refuses values outside of in one line, or a mark (SPP_ONLY) that the script's checks and its
    shadow agent read. Declared once, with the flag: a flag added with one is checked without being named again."""

    def __init__(self, says: str, test: Optional[Callable[[Any], bool]] = None):
        self.says, self.test = says, test

    def __repr__(self) -> str:
        return f"Declared({self.says!r})"


POSITIVE = Declared("must be positive", lambda v: v > 0)  # `not v > 0` also refuses NaN
ABOVE_ZERO = Declared("must be > 0", lambda v: v > 0)
AT_LEAST_ZERO = Declared("must be >= 0", lambda v: v >= 0)
IN_UNIT = Declared("must lie in [0, 1]", lambda v: 0 <= v <= 1)
ONE_FLAG = tyro.conf.FlagCreatePairsOff  # a no_* field gives --no-consistency alone, not also --no-no-consistency
SPP_ONLY = Declared("changes SPP only (an ablation or variant): refused with --vanilla, off in the shadow's plain TD3")


@dataclasses.dataclass
class RunFlags:
    """The run's bookkeeping flags, the same in every script: its Args extends this (so they come first in --help)."""

    seed: int = 1
    """seed of torch, numpy, python, the envs and the action space"""
    run_dir: Optional[str] = None
    """where the run writes; default runs/{env}__{exp_name}__{seed}__{unix time}"""
    resume: Optional[str] = None
    """continue the run in this directory from its last checkpoint, bit for bit; other flags may be left out, and any
    given must match its config.json"""
    overwrite: bool = False
    """let a new run replace the run files (config, logs, checkpoint, model) of an earlier run in --run-dir"""
    checkpoint_every: Annotated[int, POSITIVE] = 10_000
    """env steps between checkpoints (networks, optimisers, buffer, RNGs, env state; SPP's lambda and normaliser) in
    run_dir/checkpoint/; a paper run loses at most about two minutes"""
    quiet: bool = False
    """no progress bar"""
    capture_video: bool = False
    """record the first episode of each evaluation to run_dir/videos/ as MP4 (headless: MUJOCO_GL=egl)"""
    track: bool = False
    """send the run to Weights & Biases too: its TensorBoard scalars, eval rows, config and videos (CleanRL's
    --track; needs `wandb login`, or WANDB_MODE=offline); a resumed run goes on in the same wandb run"""
    wandb_project_name: str = "spp-rl"
    """the wandb project of --track"""
    wandb_entity: Optional[str] = None
    """the wandb team or user of --track; None: your wandb account's default entity"""
    dry_run: bool = False
    """print the resolved config (the presets and the protocol's switches filled in) as JSON and exit"""
    torch_threads: Annotated[int, POSITIVE] = 1
    """torch intra-op threads (1 gives bit-for-bit reproducible runs)"""
    portable: bool = False
    """pin the kernels ATen, MKL, oneDNN and numpy choose, so that x86-64 CPUs with AVX2 give this run's bytes
    alike, at a cost in speed (docs/runs.md, "Portable results"); by default each library chooses for this CPU"""
    device: Literal["cpu", "cuda"] = "cpu"
    """where the networks and the replay buffer live"""


def declared(args_type: type, mark: Declared) -> list[str]:
    """The names of the Args fields whose annotation declares `mark`, in their order."""
    hints = typing.get_type_hints(args_type, include_extras=True)
    return [f.name for f in dataclasses.fields(args_type) if mark in getattr(hints[f.name], "__metadata__", ())]


def check_declared(args: Any) -> None:
    """What every script's Args declares, refused in one line: --env-kwargs, the ranges of its annotations (a field
    left None is not checked), any SPP_ONLY flag given with --vanilla, and a --device cuda that torch cannot see."""
    parse_env_kwargs(args.env_kwargs)
    for mark in (POSITIVE, ABOVE_ZERO, AT_LEAST_ZERO, IN_UNIT):
        for name in declared(type(args), mark):
            value = getattr(args, name)
            if value is not None and not mark.test(value):
                fail(f"--{name.replace('_', '-')} {mark.says}, got {value}")
    used = [f"--{n.replace('_', '-')}" for n in declared(type(args), SPP_ONLY) if getattr(args, n) not in (None, False)]
    if getattr(args, "vanilla", False) and used:
        fail(f"{', '.join(used)}: SPP only (App. E.1's ablations and the like), not with --vanilla")
    if args.device == "cuda" and not torch.cuda.is_available():
        fail("--device cuda asked for, but torch sees no CUDA device")


def parse_dims(flag: str, text: str) -> list[int]:
    """Indices like "0,1,2" or "0-12, 15" (spaces ignored), in their order: distinct, at least one, >= 0; one line
    saying what is wrong otherwise."""
    dims = []
    for part in text.replace(" ", "").split(","):
        ends = part.split("-") if re.fullmatch(r"\d+-\d+", part) else [part, part]
        if not all(end.isdigit() for end in ends) or int(ends[0]) > int(ends[1]):
            fail(f"{flag} {text!r}: {part!r} is not an index or a range like 0-12 (comma-separated, e.g. '0,1,2')")
        dims += range(int(ends[0]), int(ends[1]) + 1)
    if len(set(dims)) != len(dims):
        fail(f"{flag} {text!r} names a dim twice")
    return dims


# ----------------------------------------------------------------------------- the protocols' table
def from_table(args: Any, table: dict, family: str) -> Any:
    """args with each field left unset (None) taken from the run's column of a script's PROTOCOLS table: its family's
    values (its "<family> vanilla" ones for a vanilla run, where there are some) over its protocol's "all"."""
    parts = table[args.protocol]
    own = parts[f"{family} vanilla" if args.vanilla and f"{family} vanilla" in parts else family]
    return dataclasses.replace(args, **{k: v for k, v in {**parts["all"], **own}.items() if getattr(args, k) is None})


def table_help(name: str, tables: Callable[[], tuple[dict, dict]], derived: Optional[str] = None) -> Any:
    """--help's default of a field a script's PROTOCOLS table fills, read from it as --help is built: the paper's value
    in each of its tables (`tables`: the table and their names), then the authors' where it differs."""

    def hint(_default: str) -> str:
        protocols, names = tables()

        def column(protocol: str, part: str) -> dict:  # a part over "all"; a vanilla one the table lacks: its family's
            parts = protocols[protocol]
            return {**parts["all"], **parts.get(part, parts.get(part.removesuffix(" vanilla"), {}))}

        def shown(protocol: str, part: str) -> Optional[str]:
            if name not in protocols[protocol][part]:
                return None
            value, family = protocols[protocol][part][name], part.removesuffix(" vanilla")
            # the authors' where they differ from the paper's, a vanilla column where it differs from the family's
            like = column("paper", part) if protocol == "authors" else column("paper", family) if part != family else {}
            if value == like.get(name, "unset"):
                return None
            text = f"as {derived}" if value is None else f"{value:g}" if isinstance(value, float) else str(value)
            return text if part == "all" else f"{names.get(part, part) if protocol == 'paper' else part} {text}"

        paper, authors = ([s for p in protocols[k] if (s := shown(k, p))] for k in ("paper", "authors"))
        paper = list(dict.fromkeys(paper)) or [f"as {derived}"]  # one table can serve several families (Table 6)
        return f"(default: {', '.join(paper)}{'; --protocol authors: ' + ', '.join(authors) if authors else ''})"

    return tyro.conf.arg(help_behavior_hint=hint)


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
    """gym.make with --env-kwargs; one-line errors for unknown ids, kwargs it does not take, spaces SPP cannot use."""
    kwargs = parse_env_kwargs(env_kwargs)
    try:
        with warnings.catch_warnings():  # "is out of date": RunLog.open says why v4; -v0 and -v1 are two physics
            warnings.filterwarnings("ignore", r".*The environment \S+ is out of date", DeprecationWarning)
            env = gym.make(env_id, **kwargs, **({"render_mode": render_mode} if render_mode else {}))  # not every env
    except (gym.error.Error, ImportError) as error:  # ImportError: an id "module:Env-v0" whose module is missing
        close = difflib.get_close_matches(env_id, list(gym.registry.keys()), n=3, cutoff=0.6)
        hint = f"; close ids: {', '.join(close)}" if close else ""
        fail(f"cannot make env {env_id!r}: {str(error).splitlines()[0]}{hint}")
    except TypeError as error:  # a keyword the env's constructor does not take
        unknown = re.search(r"unexpected keyword argument '(\w+)'", str(error))
        what = f"keyword argument {unknown.group(1)!r}" if unknown else f"--env-kwargs ({error})"
        fail(f"env {env_id!r} does not take the {what} of --env-kwargs {env_kwargs}")
    for kind, space, user in (("observation", env.observation_space, "SPP"), ("action", env.action_space, "the agent")):
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            fail(f"env {env_id!r} has {kind} space {space}; {user} needs a flat Box")
    if not (np.isfinite(env.action_space.low).all() and np.isfinite(env.action_space.high).all()):
        fail(f"env {env_id!r} has unbounded actions {env.action_space}; the actor needs finite bounds")
    return env


class EpisodeRecorder(gym.Wrapper):
    """Records what brings the env back to this point of its episode: its RNG state before the episode's reset
    and the actions taken since. A resumed run replays them, which is exact for any env that is deterministic
    given its seed and actions (MuJoCo is) and reaches what a copy of the simulator's arrays would miss: the
    solver's warm start, the time limit's counter, an env's own Python state."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.reset_seed, self.reset_rng, self.taken = None, None, 0
        self.actions = np.zeros((1024, env.action_space.shape[0]), dtype=np.float64)
        self.single = np.zeros(1024, dtype=bool)  # the action came as float32 (an env may compute in its dtype)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        if options is not None:
            raise ValueError("EpisodeRecorder replays resets without options only")
        self.reset_seed, self.taken = seed, 0
        self.reset_rng = None if seed is not None else self.env.unwrapped.np_random.bit_generator.state
        return self.env.reset(seed=seed)

    def step(self, action: np.ndarray):
        if self.taken == len(self.actions):  # a longer episode than any before: double the record
            self.actions, self.single = (np.concatenate([a, np.zeros_like(a)]) for a in (self.actions, self.single))
        self.actions[self.taken], self.single[self.taken] = action, action.dtype == np.float32
        self.taken += 1
        return self.env.step(action)

    def state(self) -> dict:
        episode = {"reset_seed": self.reset_seed, "reset_rng": self.reset_rng}
        return {**episode, "actions": self.actions[: self.taken].copy(), "single": self.single[: self.taken].copy()}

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
    agent: Any, env: gym.Env, episodes: int, trajectories: bool = False, video: Optional[str] = None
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
    columns, trajectory = {"episode": np.int64, "obs": np.float64, "targets": np.float32, "next_obs": np.float64}, None
    if trajectories:
        trajectory = {name: np.array(c, dtype=columns[name]) for name, c in zip(columns, zip(*steps), strict=True)}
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
        why = f"{type(error).__name__}: {first_line(error)}"
        fail(f"--capture-video: {env_id} cannot render here ({why}); without a display, set MUJOCO_GL=egl (or osmesa)")


# ----------------------------------------------------------------------------- run directory and logs
def versions() -> dict:
    import mujoco

    commit = None
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        here = os.path.dirname(os.path.abspath(__file__))
        done = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
        commit = done.stdout.strip() or None
    packages = {"python": platform.python_version(), "torch": torch.__version__, "gymnasium": gym.__version__}
    return {**packages, "mujoco": mujoco.__version__, "numpy": np.__version__, "git_commit": commit}


def machine() -> dict:
    """The CPU and the kernels this run computes with: what its low bits depend on (docs/runs.md)."""
    cpu = {}
    with contextlib.suppress(OSError), open("/proc/cpuinfo") as f:
        for line in f:
            key, _, value = line.partition(":")
            cpu.setdefault(key.strip(), value.strip())
    build = torch.__config__.show()
    blas = re.search(r"BLAS_INFO=(\w+)", build)
    libraries = [line.strip(" -") for line in build.splitlines() if re.search(r"Math Kernel|OpenBLAS|MKL-DNN", line)]
    numpy_dispatch = None
    with contextlib.suppress(ImportError):
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

        numpy_dispatch = [name for name in __cpu_dispatch__ if __cpu_features__.get(name)]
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
        config = read_config(run_dir)
        then, now, before, after = config["machine"], machine(), config["versions"], versions()
        same_cpu = all(then[k] == now[k] for k in ("cpu", "cpu_flags", "torch_cpu_capability", "blas_libraries"))
        packages = [f"{k} {before.get(k)} -> {v}" for k, v in after.items() if k != "git_commit" and before.get(k) != v]
        if same_cpu and not packages:
            return
        isa = "torch_cpu_capability"
        where = f"this resume runs on {now['cpu']} ({now[isa]}), the run began on {then['cpu']} ({then[isa]})"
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
    eval.csv holds only what the seed determines (TensorBoard's events carry the wall time), so a resumed run and an
    uninterrupted one compare byte for byte."""

    EVAL_HEADER = ["env_step", "return_mean", "return_std", "success_rate"]
    # timing.csv: what the frames cost. env_step counts as eval.csv's does (frames: an authors' SPP run's CM
    # pre-training steps are none), steps_taken every env step. wall_s counts from the start, across resumes (the clock
    # goes on from the checkpoint's); cpu_s is this process's CPU time since the row before (empty where that row came
    # from another process), load1 the 1-minute load average: a window whose cpu_s is below its wall time ran beside
    # other work. Before issue 45 the first two columns were env_step (steps taken) and frame: open() converts them.
    TIMING_HEADER = ["env_step", "steps_taken", "wall_s", "cpu_s", "load1"]
    TIMING_EVERY = 25_000
    RUN_FILES = ["config.json", "eval*.csv", "timing.csv", "model*.pt", "checkpoint", "trajectories", "videos"]
    RUN_FILES += ["events.out.tfevents.*", "wandb", "wandb_id"]

    def __init__(self, args: Any, extra: dict):
        env_name = args.env.replace("/", "_").replace(":", "_")
        self.dir = args.run_dir or os.path.join("runs", f"{env_name}__{args.exp_name}__{args.seed}__{int(time.time())}")
        self.resumed, self.writer, self.eval_files, self.eval_csvs = args.resume is not None, None, {}, {}
        self.timing_file, self.env_id, self.quiet, self.cpu_carried = None, args.env, args.quiet, None
        self.track, self.wandb = (args.wandb_project_name, args.wandb_entity) if args.track else None, None
        if self.resumed:
            self.lock = DirLock(self.dir)
            note_machine_change(self.dir)
        else:
            self.claim(args, extra)

    def claim(self, args: Any, extra: dict) -> None:
        """A new run's directory: refused where an earlier run left its files, unless --overwrite says replace them.
        Other files (a launcher's log, say) are left alone."""
        try:
            os.makedirs(self.dir, exist_ok=True)
        except OSError as error:
            fail(f"cannot write the run directory {self.dir}: {error.strerror}")
        self.lock = DirLock(self.dir)  # before anything in it is looked at or replaced
        earlier = sorted(p for name in self.RUN_FILES for p in glob.glob(os.path.join(glob.escape(self.dir), name)))
        if earlier and not args.overwrite:
            held = dict.fromkeys("events.out.tfevents.*" if ".tfevents." in p else os.path.basename(p) for p in earlier)
            fail(
                f"run directory {self.dir} already holds a run ({', '.join(held)}); "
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

    def goes_on(self, state: Optional[dict], args: Any, offset: int) -> bool:
        """At a resume, before anything is restored (a refusal leaves the run as it was): whether the run trains on. A
        finished run does where --total-timesteps asks for more frames, and its last evaluation, at the frame it ended
        on, must be one that a run started with the new length makes on its own schedule too."""
        if state is None and any(glob.glob(os.path.join(glob.escape(self.dir), n)) for n in ("FINISHED", "model*.pt")):
            # a finished run copied without its checkpoint (results/ keeps none): a new start would rewrite eval.csv
            fail(
                f"--resume {self.dir}: the run finished, and its checkpoint/ is not here (it stays on the machine "
                f"that ran it): there is nothing to carry on from"
            )
        if state is not None and state["finished"]:
            frame = state["step"] - offset
            if frame >= args.total_timesteps:
                print(f"the run in {self.dir} finished at env step {frame}; nothing to resume")  # eval.csv's count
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

    def extend(self, state: Optional[dict], args: Any) -> None:
        """After goes_on() and a restore that succeeded: the new length goes into config.json, then model*.pt and
        benchmark.py's FINISHED marker of a finished run go (the run is unfinished). In that order, so a kill in
        between leaves a run that says its new length and still holds the old end's files, which the next resume
        removes, never one at its old length without its model.pt."""
        path, config = os.path.join(self.dir, "config.json"), read_config(self.dir)
        if config["args"]["total_timesteps"] != args.total_timesteps:
            extended = {"from": config["args"]["total_timesteps"], "to": args.total_timesteps}
            config["args"]["total_timesteps"] = args.total_timesteps
            config["extended"] = [*config.get("extended", []), extended]
            write_atomically(path, lambda f: f.write(json.dumps(config, indent=2).encode()))
        if state is not None and state["finished"]:
            for name in ["FINISHED", *(os.path.basename(p) for p in glob.glob(os.path.join(self.dir, "model*.pt")))]:
                with contextlib.suppress(FileNotFoundError):
                    os.remove(os.path.join(self.dir, name))

    def open(
        self, step: int, elapsed: float, evals: tuple[str, ...] = ("eval",), env_step: Optional[int] = None
    ) -> None:
        """Start the logs, or continue them at a checkpoint's step: each eval file keeps its rows up to `step`
        (timing.csv up to `env_step`), and TensorBoard drops the events a killed run logged after it."""
        from torch.utils.tensorboard import SummaryWriter

        env_step = step if env_step is None else env_step
        logs = [("timing", self.TIMING_HEADER, env_step)] + [(name, self.EVAL_HEADER, step) for name in evals]
        for name, header, last in logs:
            path, rows = os.path.join(self.dir, f"{name}.csv"), []
            if self.resumed and os.path.exists(path):
                with open(path, newline="") as f:
                    head, *rows = list(csv.reader(f)) or [[]]
                # taken: the column that holds steps taken; old: timing.csv's earlier form (steps taken, then frames)
                taken, old = int(header is self.TIMING_HEADER), header is self.TIMING_HEADER and head[1:2] == ["frame"]
                rows = [[r[1], r[0], *r[2:]] if old else r for r in rows if len(r) > taken]
                rows = [r for r in rows if r[taken].isdigit() and int(r[taken]) <= last]
            write_atomically(path, lambda f: f.write(csv_text([header, *rows]).encode()))
            if header is self.TIMING_HEADER:
                self.timing_file, self.timed, self.cpu_at = open(path, "a", newline=""), env_step, self.cpu_carried
            else:
                self.eval_files[name] = open(path, "a", newline="")
                self.eval_csvs[name] = csv.writer(self.eval_files[name])
        self.writer = SummaryWriter(self.dir, purge_step=step + 1 if self.resumed else None)
        if self.track:
            self.wandb = start_wandb(self.dir, *self.track)
        if not self.resumed:
            table = "\n".join(f"|{k}|{v}|" for k, v in read_config(self.dir)["args"].items())
            self.writer.add_text("hyperparameters", f"|param|value|\n|-|-|\n{table}")
        self.start = time.time() - elapsed
        if re.search(r"\bv4$", self.env_id):  # once, where the run trains, in place of gymnasium's warning (make_env)
            note = "the v4 MuJoCo envs keep the observations of the v2/v3 envs the paper ran"
            print(f"note: {self.env_id}, not v5: {note}", file=sys.stderr)
        if not rows:
            self.timing_row(env_step, step)

    def timing(self, env_step: int, frame: int, last: bool = False) -> None:
        """Called at every env step: rows at frame 0 (after any pre-training), each TIMING_EVERY frames and the last
        step. It reads clocks only, so eval.csv and model.pt are as without it."""
        if env_step > self.timed and (last or frame >= 0 and frame % self.TIMING_EVERY == 0):
            self.timing_row(env_step, max(frame, 0))

    def timing_row(self, env_step: int, frame: int) -> None:
        cpu, load = time.process_time(), f"{os.getloadavg()[0]:.2f}" if hasattr(os, "getloadavg") else ""
        window = "" if self.cpu_at is None else f"{cpu - self.cpu_at:.1f}"
        self.timing_file.write(csv_text([[frame, env_step, f"{time.time() - self.start:.1f}", window, load]]))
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
            self.wandb.log({f"{name}/{c}": v for c, v in zip(self.EVAL_HEADER[1:], row[1:])}, step=step)

    def attach_video(self, path: str, step: int, files: str = "") -> None:
        if self.wandb is not None and os.path.exists(path):
            import wandb

            self.wandb.log({f"videos{files}": wandb.Video(path, format="mp4")}, step=step)

    def save_trajectory(self, step: int, trajectory: dict, target_dims: list[int], files: str = "") -> None:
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
    """--track's wandb run: run_dir/wandb_id keeps its id for a resume to go on in it; wandb is imported only here."""
    try:
        import wandb
    except ImportError:
        fail("--track needs wandb (pip install wandb)", code=1)
    id_path = os.path.join(run_dir, "wandb_id")
    if os.path.exists(id_path):
        with open(id_path) as f:
            id_ = f.read().strip()
    else:
        id_ = os.urandom(4).hex()  # wandb ids: lowercase letters and digits
        write_atomically(id_path, lambda f: f.write(id_.encode()))
    saved = read_config(run_dir)
    config = dict(saved["args"])  # the resolved Args, then the rest: versions, dims; a name Args has too gets "_used"
    config.update({(k if k not in config else f"{k}_used"): v for k, v in saved.items() if k != "args"})
    try:
        name = os.path.basename(os.path.abspath(run_dir))
        return wandb.init(project=project, entity=entity, id=id_, resume="allow", name=name, dir=run_dir, config=config)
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
            holder = f"pid {pid}" if (pid := lock_holder(path)) else "it holds the lock"
            in_use = f"run directory {path} is in use by another run ({holder})"
            fail(f"{in_use}; wait for it to end, or stop it (SIGTERM: it checkpoints and exits)", code=1)
        self.release = weakref.finalize(self, os.close, fd)  # also when a run ends by an exception


def lock_holder(path: str) -> Optional[int]:
    """The pid that holds an flock on `path`, from Linux's /proc/locks; None where that cannot be told."""
    with contextlib.suppress(OSError, ValueError):
        st = os.stat(path)
        inode = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
        with open("/proc/locks") as f:
            for fields in map(str.split, f):
                if "FLOCK" in fields and inode in fields:
                    return int(fields[fields.index(inode) - 1])
    return None


def read_config(run_dir: str) -> dict:
    with open(os.path.join(run_dir, "config.json")) as f:
        return json.load(f)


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
# anywhere (a shared folder, a download) cannot run code on the machine that resumes it.
CHECKPOINT_VERSION = 4  # the format names it and the algorithm: another version's or script's is refused by name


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
            missing = like.keys() - value.keys()
            odd = sorted(map(str, missing)) or sorted(map(str, value.keys() - like.keys()))
            raise BadCheckpoint(f"{where} {'lacks' if missing else 'has an unknown'} entry {odd[0]!r}")
        for key in like:
            check_like(value[key], like[key], f"{where}.{key}", any_rows)
    elif isinstance(like, (torch.Tensor, np.ndarray)):
        if type(value) is not type(like):
            raise BadCheckpoint(f"{where} is a {type(value).__name__}, not a {type(like).__name__}")
        rows = any_rows or (like.ndim > 0 and like.shape[0] == 0)
        shape, expected = tuple(value.shape), tuple(like.shape)
        if value.dtype != like.dtype or len(shape) != len(expected) or shape[rows:] != expected[rows:]:
            raise BadCheckpoint(f"{where} is {value.dtype} {list(shape)}, not {like.dtype} {list(expected)}")
    elif isinstance(like, (tuple, list)):
        if isinstance(like, tuple) and not (isinstance(value, tuple) and len(value) == len(like)):
            raise BadCheckpoint(f"{where} is not a tuple of {len(like)}")
        if isinstance(like, list) and not isinstance(value, list):
            raise BadCheckpoint(f"{where} is a {type(value).__name__}, not a list")
        for i, item in enumerate(value if like else []):  # a tuple's items each like their own, a list's its first
            check_like(item, like[i] if isinstance(like, tuple) else like[0], f"{where}[{i}]", any_rows)
    elif type(value) is not type(like) and not (type(like) is float and type(value) is int):
        raise BadCheckpoint(f"{where} is a {type(value).__name__}, not a {type(like).__name__}")


def check_moments(optimizer: torch.optim.Optimizer, saved: dict, where: str) -> None:
    """An optimiser's saved moments must have their parameters' shapes and dtypes: torch would cast or fail later."""
    params = [p for group in optimizer.param_groups for p in group["params"]]
    for i, moments in saved["state"].items():
        if not (isinstance(i, int) and 0 <= i < len(params) and isinstance(moments, dict)):
            raise BadCheckpoint(f"{where}.state has an entry {i!r} for no parameter")
        p = params[i]
        for key, m in moments.items():
            if not isinstance(m, torch.Tensor) or m.ndim and (m.shape, m.dtype) != (p.shape, p.dtype):
                raise BadCheckpoint(f"{where}.state.{i}.{key} does not match its parameter {p.dtype} {list(p.shape)}")


class Checkpoints:
    """run_dir/checkpoint/: state.pt (everything but the replay buffers' rows) and the rows in chunks, buffer/*.npz. A
    checkpoint writes only the rows stored since the one before, so its cost does not grow with the buffer; state.pt
    names the chunks that rebuild each buffer, oldest first. Files are written atomically and state.pt last, so a crash
    leaves the previous checkpoint whole; load() checks the chunks too (np.load, no pickles)."""

    def __init__(self, run_dir: str, algorithm: str):
        """algorithm: the script's name without .py (`spp_td3`), which the format records."""
        self.format = {"algorithm": algorithm, "version": CHECKPOINT_VERSION}
        self.dir = os.path.join(run_dir, "checkpoint")
        self.state_path, self.chunk_dir = os.path.join(self.dir, "state.pt"), os.path.join(self.dir, "buffer")
        self.chunks: dict[str, list[tuple[str, int]]] = {}  # per buffer: (file, transitions stored when written)
        self.saved_added, self.step = {}, 0  # saved_added: each buffer's `added` at the last checkpoint

    def save(self, state: dict, buffers: dict[str, Any]) -> None:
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
        payload = to_plain({"format": self.format, **state, "buffers": counters, "chunks": self.chunks})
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

    def load(self, buffers: dict[str, Any], like: Optional[dict] = None) -> Optional[dict]:
        """The last checkpoint's state, its rows written into `buffers`; None where there is none yet. like: the
        state this run would save now (what save() is given), which the loaded one must match entry for entry
        (without it, as analysis/ reads a buffer, only the buffers' part is checked)."""
        if not os.path.exists(self.state_path):
            return None
        try:
            plain = torch.load(self.state_path, map_location="cpu", weights_only=True)
        except Exception as error:  # a truncated or foreign file fails in many ways, all of them the same to a user
            why = f"is unreadable ({type(error).__name__}: {first_line(error)}); start"
            if isinstance(error, pickle.UnpicklingError) and zipfile.is_zipfile(self.state_path):  # torch.save's
                why = (
                    "holds objects beyond tensors and plain values (a checkpoint of an older version of this script, "
                    "or not one it wrote); nothing in it was run. Start"
                )
            fail(f"checkpoint {self.state_path} {why} the run again with --overwrite", code=1)
        rows_like = {name: buffer.rows_since(buffer.added) for name, buffer in buffers.items()}
        with self.refusing():
            written = plain.get("format") if isinstance(plain, dict) else None
            if written != self.format:
                raise BadCheckpoint(
                    f"its format is {written!r}, not {self.format!r}: another script's checkpoint, or another version's"
                )
            if like is not None:  # a checkpoint from before the CPU count resumes, its next timing row without one
                plain.setdefault("cpu", None)
            now = {name: buffer.counters() for name, buffer in buffers.items()}
            template = {"format": self.format, **(like or {}), "buffers": now, "chunks": {name: [] for name in buffers}}
            if like is None:  # a reader of some of the buffers (analysis/): their entries alone
                plain = {"format": written, **{key: plain.get(key) for key in ("buffers", "chunks", "step")}}
                for part in ("buffers", "chunks"):
                    if isinstance(plain[part], dict):
                        plain[part] = {name: plain[part].get(name) for name in buffers}
                template["step"] = 0
            check_like(plain, to_plain(template), "state")
            state = from_plain(plain)
            for name, buffer in buffers.items():
                saved = state["buffers"][name]
                fits = 0 <= saved["ptr"] < buffer.slots and 0 <= saved["size"] <= min(buffer.slots, saved["added"])
                if not (fits and all(0 <= i < saved["finals_rows"] for i in saved["free_finals"])):
                    raise BadCheckpoint(f"state.buffers.{name} does not fit a buffer of {buffer.slots} rows: {saved}")
                buffer.load_counters(saved)
                for entry in state["chunks"][name]:
                    pair = isinstance(entry, tuple) and len(entry) == 2 and isinstance(entry[0], str)
                    if not (pair and re.fullmatch(rf"{re.escape(name)}-\d{{12}}-\d{{12}}\.npz", entry[0])):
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
            why = f"{type(error).__name__}: {first_line(error)}"
            resumes = f"is not one this version of {self.format['algorithm']}.py resumes ({why})"
            fail(f"checkpoint {self.state_path} {resumes}; start the run again with --overwrite", code=1)


def first_line(error: BaseException) -> str:
    return (str(error).splitlines() or [""])[0]


def rng_states(envs: list[gym.Env], eval_envs: list[gym.Env]) -> dict:
    """Every random stream the run draws from; a training env's own comes back with its episode's replay."""
    states = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}
    states["cuda"] = torch.cuda.get_rng_state_all() if torch.cuda.is_initialized() else None
    states["action_spaces"] = [env.action_space.np_random.bit_generator.state for env in envs + eval_envs]
    states["eval_envs"] = [env.unwrapped.np_random.bit_generator.state for env in eval_envs]
    return states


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
    """What a resume brings back of the agent, found by type over its attributes (so that what an agent gains is
    checkpointed unnamed): the state_dict of every module, optimiser and other object that has one (the normaliser),
    every tensor that requires grad (lambda's p, SAC's log alpha), every int counter (TD3's critic steps). The
    constructor rebuilds constants and scratch tensors; model.pt, the networks a user loads, is its own state_dict()."""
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


def checkpoint_state(learners: list, elapsed: float, finished: bool = False, cpu: Optional[float] = None) -> dict:
    """What a checkpoint holds besides the buffers; at a resume, what the loaded one is checked against."""
    saved = {}
    for learner in learners:
        agent, loop = agent_state(learner.agent), dataclasses.asdict(learner.loop)
        episode = learner.env.state() if learner.env is not None else None
        saved[learner.name] = {"agent": agent, "loop": loop, "obs": learner.obs, "episode": episode}
    rng = rng_states([x.env for x in learners if x.env is not None], [x.eval_env for x in learners])
    state = {"step": learners[0].loop.step, "finished": finished, "elapsed": elapsed, "learners": saved, "rng": rng}
    return {**state, "cpu": cpu}  # cpu: CPU seconds since timing.csv's last row (None: none yet), for a resume


def save_checkpoint(checkpoints: Checkpoints, learners: list, run: RunLog, finished: bool = False) -> None:
    cpu = None if run.cpu_at is None else time.process_time() - run.cpu_at
    checkpoints.save(checkpoint_state(learners, time.time() - run.start, finished, cpu), buffers_of(learners))


def restore(state: dict, learners: list, env_id: str) -> None:
    """Bring agents, envs and random streams back to the checkpoint (the buffers are back already)."""
    for learner in learners:
        saved = state["learners"][learner.name]
        load_agent_state(learner.agent, saved["agent"])
        learner.loop = type(learner.loop)(**saved["loop"])
        if learner.env is not None:
            learner.obs = learner.env.replay(saved["episode"])
            if not np.array_equal(learner.obs, saved["obs"]):
                why = f"replaying the episode's {len(saved['episode']['actions'])} actions did not bring {env_id} back"
                fail(f"{why} to its checkpointed state: the env is not deterministic given its seed and actions", 1)
    set_rng_states(state["rng"], [x.env for x in learners if x.env is not None], [x.eval_env for x in learners])


# ----------------------------------------------------------------------------- the replay buffer's storage
class Batch(NamedTuple):
    obs: torch.Tensor  # s_t
    actions: torch.Tensor  # a_t, the executed action
    rewards: torch.Tensor  # r_{t+1}
    next_obs: torch.Tensor  # s_{t+1}, the true final observation at a truncation
    terminations: torch.Tensor  # 1.0 where s_{t+1} is terminal (not where the episode was only truncated)

    def split(self, size: int) -> list[Batch]:
        return [Batch(*parts) for parts in zip(*(field.split(size) for field in self))]


class ReplayBuffer:
    """Preallocated D of (s_t, a_t, r_{t+1}, s_{t+1}, terminated) on the run's device, each state stored once. Row t of
    one tensor holds s_t, a_t, r_{t+1} and the termination flag; s_{t+1} is the s of row t + 1. Where an episode ends,
    row t + 1 starts the next episode, so s_{t+1} (the last state, kept even at a truncation) goes to a small side table
    of final states instead. Algorithms 1-3 also store the plan z_t, but no update reads it (the critic takes the
    executed a_t, eq. 3; the CM and eq. 1b take s_{t+1}), so it is left out. mode "stop": once full, collection stops
    (Algs. 1-3, "if buffer D is not full"); "fifo": a ring (Table 5; D3G's utils.py ReplayBuffer)."""

    def __init__(self, capacity: int, obs_dim: int, action_dim: int, mode: str, device: torch.device):
        self.capacity, self.mode, self.device = capacity, mode, device
        self.slots = capacity + 1  # one more row than transitions: the newest s_{t+1} lives in the row after it
        widths = [obs_dim, action_dim, 1, 1]  # s_t, a_t, r_{t+1}, terminated
        self.rows = torch.zeros((self.slots, sum(widths)), dtype=torch.float32, device=device)
        self.fields = [slice(end - width, end) for end, width in zip(np.cumsum(widths).tolist(), widths)]
        self.staging = torch.zeros(sum(widths), dtype=torch.float32)  # a step's row, copied to D in one go
        self.staged = [self.staging.numpy()[field] for field in self.fields]  # numpy views: writing allocates nothing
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
        self.final_host[i] = self.final_of[i] = final
        self.ptr, self.size, self.added = after, min(self.size + 1, self.capacity), self.added + 1

    def get(self, age: torch.Tensor) -> Batch:
        """The transitions `age` steps before the newest (0 = the newest), for age in [0, size)."""
        i = (self.ptr - 1 - age) % self.slots
        picked = self.rows[i]  # one gather; the fields are views of it
        obs, actions, rewards, terminations = (picked[:, field] for field in self.fields)
        final = self.final_of[i]
        ended = (final >= 0).unsqueeze(1)
        next_obs = torch.where(ended, self.finals[final.clamp(min=0)], self.obs[(i + 1) % self.slots])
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
        rows = self.rows[torch.from_numpy(ring).to(self.device)].cpu().numpy()
        return {"first": np.array(first), "rows": rows, "final_of": final, "finals": self.finals[ended].cpu().numpy()}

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
        counts = {"ptr": self.ptr, "size": self.size, "added": self.added}
        return {**counts, "finals_rows": len(self.finals), "free_finals": list(self.free_finals)}

    def load_counters(self, state: dict) -> None:
        """Counters first, then the chunks (write_rows): the side table must have its saved size."""
        self.ptr, self.size, self.added, self.free_finals = (state[k] for k in ("ptr", "size", "added", "free_finals"))
        self.finals = torch.zeros((state["finals_rows"], self.finals.shape[1]), dtype=torch.float32, device=self.device)


# ----------------------------------------------------------------------------- the optimiser's step
class FusedAdam(torch.optim.Adam):
    """torch.optim.Adam(fused=True) whose step() calls the fused kernel itself: the same kernel, arguments and state
    (checkpoints are torch.optim.Adam's), without Optimizer.step's per-call bookkeeping (hooks, profiler scope,
    regrouping by device and dtype), which at these network sizes costs about as much as the kernel: one update block's
    optimiser steps (50 critic, 25 actor, 200 CM) take 84 ms with it and 105 ms with Adam(fused=True) here, the
    parameters bitwise equal (`python benchmarks/optimizer_step.py --rounds 30`, two trainings beside it)."""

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
            grads, states = [p.grad for p in params], [self.state[p] for p in params]  # one state lookup per param
            steps, *moments = ([state[key] for state in states] for key in ("step", "exp_avg", "exp_avg_sq"))
            torch._foreach_add_(steps, 1)
            beta1, beta2 = group["betas"]
            hyper = dict(lr=group["lr"], beta1=beta1, beta2=beta2, weight_decay=group["weight_decay"], eps=group["eps"])
            torch._fused_adam_(params, grads, *moments, [], steps, amsgrad=False, maximize=False, **hyper)


# ----------------------------------------------------------------------------- the loop's bookkeeping
def to_floats(stats: dict) -> dict[str, float]:
    """An update block's statistics (one-element tensors or plain numbers) as floats, with one host sync for all."""
    tensors = {}
    for name, value in stats.items():
        if torch.is_tensor(value):
            if value.numel() != 1:
                raise TypeError(f"statistic {name!r} has shape {tuple(value.shape)}: log one number (e.g. its mean)")
            tensors[name] = value.detach().reshape(()).float()
    synced = dict(zip(tensors, torch.stack(list(tensors.values())).tolist())) if tensors else {}
    return {name: synced[name] if name in synced else float(value) for name, value in stats.items()}


def evaluate_learner(learner: Any, run: RunLog, args: Any, shown: int, step: int, target_dims: list[int]) -> None:
    """One learner's evaluation (--eval-episodes deterministic episodes): eval file, scalars, video, trajectories."""
    video = run.video_path(shown, learner.files) if args.capture_video else None
    try:
        result = evaluate(learner.agent, learner.eval_env, args.eval_episodes, args.save_eval_trajectories, video)
    except FloatingPointError as error:
        raise FloatingPointError(f"{error} at env step {step}") from None
    run.eval_row(shown, result.returns, result.success_rate, name=f"eval{learner.files}")
    learner.loop.last_eval = float(np.mean(result.returns))
    learner.scalars(run, {"charts/eval_return": learner.loop.last_eval}, shown)
    if result.success_rate is not None:
        learner.scalars(run, {"charts/eval_success_rate": result.success_rate}, shown)
    if args.capture_video:
        run.attach_video(video, shown, learner.files)
    if args.save_eval_trajectories:
        run.save_trajectory(shown, result.trajectory, target_dims, learner.files)


def resumed(args: Any, run: RunLog, checkpoints: Checkpoints, learners: list, offset: int) -> Optional[float]:
    """--resume: the learners as their last checkpoint left them; the run's elapsed seconds, None where it is done."""
    state = checkpoints.load(buffers_of(learners), like=checkpoint_state(learners, 0.0))
    if not run.goes_on(state, args, offset):
        return None
    if state is None:
        print(f"{run.dir} has no checkpoint yet: the run starts again from env step 0", file=sys.stderr)
    else:
        with checkpoints.refusing():
            restore(state, learners, args.env)
        if state["cpu"] is not None:  # the next timing.csv row counts the CPU time since the row before, as unresumed
            run.cpu_carried = time.process_time() - state["cpu"]
    run.extend(state, args)  # only now: a refused restore leaves the run directory as it was
    return 0.0 if state is None else state["elapsed"]


class Progress:
    """The progress bar on stderr (none with --quiet): frames as eval.csv counts them (an authors' SPP run's CM
    pre-training steps, `offset`, shown beside them while they run), env steps per second and the last evaluation."""

    def __init__(self, args: Any, step: int, run: RunLog, every: int, offset: int = 0):
        self.bar, self.every, self.run, self.offset = None, every, run, offset  # every: env steps between updates
        if not args.quiet:
            from tqdm import tqdm

            shape = "{l_bar}{bar}| {n_fmt}/{total_fmt} frames [{elapsed}<{remaining}{postfix}]"  # SPS: the rate
            self.bar = tqdm(total=args.total_timesteps, initial=max(step - offset, 0), bar_format=shape)

    def show(self, step: int, loop: Any, finished: bool) -> None:
        if self.bar is not None and (step % self.every == 0 or finished):
            early = {"pretraining": f"{step}/{self.offset}"} if step < self.offset else {}
            shown = {"SPS": int(step / (time.time() - self.run.start))}
            if not np.isnan(loop.last_eval):  # before the first evaluation, no eval= (rather than eval=nan)
                shown["eval"] = f"{loop.last_eval:.1f}"
            self.bar.set_postfix(shown | early, refresh=bool(early))
            frame = max(step - self.offset, 0)
            if finished:  # the bar's last line is close()'s, with the last evaluation: drawn once, at 100% (the
                self.bar.n = self.bar.total = frame  # authors' last epoch may end past the budget: it waits till then)
            elif frame < self.bar.total:
                self.bar.update(frame - self.bar.n)


# ----------------------------------------------------------------------------- signals
class StopRequests:
    """SIGTERM, SIGUSR1 (what SLURM sends before it preempts a job) and Ctrl-C ask the run to stop after the
    current env step with a checkpoint, rather than die mid-write. A second Ctrl-C stops at once."""

    SIGNALS = (signal.SIGTERM, signal.SIGUSR1, signal.SIGINT)

    def __init__(self):
        self.signal, self.previous = None, {}  # signal: the first stop request, a signal.Signals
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


class Session:
    """A run's end, however it comes, around the script's loop: a stop request (StopRequests; the loop checkpoints and
    leaves) exits 128 + the signal with the command that resumes it; a FloatingPointError (a non-finite loss or
    observation), a second Ctrl-C or a disk that cannot be written exits in one line, what the run wrote so far kept.
    The handlers, progress bar, envs, logs and lock are closed first, in that order; other exceptions propagate."""

    def __init__(self, run: RunLog, checkpoints: Checkpoints, learners: list, script: str):
        self.run, self.checkpoints, self.learners, self.script = run, checkpoints, learners, os.path.basename(script)
        self.stop, self.progress = StopRequests(), None  # progress: the script's Progress, once it starts one

    def __enter__(self) -> Session:
        return self

    def at(self, step: int) -> str:
        """where the run is, counted as eval.csv counts (an authors' SPP run's CM pre-training steps are no frames)"""
        offset = self.progress.offset if self.progress is not None else 0
        return f"at env step {step - offset}" if step >= offset else f"in the CM pre-training (step {step} of {offset})"

    def __exit__(self, kind, error, traceback) -> bool:
        run, step = self.run, self.learners[0].loop.step
        stopped, last = None, f"the last checkpoint is {self.at(self.checkpoints.step)}"  # stopped: (message, code)
        if isinstance(error, FloatingPointError):
            stopped = (f"{error}; stopped", 1)
        elif isinstance(error, KeyboardInterrupt):
            stopped = (f"interrupted; {last}", 130)
        elif isinstance(error, OSError):  # a full or read-only disk: what was written before stays
            stopped = (f"cannot write to {error.filename or run.dir}: {error.strerror}; {last}", 1)
        self.stop.restore()
        if self.progress is not None and self.progress.bar is not None:
            self.progress.bar.close()
        for learner in self.learners:
            learner.eval_env.close()
            if learner.env is not None:
                learner.env.close()
        run.close()
        if stopped:
            fail(f"{stopped[0]}; what the run wrote so far is in {run.dir}", code=stopped[1])
        if error is None and self.stop.signal is not None:
            resume = f"continue with: python {self.script} --resume {run.dir}"
            print(f"stopped by {self.stop.signal.name} {self.at(step)} with a checkpoint; {resume}", file=sys.stderr)
            sys.exit(128 + self.stop.signal.value)
        if error is None and not run.quiet:
            print(f"run written to {run.dir}")
        return False
