"""Run the paper's experiment grids (Figures 3-7) or your own, on this machine or on a SLURM cluster.

A grid is env x script x mode x seed; every run is one `python spp_X.py ...` process with one torch thread. The
suites, their algorithms and their sizes are listed at the end of --help, read from the suite tables themselves.

    python benchmark.py --suite fig3 --dry-run                        # Figure 3's commands, one per line
    python benchmark.py --suite fig3 --envs Ant-v4 --scripts spp_ddpg spp_td3 --seeds 1-3 --total-timesteps 200000
    python benchmark.py --suite fig4 --launcher slurm --slurm-partition cpu --slurm-time 1440
    python benchmark.py --suite custom --envs PointGoal-v0 --scripts spp_td3 -- --random-samples 5000
    python plot.py runs/fig3

Each run writes to OUT/{env}__{algo}__{seed}/ (algo: spp_td3, td3, spp_sac, ...) and logs its output to
OUT/logs/{env}__{algo}__{seed}.log, so the same command again picks the grid up where it stopped: a finished run
(model.pt, or the FINISHED marker benchmark.py writes beside it, which results/ keeps in git) is never run twice, a
preempted or failed one with a checkpoint resumes from it (--resume), one that left files but no checkpoint starts again
(--overwrite), the others start. Flags after `--` go to every run that starts fresh; a resumed run goes on with the
flags it was started with.

The same command with a larger --total-timesteps extends the grid: a run whose config.json plans fewer env steps,
finished or stopped, goes on to the new length with `--resume RUN_DIR --total-timesteps N` (the status line says
"extend"; --dry-run shows the commands), and ends with the bytes of a run started with N where the script can promise
them (it refuses in one line where it cannot: a buffer preset to the old length, an evaluation off the schedule at the
old end; that run is then reported failed, as a refused resume is, and the grid goes on). A finished run that is
longer than the grid's length is left alone (never shortened) and said so. A finished run whose checkpoint/ is not
here (a committed run in a clone) cannot go on: it is refused in one line, left as it is, and the rest of the grid
runs; the exit status is then 1. A run whose files differ from its FINISHED marker stops the grid before anything
starts, extension or not. Without --total-timesteps (the paper protocol's own lengths) nothing is extended.

    python benchmark.py --suite fig4 --protocol authors --total-timesteps 100000 --out runs/f4 -- --buffer-size 3000000
    python benchmark.py --suite fig4 --protocol authors --total-timesteps 200000 --out runs/f4 -- --buffer-size 3000000

(the buffer given at the start, the authors' full length, so that the 100k runs hold what 200k runs would).
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import fcntl
import hashlib
import json
import os
import re
import select
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Literal, Optional

import analysis
import plot
from analysis import fail

ROOT = os.path.dirname(os.path.abspath(__file__))
SCRIPTS = ("spp_ddpg", "spp_td3", "spp_sac", "d3g", "hiro")
NO_VANILLA = ("d3g", "hiro")  # D3G and HIRO are baselines of their own: no --vanilla, no --protocol
MODES = ("spp", "vanilla")

# The paper's grids: (envs, scripts, modes). Fig. 3: MuJoCo; Fig. 4: safety-gym level 0; Fig. 5: AntPush.
SUITES = {
    "fig3": (("Ant-v4", "Humanoid-v4"), ("spp_ddpg", "spp_td3", "spp_sac", "d3g"), ("spp", "vanilla")),
    "fig4": (
        ("DoggoGoal-v0", "DoggoButton-v0", "CarPush-v0", "DoggoColumns-v0"),
        ("spp_td3", "spp_sac", "d3g"),
        ("spp", "vanilla"),
    ),
    "fig5": (("AntPush-v0",), ("spp_td3", "hiro"), ("spp",)),
}
# The analyses of SPP-TD3: (envs, {variant: its flags}); each variant is one more algorithm of the grid, with
# its own exp_name (so its run directories and plot.py's curves are its own). Fig. 6: one --shadow run holds
# SPP-TD3, TD3 and the shadow (eval.csv, eval_td3.csv, eval_shadow.csv). Fig. 7 (App. E.1): the ablations
# next to SPP-TD3 and TD3; "less init. sampl." takes Spinning Up's TD3 start of 10000 random steps.
VARIANT_SUITES = {
    "fig6": (("DoggoGoal-v0", "DoggoButton-v0", "CarPush-v0", "DoggoColumns-v0"), {"shadow": ("--shadow",)}),
    "fig7": (
        ("Ant-v4", "DoggoGoal-v0"),
        {
            "": (),
            "vanilla": ("--vanilla",),
            "less_init_samples": ("--random-samples", "10000"),
            "no_consistency": ("--no-consistency",),
            "state_critic": ("--state-critic",),
            "no_normalization": ("--no-target-normalization",),
            "lambda_1": ("--fixed-lambda", "1"),
            "lambda_0.5": ("--fixed-lambda", "0.5"),
            "lambda_0.1": ("--fixed-lambda", "0.1"),
        },
    ),
}


# --protocol authors: the observations of the authors' MuJoCo runs (envs/mujoco_authors.py), by script; their
# SPP-DDPG Ant run saw live contact forces, every other run zeros. Every authors' run gets the -v1 ids: the physics
# of the MuJoCo before 2.1.1 their runs used (capsule masses and inertias, envs/capsule_inertia.py), and on the
# safety tasks the dims their training planned (CarPush: 47).
AUTHORS_ENVS = {
    ("Ant-v4", "spp_ddpg"): "AntContacts-v1",
    ("Ant-v4", "spp_td3"): "AntZeroContacts-v1",
    ("Ant-v4", "spp_sac"): "AntZeroContacts-v1",
    ("Humanoid-v4", "spp_ddpg"): "HumanoidZeroContacts-v1",
    ("Humanoid-v4", "spp_td3"): "HumanoidZeroContacts-v1",
    ("Humanoid-v4", "spp_sac"): "HumanoidZeroContacts-v1",
    # the paper ran D3G on MuJoCo 1.5 (Sec. 5.1), whose Ant-v2 observed live contact forces clipped to [-1, 1]
    # and whose Humanoid-v2 filled cfrc_ext too: Ant as AntContacts-v1, Humanoid-v4's observation (HumanoidContacts-v1)
    ("Ant-v4", "d3g"): "AntContacts-v1",
    ("Humanoid-v4", "d3g"): "HumanoidContacts-v1",
}
# ... and for every script, the suites' safety tasks and AntPush.
AUTHORS_PHYSICS = {
    env: env.replace("-v0", "-v1")
    for env in ("DoggoGoal-v0", "DoggoButton-v0", "CarPush-v0", "DoggoColumns-v0", "AntPush-v0")
}


# --protocol authors for the scripts that have no --protocol: D3G as it is; HIRO's budget and x axis count the frames
# after its random phase, as SPP-TD3's do under --protocol authors (its --frame-budget), so that Fig. 5a's axis
# counts the same thing for both
AUTHORS_FLAGS = {"d3g": (), "hiro": ("--frame-budget", "after-pretraining")}


def authors_run_length(script: str, env: str) -> int:
    """Frames of the authors' yaml configs (max_frames, train/*/configs/ at 939f56b), for SPP and vanilla alike:
    TD3 and DDPG 2M on MuJoCo, SAC 1M; TD3 3M on the safety tasks, SAC 2M (their sac_base.yaml); AntPush 2M. D3G
    runs as long as TD3, beside which the paper draws it; HIRO as long as SPP-TD3 on AntPush, both counting the frames
    after their random phase."""
    name = env.split(":")[-1]
    if name.startswith(("Doggo", "Car", "Point")):
        return 2_000_000 if script == "spp_sac" else 3_000_000
    if name.startswith("AntPush"):
        return 2_000_000
    return 1_000_000 if script == "spp_sac" else 2_000_000


@dataclass
class Args:
    """Run a grid of SPP-RL trainings: a paper suite or a custom one, resumable by running the same command again."""

    # --- the grid
    suite: str = "fig3"
    """a paper suite (the list at the end of --help: fig3, fig4, fig5, fig6, fig7) or custom (--envs and --scripts)"""
    envs: tuple[str, ...] = ()
    """env ids; replace the suite's (custom: required)"""
    scripts: tuple[str, ...] = ()
    """spp_ddpg, spp_td3, spp_sac; replace the suite's (custom: required)"""
    modes: tuple[Literal["spp", "vanilla"], ...] = ()
    """spp and/or vanilla (--vanilla); replace the suite's (custom: default both)"""
    seeds: tuple[str, ...] = ("1-10",)
    """seeds, each an integer or an inclusive range like 1-10 (the paper: 10 seeds)"""
    total_timesteps: Optional[int] = None
    """env steps per run, for a reduced version of a suite; default: each script's own (1M), or with --protocol authors
    their configs' frames"""
    protocol: Literal["paper", "authors"] = "paper"
    """each script's --protocol; authors also gives every run the physics of their MuJoCo (the -v1 ids), fig3 the
    observations of their runs (AntZeroContacts-v1, AntContacts-v1 for DDPG, HumanoidZeroContacts-v1) and every run
    their configs' length, under runs/<suite>-authors by default"""
    out: Optional[str] = None
    """root of the run directories; default runs/<suite>"""
    dry_run: bool = False
    """print what each run would do (its command, or why it is skipped) and run nothing"""

    # --- experiment tracking (CleanRL's flags)
    track: bool = False
    """every run's --track: each goes to Weights & Biases too (a resumed run, to its same wandb run)"""
    wandb_project_name: str = "spp-rl"
    """the wandb project of --track"""
    wandb_entity: Optional[str] = None
    """the wandb team or user of --track; None: your wandb account's default entity"""

    # --- how the runs are launched
    launcher: Literal["local", "slurm"] = "local"
    """local: a pool of --jobs worker processes here; slurm: one submitit job per run"""
    jobs: Optional[int] = None
    """runs at a time; default: this machine's cores (local, and --cluster local/debug), unlimited on SLURM"""
    cluster: Literal["slurm", "local", "debug"] = "slurm"
    """submitit executor for --launcher slurm: slurm submits with sbatch; local runs the same jobs as processes here;
    debug runs them in this process, one by one (submitit's debug mode: a failure opens pdb)"""
    wait: bool = False
    """--launcher slurm: stay, show the progress and report failures (--cluster local and debug always wait)"""
    slurm_partition: Optional[str] = None
    """SLURM partition"""
    slurm_time: int = 24 * 60
    """minutes per job; a run still going then is checkpointed and requeued, and resumes"""
    slurm_cpus_per_task: int = 1
    """cores per job (a run uses one torch thread and one env)"""
    slurm_mem_gb: int = 8
    """memory per job, GB (Humanoid-v4's 1M-step replay buffer takes 1.5 GB)"""
    slurm_account: Optional[str] = None
    """SLURM account to charge"""
    slurm_qos: Optional[str] = None
    """SLURM quality of service"""
    slurm_setup: tuple[str, ...] = ()
    """shell lines each job runs first, e.g. 'source .venv/bin/activate'"""
    slurm_max_requeues: int = 20
    """times a job may hit its time limit and be requeued before it is given up"""
    slurm_signal_delay_s: int = 180
    """seconds before the time limit at which a run is told to checkpoint (SIGUSR1)"""


def parse_cli(argv: list[str]) -> Args:
    """tyro's parse, a usage error as one `error:` line (analysis/ holds the one copy of that)."""
    return analysis.parse_cli(Args, argv, __doc__ + suite_help())


ALGORITHM_NAMES = {"spp_ddpg": "DDPG", "spp_td3": "TD3", "spp_sac": "SAC", "d3g": "D3G", "hiro": "HIRO"}


def suite_help() -> str:
    """The suites as --help lists them, made from SUITES and VARIANT_SUITES: each one's envs, algorithms and number
    of runs at the default seeds, so that the list cannot fall behind the tables."""
    seeds = len(parse_seeds(Args.seeds))
    lines = [f"\nThe suites (runs: at the default --seeds {' '.join(Args.seeds)}):"]
    for name, (envs, scripts, modes) in SUITES.items():
        algos = [
            ("SPP-" if mode == "spp" and script not in NO_VANILLA else "") + ALGORITHM_NAMES[script]
            for script in scripts
            for mode in modes
            if not (script in NO_VANILLA and mode == "vanilla")
        ]
        lines.append(f"    {name}: {', '.join(envs)} x {', '.join(algos)}: {len(envs) * len(algos) * seeds} runs")
    for name, (envs, variants) in VARIANT_SUITES.items():
        shown = [v or "SPP-TD3" for v in variants]
        lines.append(
            f"    {name}: {', '.join(envs)} x SPP-TD3 {', '.join(shown)}: {len(envs) * len(variants) * seeds} runs"
        )
    lines.append("    custom: the --envs x --scripts x --modes you give")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- the grid
@dataclass(frozen=True)
class Run:
    """One training run of the grid; its directory is a function of (env, algo, seed) alone, so relaunches find it."""

    script: str
    env: str
    vanilla: bool
    seed: int
    out: str
    total_timesteps: Optional[int] = None
    extra: tuple[str, ...] = ()
    variant: str = ""  # fig6, fig7: the analysis it runs (its flags lead `extra`, with --exp-name set to algo)
    track: tuple[str, ...] = ()  # --track and its wandb flags: for a fresh start and for a resume alike

    @property
    def algo(self) -> str:
        """The script's own default exp_name (spp_td3, or td3 with --vanilla), or spp_td3_<variant>."""
        stem = self.script.removesuffix(".py")
        if self.variant and not self.vanilla:
            return f"{stem}_{self.variant}"
        return stem.removeprefix("spp_") if self.vanilla else stem

    @property
    def name(self) -> str:
        return f"{self.env.replace('/', '_').replace(':', '_')}__{self.algo}__{self.seed}"

    @property
    def run_dir(self) -> str:
        return os.path.join(self.out, self.name)

    @property
    def log_path(self) -> str:
        return os.path.join(self.out, "logs", f"{self.name}.log")


def parse_seeds(specs: tuple[str, ...]) -> list[int]:
    seeds = []
    for spec in specs:
        low, sep, high = spec.partition("-")
        try:
            values = range(int(low), int(high) + 1) if sep else [int(spec)]
        except ValueError:
            fail(f"--seeds: {spec!r} is not a seed (an integer >= 0, or a range like 1-10)")
        if sep and int(high) < int(low):
            fail(f"--seeds: the range {spec!r} is empty")
        seeds.extend(values)
    if not seeds:
        fail("--seeds names no seed")
    if min(seeds) < 0:
        fail(f"--seeds must be >= 0 (numpy's seeding), got {min(seeds)}")
    repeated = sorted({s for s in seeds if seeds.count(s) > 1})
    if repeated:
        fail(f"--seeds names seed {repeated[0]} twice: a run directory is per seed")
    return seeds


def check_env_ids(env_ids: tuple[str, ...]) -> None:
    """Refuse a misspelt env id before launching anything (the scripts would each fail on it, hours apart on SLURM)."""
    import gymnasium as gym

    try:
        import envs  # noqa: F401  registers AntPush-v0 and the safety tasks, as the scripts do
    except ModuleNotFoundError as error:
        if error.name != "envs":
            raise
    for env_id in env_ids:
        try:
            gym.spec(env_id)
        except Exception:  # gymnasium raises one of several error types, or the module's ImportError
            close = difflib.get_close_matches(env_id, list(gym.registry), n=3)
            fail(f"unknown env id {env_id!r}" + (f"; close ids: {', '.join(close)}" if close else ""))


def build_grid(args: Args, extra: tuple[str, ...]) -> tuple[list[Run], str]:
    """The runs of the suite (seed-major, so a grid cut short has whole seeds of every algorithm) and the runs root."""
    if args.suite != "custom" and args.suite not in SUITES and args.suite not in VARIANT_SUITES:
        close = difflib.get_close_matches(args.suite, [*SUITES, *VARIANT_SUITES, "custom"], n=1)
        fail(
            f"unknown suite {args.suite!r}"
            + (f" (did you mean {close[0]}?)" if close else "")
            + f"; choose one of {', '.join([*SUITES, *VARIANT_SUITES])} or custom"
        )
    if args.suite in VARIANT_SUITES:
        return build_variant_grid(args, extra)
    if args.suite == "custom" and not (args.envs and args.scripts):
        fail("--suite custom needs --envs and --scripts (and takes --modes, default spp vanilla)")
    suite_envs, suite_scripts, suite_modes = SUITES.get(args.suite, ((), (), MODES))
    env_ids, modes = args.envs or suite_envs, args.modes or suite_modes
    scripts = [s.removesuffix(".py") for s in args.scripts] or list(suite_scripts)
    for script in scripts:
        if script not in SCRIPTS:
            fail(f"unknown script {script!r}; choose from {', '.join(SCRIPTS)}")
    seeds = parse_seeds(args.seeds)
    if args.total_timesteps is not None and args.total_timesteps <= 0:
        fail(f"--total-timesteps must be positive, got {args.total_timesteps}")
    if args.jobs is not None and args.jobs <= 0:
        fail(f"--jobs must be positive, got {args.jobs}")
    if len(set(env_ids)) < len(env_ids) or len(set(scripts)) < len(scripts) or len(set(modes)) < len(modes):
        fail("--envs, --scripts and --modes must not repeat an entry")
    check_env_ids(tuple(env_ids))
    out = os.path.abspath(
        args.out or os.path.join("runs", args.suite + ("-authors" if args.protocol == "authors" else ""))
    )
    if os.path.exists(out) and not os.path.isdir(out):
        fail(f"--out {out} is a file, not a directory")
    if args.protocol == "paper":
        runs = [
            Run(f"{script}.py", env, mode == "vanilla", seed, out, args.total_timesteps, extra)
            for seed in seeds
            for env in env_ids
            for script in scripts
            for mode in modes
            if not (script in NO_VANILLA and mode == "vanilla")
        ]
        return runs, out
    check_env_ids((*AUTHORS_ENVS.values(), *AUTHORS_PHYSICS.values()))
    runs = [
        Run(
            f"{script}.py",
            AUTHORS_ENVS.get((env, script), AUTHORS_PHYSICS.get(env, env)),
            mode == "vanilla",
            seed,
            out,
            args.total_timesteps or authors_run_length(script, env),
            (*AUTHORS_FLAGS.get(script, ("--protocol", "authors")), *extra),
        )
        for seed in seeds
        for env in env_ids
        for script in scripts
        for mode in modes
        if not (script in NO_VANILLA and mode == "vanilla")
    ]
    return runs, out


def build_variant_grid(args: Args, extra: tuple[str, ...]) -> tuple[list[Run], str]:
    """fig6 and fig7: SPP-TD3's variants (the shadow, the ablations) on the suite's envs, or --envs."""
    suite_envs, variants = VARIANT_SUITES[args.suite]
    if args.protocol == "authors":
        fail(
            f"--suite {args.suite} runs the paper protocol only (the shadow agent and the ablations have no authors' "
            f"configs); drop --protocol authors"
        )
    if args.scripts or args.modes:
        fail(f"--suite {args.suite} runs SPP-TD3's variants; --scripts and --modes do not apply")
    env_ids, seeds = args.envs or suite_envs, parse_seeds(args.seeds)
    if args.total_timesteps is not None and args.total_timesteps <= 0:
        fail(f"--total-timesteps must be positive, got {args.total_timesteps}")
    if args.jobs is not None and args.jobs <= 0:
        fail(f"--jobs must be positive, got {args.jobs}")
    check_env_ids(tuple(env_ids))
    out = os.path.abspath(args.out or os.path.join("runs", args.suite))
    if os.path.exists(out) and not os.path.isdir(out):
        fail(f"--out {out} is a file, not a directory")
    runs = []
    for seed in seeds:
        for env in env_ids:
            for variant, flags in variants.items():
                vanilla = "--vanilla" in flags
                run = Run("spp_td3.py", env, vanilla, seed, out, args.total_timesteps, (), "" if vanilla else variant)
                named = () if vanilla or not variant else ("--exp-name", run.algo)
                runs.append(dataclasses.replace(run, extra=(*[f for f in flags if f != "--vanilla"], *named, *extra)))
    return runs, out


# ----------------------------------------------------------------------------- one run: relaunch logic and launch
def plan(run: Run, python: str = sys.executable) -> tuple[str, Optional[list[str]]]:
    """What launching `run` does now, from what its directory holds: (action, command or None).

    finished (model.pt or FINISHED): skip, never run twice, unless its config.json's length is below the grid's
    --total-timesteps N: then extend (`--resume DIR --total-timesteps N`) where its checkpoint/ is here, refuse where
    it is not; checkpoint/: resume from it (extend, to N, where its length is below N); other files: start afresh over
    them (--overwrite); nothing: start. A run longer than N is never shortened: skipped when finished, resumed to its
    own length when not.
    """
    script = os.path.join(ROOT, run.script)
    checkpointed = os.path.isdir(os.path.join(run.run_dir, "checkpoint"))
    resume = [python, script, "--resume", run.run_dir, "--quiet", *run.track]
    length = run_length(run.run_dir)
    if run.total_timesteps is not None and length is not None and length < run.total_timesteps:
        if checkpointed:
            return "extend", [*resume[:4], "--total-timesteps", str(run.total_timesteps), *resume[4:]]
        if is_finished(run.run_dir):
            return "refuse", None
    if is_finished(run.run_dir):
        return "skip", None
    if checkpointed:
        return "resume", resume
    fresh = [python, script, "--env", run.env, "--seed", str(run.seed)]
    if run.total_timesteps is not None:
        fresh += ["--total-timesteps", str(run.total_timesteps)]
    fresh += ["--vanilla"] * run.vanilla + ["--run-dir", run.run_dir, "--quiet", "--torch-threads", "1"]
    if os.path.isdir(run.run_dir) and os.listdir(run.run_dir):
        return "overwrite", fresh + ["--overwrite", *run.track, *run.extra]
    return "start", fresh + [*run.track, *run.extra]  # the extra flags last, so that they win over ours


def run_length(run_dir: str) -> Optional[int]:
    """The env steps a run directory's config.json plans (args.total_timesteps), or None where it says none."""
    try:
        with open(os.path.join(run_dir, "config.json")) as f:
            steps = json.load(f)["args"]["total_timesteps"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return steps if isinstance(steps, int) and not isinstance(steps, bool) else None


def refusal(run: Run) -> str:
    """Why a finished run shorter than the grid cannot be extended here (plan's "refuse"): one line."""
    return (
        f"{run.name} (extend) refused: it finished at {run_length(run.run_dir)} env steps and its checkpoint/ is not "
        f"here (it stays on the machine that ran it), so it cannot go on to {run.total_timesteps}; left as it is"
    )


FINISHED = "FINISHED"  # a run's marker that it ran to the end: kept in git where model.pt and checkpoint/ are not


def is_finished(run_dir: str) -> bool:
    """A run has finished when it wrote model.pt here, or when its committed FINISHED marker says it did elsewhere."""
    return any(os.path.exists(os.path.join(run_dir, name)) for name in ("model.pt", FINISHED))


def mark_finished(run_dir: str) -> None:
    """Write FINISHED beside a finished run's model.pt: what it ran and the digests of what it wrote, so that a clone
    without model.pt (results/ keeps config.json, eval.csv and the marker) still knows the run is done, and which."""
    model = os.path.join(run_dir, "model.pt")
    if os.path.exists(os.path.join(run_dir, FINISHED)) or not os.path.exists(model):
        return
    digests = {}
    for name in sorted(os.listdir(run_dir)):
        path = os.path.join(run_dir, name)
        if name == "model.pt" or (name.endswith(".csv") and os.path.isfile(path)):
            with open(path, "rb") as f:
                digests[name] = hashlib.sha256(f.read()).hexdigest()
    marker = {
        "total_timesteps": run_length(run_dir),
        "finished_at": time.strftime("%Y-%m-%d %H:%M:%S"),
        "sha256": digests,
    }
    tmp = os.path.join(run_dir, FINISHED + ".tmp")
    with open(tmp, "w") as f:
        json.dump(marker, f, indent=2)
    os.replace(tmp, os.path.join(run_dir, FINISHED))


def finished_mismatch(run: Run) -> Optional[str]:
    """Why a finished run is not the one asked for (it is longer than the grid's length), or None; it is skipped all
    the same: a run is never shortened (a shorter one is extended, see plan)."""
    steps = run_length(run.run_dir)
    if run.total_timesteps is not None and steps is not None and steps > run.total_timesteps:
        return f"it ran {steps} env steps, more than the grid's {run.total_timesteps}: left alone, never shortened"
    return None


class RunFailed(Exception):
    pass


class RunBusy(Exception):
    pass


class RunRefused(RunFailed):
    """A finished run the grid would extend whose checkpoint/ is not here (a committed run in a clone): left alone."""


class RunStopped(RunFailed):
    """The training was told to stop (SIGTERM or Ctrl-C: a Ctrl-C here, `kill`, `scancel`) and wrote a checkpoint."""


def last_line(path: str) -> str:
    try:
        with open(path, errors="replace") as f:
            lines = [line.strip() for line in f if line.strip() and not line.startswith("# ")]
    except OSError:
        return ""
    return lines[-1] if lines else ""


class RunJob:
    """Launches one run: called by a worker of the local pool, or as the function of a submitit job.

    A lock next to the run directory, held by this process and inherited by the training process, keeps a second
    launch (a relaunch while the first still runs, a duplicate SLURM job) from touching a run that is going on.

    launcher: benchmark.py's pid where the grid runs on this machine (the local pool, submitit's local and debug
    executors): its trainings must not outlive it, however it dies. The training asks the kernel for SIGTERM when
    the process that started it dies (SPP_LAUNCHER_PID, see the scripts' StopRequests); a submitit job process,
    which benchmark.py did not start directly, watches benchmark.py and stops the training when it is gone.
    On SLURM it is None: the jobs go on after benchmark.py has submitted them and exited.
    """

    def __init__(self, run: Run, grace_s: float = 180.0, launcher: Optional[int] = None):
        self.run, self.grace_s, self.launcher = run, grace_s, launcher
        self.proc: Optional[subprocess.Popen] = None
        self.on_start = None  # the local pool's progress display: called with the action as the process starts

    def __getstate__(self):  # submitit pickles the job: neither a live process nor the display goes with it
        return {"run": self.run, "grace_s": self.grace_s, "launcher": self.launcher, "proc": None, "on_start": None}

    def watch_launcher(self) -> Optional[int]:
        """A pidfd of benchmark.py when this job runs in another process (submitit's local executor), else None."""
        if self.launcher is None or self.launcher == os.getpid():
            return None
        try:
            return os.pidfd_open(self.launcher)
        except ProcessLookupError:
            raise RunFailed(f"{self.run.name}: benchmark.py (pid {self.launcher}) has gone; not started") from None

    def __call__(self) -> dict:
        run = self.run
        os.makedirs(os.path.dirname(run.log_path), exist_ok=True)
        lock = open(run.log_path.removesuffix(".log") + ".lock", "w")
        launcher = self.watch_launcher()
        try:
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise RunBusy(f"{run.name} is being run by another launch (its lock is held)") from None
            action, cmd = plan(run)  # decided under the lock: the directory cannot change meanwhile
            if action == "refuse":
                raise RunRefused(refusal(run))
            if action == "extend":  # main() checked the marker at launch; a SLURM job may start hours later
                try:
                    plot.verify_marker(run.run_dir)
                except plot.RunFileError as error:
                    raise RunFailed(f"{run.name} (extend) not started: {error}") from None
            if cmd is None:
                mark_finished(run.run_dir)  # a run finished by hand, or before markers existed
                return {"action": action, "seconds": 0.0, "note": finished_mismatch(run)}
            start = time.time()
            env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", SPP_LAUNCHER_PID=str(os.getpid()))
            with open(run.log_path, "a") as log:
                log.write(f"# {time.strftime('%Y-%m-%d %H:%M:%S')} {action}: {shlex.join(cmd)}\n")
                log.flush()
                # its own session: a Ctrl-C in the terminal reaches the launcher, which stops the runs with SIGTERM
                # (they checkpoint), instead of hitting every run at once with SIGINT
                self.proc = subprocess.Popen(
                    cmd,
                    stdin=subprocess.DEVNULL,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    env=env,
                    pass_fds=(lock.fileno(),),
                    start_new_session=True,
                )
                if self.on_start is not None:
                    self.on_start(action)
                try:
                    # poll, not wait(): submitit's preemption handler runs in this thread and must be able to reap it
                    while (code := self.proc.poll()) is None:
                        if launcher is not None and select.select([launcher], [], [], 0)[0]:
                            self.stop()  # benchmark.py died: the training checkpoints and exits
                            os.close(launcher)
                            launcher = None
                        time.sleep(0.2)
                except BaseException:  # KeyboardInterrupt from submitit's local executor cancelling this job
                    self.stop()
                    raise
            if code == 128 + signal.SIGUSR1:
                # SLURM's time-limit or preemption notice reached the run before it reached this job: give
                # submitit's handler (the same signal) the moment it needs to requeue the job, which then resumes
                time.sleep(10)
            stopped_by = {128 + signal.SIGTERM: "SIGTERM", 128 + signal.SIGINT: "SIGINT"}.get(code)
            if stopped_by and os.path.isdir(os.path.join(run.run_dir, "checkpoint")):
                raise RunStopped(f"{run.name} ({action}) stopped by {stopped_by}; its checkpoint resumes on relaunch")
            if code != 0:
                raise RunFailed(
                    f"{run.name} ({action}) exited with {code}: {last_line(run.log_path)} [log {run.log_path}]"
                )
            mark_finished(run.run_dir)
            return {"action": action, "seconds": time.time() - start, "note": None}
        finally:
            lock.close()
            if launcher is not None:
                os.close(launcher)

    def stop(self, sig: int = signal.SIGTERM) -> None:
        """Tell the training process to checkpoint and exit (the scripts do on SIGTERM and SIGUSR1)."""
        if self.proc is not None and self.proc.returncode is None:
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                pass

    def checkpoint(self):
        """submitit calls this when SLURM signals preemption or the time limit (SIGUSR1, see launch_submitit).

        SLURM signals every process of the job, the training process too; the signal is sent again in case it was
        not (a second one does no harm). Once the run has written its checkpoint and exited, the job is requeued
        as a fresh RunJob, whose plan() then resumes from the checkpoint.
        """
        import submitit

        self.stop(signal.SIGUSR1)
        deadline = time.time() + 0.9 * self.grace_s
        while self.proc is not None and time.time() < deadline:
            try:
                # os.waitpid, not Popen.poll: this handler may interrupt a poll() that holds Popen's lock
                if os.waitpid(self.proc.pid, os.WNOHANG)[0] != 0:
                    break
            except ChildProcessError:  # already reaped
                break
            time.sleep(0.5)
        return submitit.helpers.DelayedSubmission(RunJob(self.run, self.grace_s, self.launcher))


# ----------------------------------------------------------------------------- progress and summary
class Progress:
    """One line per event (a run started, finished, failed) with the counts so far; the failures again at the end."""

    def __init__(self, runs: list[Run], out: str):
        self.state, self.runs = {run.name: "queued" for run in runs}, {run.name: run for run in runs}
        self.out, self.start = out, time.time()
        self.failures: list[str] = []
        self.lock = threading.Lock()

    def count(self, *states: str) -> int:
        return sum(state in states for state in self.state.values())

    def event(self, run: Run, state: str, what: str, detail: str = "") -> None:
        with self.lock:
            self.state[run.name] = state
            elapsed, done = int(time.time() - self.start), self.count("done", "skipped", "elsewhere")
            print(
                f"[{elapsed // 3600}:{elapsed // 60 % 60:02d}:{elapsed % 60:02d}] {what:<8} {run.name}{detail}   "
                f"done {done}/{len(self.state)} | running {self.count('running')} | "
                f"failed {self.count('failed')} | queued {self.count('queued')}",
                flush=True,
            )

    def started(self, run: Run, action: str) -> None:
        self.event(run, "running", "started", f" ({action})")

    def finished(self, run: Run, outcome: dict) -> None:
        if outcome["action"] == "skip":
            note = f"; {outcome['note']}" if outcome["note"] else ""
            self.event(run, "skipped", "skipped", f" (finished before{note})")
        else:
            self.event(run, "done", "finished", f" ({outcome['action']}, {outcome['seconds']:.0f} s)")

    def failed(self, run: Run, error: Exception, stopping: bool = False) -> None:
        if isinstance(error, RunBusy):
            self.event(run, "busy", "busy", " (another launch is running it; left alone)")
        elif isinstance(error, RunRefused):
            with self.lock:
                self.failures.append(str(error))
            self.event(run, "refused", "refused", f": {error}")
        elif stopping or isinstance(error, RunStopped):
            self.event(run, "stopped", "stopped", " (a checkpoint it wrote resumes on relaunch)")
        else:
            with self.lock:
                self.failures.append(str(error))
            self.event(run, "failed", "failed", f": {error}")

    def settle(self) -> None:
        """At the end of a launch, each run another launch was running when this one reached it: waited for until that
        launch lets go of it (its lock), then counted as finished there where its FINISHED marker verifies. Ctrl-C
        ends the wait and leaves the rest to the other launch."""
        busy = [self.runs[name] for name, state in self.state.items() if state == "busy"]
        if busy:
            print(f"waiting for the {len(busy)} runs another launch is running (Ctrl-C leaves them to it)", flush=True)
        try:
            for run in busy:
                with open(run.log_path.removesuffix(".log") + ".lock", "w") as lock:
                    while True:  # polled, so that Ctrl-C ends the wait at once
                        try:
                            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
                            break
                        except BlockingIOError:
                            time.sleep(1)
                    with contextlib.suppress(plot.RunFileError):
                        if plot.verify_marker(run.run_dir):
                            self.event(run, "elsewhere", "finished", " (by another launch; its FINISHED verified)")
        except KeyboardInterrupt:
            print("stopped waiting: the other launch goes on with its runs", flush=True)

    def summary(self) -> int:
        """Print the outcome of the grid; the exit status: 0 when every run has finished, here or by another launch."""
        parts = [
            f"{self.count('done')} ran to the end",
            f"{self.count('skipped')} had finished before",
            f"{self.count('failed')} failed",
        ]
        for state, words in [
            ("elsewhere", "were finished by another launch"),
            ("refused", "could not be extended (no checkpoint/ here)"),
            ("busy", "run by another launch"),
            ("stopped", "stopped"),
            ("queued", "not started"),
        ]:
            if self.count(state):
                parts.append(f"{self.count(state)} {words}")
        print(f"{len(self.state)} runs: {', '.join(parts)}; runs in {self.out}", flush=True)
        for failure in self.failures:
            print(f"failed: {failure}", file=sys.stderr)
        unfinished = len(self.state) - self.count("done", "skipped", "elsewhere")
        if unfinished - self.count("refused"):
            print(
                f"{unfinished - self.count('refused')} runs did not finish: the same command again resumes or retries "
                "them",
                file=sys.stderr,
            )
        return 1 if unfinished else 0


# ----------------------------------------------------------------------------- launchers
def launch_local(runs: list[Run], jobs: int, progress: Progress) -> Optional[int]:
    """A pool of `jobs` workers, each running one training process at a time.

    SIGINT or SIGTERM stops the grid: the running trainings get SIGTERM (they checkpoint), no new one starts.
    Returns the signal's number when that happened.
    """
    stopped: list[int] = []
    running: dict[str, RunJob] = {}

    def work(run: Run) -> None:
        if stopped:
            return
        job = RunJob(run, launcher=os.getpid())
        job.on_start = lambda action: progress.started(run, action)
        running[run.name] = job
        try:
            progress.finished(run, job())
        except (RunFailed, RunBusy) as error:
            progress.failed(run, error, stopping=bool(stopped))
        finally:
            running.pop(run.name, None)

    def stop(signum, frame):
        if not stopped:
            print(
                f"{signal.Signals(signum).name}: stopping the runs (each writes a checkpoint); no new run starts",
                flush=True,
            )
            stopped.append(signum)
        for job in list(running.values()):
            job.stop()

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with ThreadPoolExecutor(jobs) as pool:
            futures = [pool.submit(work, run) for run in runs]
            while not all(f.done() for f in futures):
                time.sleep(0.2)  # the main thread stays free to take the signals
            for future in futures:
                future.result()  # a bug in work() surfaces here, not silently
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return stopped[0] if stopped else None


JOB_ERRORS = {"RunFailed": RunFailed, "RunBusy": RunBusy, "RunStopped": RunStopped, "RunRefused": RunRefused}
JOB_ERROR = re.compile(rf"^(?:[\w.]+\.)?({'|'.join(JOB_ERRORS)}): (.*)$")


def job_error(job, error: BaseException) -> Exception:
    """The RunFailed, RunBusy or RunStopped a submitit job raised, from the traceback text submitit hands back as
    `error` (job.exception(): asked once, since a job that ended without a result makes it wait 15 s each time)."""
    text = str(error or "").strip()
    for line in reversed(text.splitlines()):
        match = JOB_ERROR.match(line.strip())
        if match:
            return JOB_ERRORS[match.group(1)](match.group(2))
    return RunFailed(text.splitlines()[-1] if text else f"job {job.job_id} ended without a result")


def sacct_refusal() -> Optional[str]:
    """Why sacct cannot answer on this cluster (no accounting storage, or no sacct at all), or None when it can."""
    try:
        result = subprocess.run(
            ["sacct", "-n", "-X", "-o", "JobID", "-S", "now"], capture_output=True, text=True, timeout=60
        )
    except OSError as error:
        return f"sacct: {error.strerror}"
    except subprocess.TimeoutExpired:
        return "sacct did not answer in 60 s"
    if result.returncode == 0:
        return None
    lines = (result.stderr or result.stdout).strip().splitlines()
    return lines[-1] if lines else f"sacct exited with {result.returncode}"


def squeue_watcher(submitit, delay_s: int = 15):
    """A submitit job watcher that reads the jobs' states from squeue, for a cluster that keeps no accounting.

    submitit follows SLURM jobs with sacct. Where accounting storage is disabled, sacct fails on every poll: submitit
    logs a warning each time (twice per poll here, and sacct's own complaint on top) and, knowing no state, never
    sees a job start or end, so a job that ended without writing its result (scancel before it started, a node
    failure) would be waited for forever. squeue knows the jobs of this user that slurmctld still holds, ended ones
    for its MinJobAge (`-t all`); a job of ours that squeue no longer lists has ended, whatever its last state was.
    squeue names more states than sacct: only the ones that end a job count as done (submitit's own test takes
    every state but a few for an end, which would take a job that is CONFIGURING or SUSPENDED for ended).
    """

    class SqueueWatcher(submitit.slurm.slurm.SlurmInfoWatcher):
        def _make_command(self) -> Optional[list[str]]:
            if not self._registered - self._finished:
                return None
            # --all: jobs in hidden partitions too, which would otherwise look ended
            return ["squeue", "--noheader", "--all", "--array", "--states", "all", "--user", str(os.getuid()),
                    "--format", "%i|%T|%N"]  # fmt: skip

        def is_done(self, job_id: str, mode: str = "standard") -> bool:
            return self.get_state(job_id, mode=mode).upper().split(" ")[0] in JOB_ENDS

        def read_info(self, string) -> dict:
            text = string if isinstance(string, str) else string.decode()
            info = super().read_info("JobID|State|NodeList\n" + text)  # sacct's --parsable2 layout, which it reads
            for job_id in self._registered - self._finished - info.keys():
                info[job_id] = {"JobID": job_id, "State": "ENDED", "NodeList": ""}
            return info

    return SqueueWatcher(delay_s=delay_s)


REQUEUED = ("PENDING", "REQUEUED", "REQUEUE_HOLD", "REQUEUE_FED")  # SLURM states of a job waiting to run again
# the states of an ended job (squeue(1) "JOB STATE CODES"), and ENDED: no longer listed by squeue
JOB_ENDS = {"BOOT_FAIL", "CANCELLED", "COMPLETED", "DEADLINE", "FAILED", "NODE_FAIL", "OUT_OF_MEMORY", "REVOKED"}
JOB_ENDS |= {"TIMEOUT", "ENDED"}


def launch_submitit(runs: list[Run], args: Args, out: str, progress: Progress) -> bool:
    """One submitit job per run, each calling RunJob. Returns whether it waited for the jobs to end.

    --cluster slurm submits one job array (at most --jobs running at once) and returns unless --wait;
    --cluster local and debug run the same pickled jobs on this machine, --jobs at a time.
    """
    # SLURM's warning signal reaches the training process as well as the job, and the scripts checkpoint on
    # SIGUSR1 (submitit's default, SIGUSR2, would kill them); submitit reads this variable when it is imported.
    os.environ.setdefault("SUBMITIT_PREEMPT_SIGNAL", "USR1")
    import submitit

    if args.cluster == "slurm" and shutil.which("sbatch") is None:
        fail("sbatch is not on PATH: submit from the cluster's login node, or try the jobs here with --cluster local")
    if args.cluster == "slurm" and args.wait and (refusal := sacct_refusal()) is not None:
        print(f"{refusal}: following the jobs with squeue instead of sacct", flush=True)
        submitit.slurm.slurm.SlurmJob.watcher = squeue_watcher(submitit)
    executor = submitit.AutoExecutor(
        folder=os.path.join(out, "submitit"), cluster=args.cluster, slurm_max_num_timeout=args.slurm_max_requeues
    )
    params = dict(
        name=f"spp-{args.suite}",
        timeout_min=args.slurm_time,
        cpus_per_task=args.slurm_cpus_per_task,
        mem_gb=args.slurm_mem_gb,
        slurm_signal_delay_s=args.slurm_signal_delay_s,
        slurm_partition=args.slurm_partition,
        slurm_account=args.slurm_account,
        slurm_qos=args.slurm_qos,
        # the job's own environment too, where a cluster does not pass on the submitter's
        slurm_setup=["export SUBMITIT_PREEMPT_SIGNAL=USR1", *args.slurm_setup],
        slurm_array_parallelism=args.jobs,
    )
    executor.update_parameters(**{k: v for k, v in params.items() if v is not None})

    def make(run: Run) -> RunJob:
        return RunJob(run, grace_s=args.slurm_signal_delay_s, launcher=None if args.cluster == "slurm" else os.getpid())

    todo = deque()
    for run in runs:
        action = plan(run)[0]
        if action == "skip":  # no job for a finished run (the job itself checks again when it starts)
            progress.finished(run, {"action": "skip", "seconds": 0.0, "note": finished_mismatch(run)})
        elif action == "refuse":  # nor for one that cannot be extended here
            progress.failed(run, RunRefused(refusal(run)))
        else:
            todo.append(run)
    active = {}
    if args.cluster == "slurm":
        active = dict(zip(executor.submit_array([make(run) for run in todo]), todo)) if todo else {}
        for job, run in active.items():
            progress.event(run, "queued", "queued", f" (SLURM job {job.job_id})")
        todo.clear()
        if not args.wait:
            print(
                f"submitted {len(active)} jobs; logs in {out}/logs and {out}/submitit. "
                "The same command again skips the finished runs and resumes the others."
            )
            return False
    limit = len(active) if args.cluster == "slurm" else args.jobs or len(os.sched_getaffinity(0))
    try:
        while todo or active:
            while todo and len(active) < limit:
                run = todo.popleft()
                active[executor.submit(make(run))] = run
                progress.started(run, plan(run)[0])
            for job, run in active.items():
                state = job.state
                if progress.state[run.name] == "queued" and state == "RUNNING":  # SLURM started it
                    progress.started(run, plan(run)[0])
                elif progress.state[run.name] == "running" and state in REQUEUED:  # time limit or preemption
                    progress.event(run, "queued", "requeued", f" (SLURM job {job.job_id}: it resumes when it starts)")
            for job in [job for job in active if job.done()]:
                run = active.pop(job)
                error = job.exception()
                if error is None:
                    progress.finished(run, job.result())
                else:
                    progress.failed(run, job_error(job, error))
            time.sleep(0.5)
    except KeyboardInterrupt:
        if args.cluster != "slurm":  # on SLURM the jobs go on without us
            for job in active:
                job.cancel(check=False)
        print("interrupted" + (": the jobs go on on the cluster" if args.cluster == "slurm" else ""), file=sys.stderr)
        sys.exit(130)
    return True


def slurm_side(args: Args) -> str:
    """--dry-run's first line on SLURM: what sbatch is asked for, beside the commands each task runs."""
    asked = [f"{name} {value}" for name, value in (("partition", args.slurm_partition), ("account", args.slurm_account),
             ("qos", args.slurm_qos)) if value]  # fmt: skip
    setup = "; ".join(["export SUBMITIT_PREEMPT_SIGNAL=USR1", *args.slurm_setup])
    return (
        f"# slurm: one job array, a task a run that starts; {', '.join(asked) or 'the default partition'}, "
        f"{args.slurm_time} min, {args.slurm_cpus_per_task} CPU and {args.slurm_mem_gb} GB a task; SIGUSR1 "
        f"{args.slurm_signal_delay_s} s before the limit, then a requeue (at most {args.slurm_max_requeues}); "
        f"each task first runs: {setup}"
    )


# ----------------------------------------------------------------------------- main
def main(argv: list[str]) -> int:
    cut = argv.index("--") if "--" in argv else len(argv)
    args = parse_cli(argv[:cut])
    # after `--` every run would get it: each would print its config and exit as if finished, or resume one run
    if "--dry-run" in argv[cut + 1 :]:
        fail("--dry-run after `--` goes to every run; give it before `--` to print the grid's commands")
    if "--resume" in argv[cut + 1 :]:
        fail("--resume after `--` goes to every run; the same command again resumes each stopped run by itself")
    runs, out = build_grid(args, tuple(argv[cut + 1 :]))
    if not runs:
        fail(f"the grid is empty: {', '.join(NO_VANILLA)} has no vanilla mode; add --modes spp")
    if args.track:
        entity = ("--wandb-entity", args.wandb_entity) if args.wandb_entity else ()
        runs = [
            dataclasses.replace(run, track=("--track", "--wandb-project-name", args.wandb_project_name, *entity))
            for run in runs
        ]
    for run in runs:  # a finished run whose files differ from its FINISHED marker is neither skipped nor rerun
        try:
            plot.verify_marker(run.run_dir)
        except plot.RunFileError as error:
            fail(f"{error}: the grid stops here (restore the run's files, or move the run away to run it again)")
    if args.dry_run:
        if args.launcher == "slurm":
            print(slurm_side(args))
        for run in runs:
            action, cmd = plan(run)
            if action == "refuse":
                print(f"# {refusal(run)}")
            elif cmd is None:
                note = finished_mismatch(run)
                print(f"# {run.name}: finished, skipped{'; ' + note if note else ''}")
            elif action == "extend":
                print(
                    f"OMP_NUM_THREADS=1 {shlex.join(cmd)}  # extend: {run_length(run.run_dir)} -> {run.total_timesteps}"
                )
            else:
                print(f"OMP_NUM_THREADS=1 {shlex.join(cmd)}")
        return 0
    os.makedirs(os.path.join(out, "logs"), exist_ok=True)
    grid = {
        "suite": args.suite,
        "protocol": args.protocol,
        "envs": list(dict.fromkeys(r.env for r in runs)),
        "scripts": list(dict.fromkeys(r.script for r in runs)),
        "seeds": list(dict.fromkeys(r.seed for r in runs)),
        "total_timesteps": args.total_timesteps,
        "extra": list(runs[0].extra),
        "command": shlex.join(["python", "benchmark.py", *argv]),
    }
    with open(os.path.join(out, "benchmark.json"), "w") as f:  # plot.py reads the suite's figure layout from it
        json.dump(grid, f, indent=2)
    progress = Progress(runs, out)
    if args.launcher == "local":
        signum = launch_local(runs, args.jobs or len(os.sched_getaffinity(0)), progress)
        if signum is not None:
            progress.summary()
            return 128 + signum
    elif not launch_submitit(runs, args, out, progress):
        return 0
    progress.settle()
    return progress.summary()


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except BrokenPipeError:  # `--dry-run | head`: the reader has all it wanted
        sys.stderr.close()
        sys.exit(0)
