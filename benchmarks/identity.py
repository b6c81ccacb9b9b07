"""Prove that a change did not change results: a fixed set of small runs, made by an earlier commit and by this
working tree, compared byte for byte (eval.csv and model.pt).

    python benchmarks/identity.py --against eda369e
    python benchmarks/identity.py --against eda369e --resume-across   # and: the earlier commit's run, resumed here

The set: each script (spp_ddpg, spp_td3, spp_sac) in SPP and vanilla mode under both protocols (paper, authors), and a
spp_td3 --shadow run (SPP-TD3, TD3 and the shadow: three eval files and three models), 1500 steps of InvertedPendulum-v5
with a 300-step random phase and an evaluation every 500, one torch thread; a d3g.py run of 1000 steps and a
hiro.py run of 600 steps of Hopper-v4 (episodes that end early, so segments shorter than c); and three spp_td3 runs
under each protocol that this tree interrupts, each compared with the earlier commit's uninterrupted run: stopped by
SIGTERM at env step 777 (inside an episode, and under --protocol authors inside an epoch) and resumed from the
checkpoint the signal writes; killed by SIGKILL at step 777 and resumed from its last periodic checkpoint (step 500);
and run to 1000 steps, then extended with --resume --total-timesteps 1500. 21 runs per tree, about 10 s each here.
Every eval*.csv and model*.pt a run writes is compared.

--resume-across adds the case of a run in progress across the change: the earlier commit starts each interrupted run,
and this tree resumes (or extends) it from that commit's checkpoint.

The stop: the stopped runs' env is SelfStoppingInvertedPendulum-v5 (registered below, gymnasium imports this file for
"identity:..."), InvertedPendulum-v5 that sends its own process SIGTERM inside env step $IDENTITY_STOP_AT_STEP of the
first instance a process makes (the training env), so the stop falls at the same step in every run; the earlier
commit's reference runs on the same id, unstopped. The earlier commit is checked out in a temporary git worktree; both
trees run with this Python and the portable mode's kernel settings. Exits 1 if any file differs.
"""

from __future__ import annotations

import filecmp
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import Optional

import gymnasium as gym

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STOP_AT = 777  # inside an episode and, under --protocol authors, inside the second epoch


class SelfStopping(gym.Wrapper):
    """Sends its process SIGTERM inside env step $IDENTITY_STOP_AT_STEP of the first instance the process makes."""

    instances = 0

    def __init__(self, env: gym.Env):
        super().__init__(env)
        SelfStopping.instances += 1
        stop_at = os.environ.get("IDENTITY_STOP_AT_STEP")
        self.stop_at = int(stop_at) if stop_at and SelfStopping.instances == 1 else None
        self.signal = signal.SIGKILL if os.environ.get("IDENTITY_STOP_SIGNAL") == "KILL" else signal.SIGTERM
        self.steps = 0

    def step(self, action):
        self.steps += 1
        if self.steps == self.stop_at:
            os.kill(os.getpid(), self.signal)
        return self.env.step(action)


def self_stopping(env_id: str, **kwargs) -> gym.Env:
    return SelfStopping(gym.make(env_id, **kwargs).unwrapped)


gym.register(
    "SelfStoppingInvertedPendulum-v5",
    entry_point=self_stopping,
    kwargs={"env_id": "InvertedPendulum-v5"},
    max_episode_steps=1000,
)

SHORT = ["--eval-episodes", "2", "--batch-size", "32", "--quiet", "--torch-threads", "1"]
SPP = [
    *("--total-timesteps", "1500", "--random-samples", "300", "--eval-every", "500", "--normalize-every", "500"),
    *("--cm-batch-size", "32", "--gradient-steps", "5", *SHORT),
]
D3G = ["--total-timesteps", "1000", "--random-samples", "300", "--eval-every", "500", "--log-every", "100", *SHORT]
# an extended run's buffer is given at the start, as large as the longest run: what a run started with 1500 holds
EXTENDED, EXTEND_FROM = ("--buffer-size", "1500"), 1000
HIRO = ["--total-timesteps", "600", "--random-samples", "200", "--eval-every", "200", "--log-every", "100", *SHORT]


@dataclass(frozen=True)
class Run:
    script: str
    flags: tuple[str, ...]
    env: str = "InvertedPendulum-v5"
    # this tree stops it at STOP_AT and resumes it, the earlier commit runs it through: "stopped" by SIGTERM (it
    # checkpoints on the signal), "killed" by SIGKILL (it resumes from its last periodic checkpoint, at 500), or
    # "extended": it runs EXTEND_FROM frames, then --resume --total-timesteps carries it on to the full length
    stopped: Optional[str] = None

    @property
    def name(self) -> str:
        parts = [f.strip("-") for f in self.flags if f in ("--vanilla", "--shadow", "paper", "authors")]
        return "_".join([self.script, *parts] + ([self.stopped] if self.stopped else []))


RUNS = (
    [
        Run(script, (*SPP, *flags, "--protocol", protocol))
        for script in ("spp_ddpg", "spp_td3", "spp_sac")
        for flags in ((), ("--vanilla",))
        for protocol in ("paper", "authors")
    ]
    + [Run("spp_td3", (*SPP, "--shadow", "--protocol", "paper"))]
    + [Run("d3g", tuple(D3G)), Run("hiro", tuple(HIRO), env="Hopper-v4")]
    + [
        Run("spp_td3", (*SPP, *flags, "--protocol", protocol), "identity:SelfStoppingInvertedPendulum-v5", stopped=how)
        for how, flags in (("stopped", ()), ("killed", ("--checkpoint-every", "500")), ("extended", EXTENDED))
        for protocol in ("paper", "authors")
    ]
)


@dataclass
class Args:
    """Compare the fixed small runs of an earlier commit and of this working tree, byte for byte."""

    against: str
    """the commit (or branch, tag) whose runs are the reference"""
    out: Optional[str] = None
    """where both sets of runs go; default a temporary directory"""
    resume_across: bool = False
    """also start each stopped run in the earlier commit and resume it in this tree"""
    only: Optional[str] = None
    """run only the runs whose name contains this (e.g. spp_td3, authors): a quick check before the whole set"""


def execute(
    tree: str, cmd: list[str], what: str, stopping: bool, stop_at: Optional[int] = None, expect: int = 0
) -> None:
    # Both trees under the same kernels, whether or not the earlier one has the portable mode: the environment
    # pins what --portable pins, for both (a tree with the mode leaves variables set outside it alone).
    try:
        from harness import PORTABLE_SETTINGS
    except ImportError:  # a tree from before the harness module
        from spp_td3 import PORTABLE_SETTINGS

    env = dict(os.environ, OMP_NUM_THREADS="1", **PORTABLE_SETTINGS)
    if stopping:  # gymnasium imports this file for the id "identity:..."
        env["PYTHONPATH"] = os.pathsep.join(
            filter(None, [os.path.dirname(os.path.abspath(__file__)), os.environ.get("PYTHONPATH")])
        )
    env.pop("IDENTITY_STOP_AT_STEP", None), env.pop("IDENTITY_STOP_SIGNAL", None)
    if stop_at is not None:
        env["IDENTITY_STOP_AT_STEP"] = str(stop_at)
    if expect == -signal.SIGKILL:
        env["IDENTITY_STOP_SIGNAL"] = "KILL"
    result = subprocess.run([sys.executable, *cmd], cwd=tree, capture_output=True, text=True, env=env)
    if result.returncode != expect:
        sys.exit(f"error: {what} in {tree} exited {result.returncode}: {result.stderr.strip().splitlines()[-1:]}")


def make_run(tree: str, run: Run, out: str, stop_in: Optional[str] = None) -> None:
    """run in tree into out; stop_in: the tree that starts it and is stopped at STOP_AT (tree then resumes it)."""
    script = f"{run.script}.py"
    cmd = [script, "--env", run.env, *run.flags, "--run-dir", os.path.join(out, run.name)]
    if stop_in is None:
        return execute(tree, [os.path.join(tree, script), *cmd[1:]], run.name, run.stopped)
    resume = [os.path.join(tree, script), "--resume", os.path.join(out, run.name)]
    if run.stopped == "extended":
        shorter = ["--total-timesteps", str(EXTEND_FROM)]
        execute(stop_in, [os.path.join(stop_in, script), *cmd[1:], *shorter], run.name, True)
        total = run.flags[run.flags.index("--total-timesteps") + 1]
        return execute(tree, [*resume, "--total-timesteps", total], f"{run.name} extended", True)
    exit_code = 128 + signal.SIGTERM if run.stopped == "stopped" else -signal.SIGKILL
    execute(stop_in, [os.path.join(stop_in, script), *cmd[1:]], run.name, True, STOP_AT, expect=exit_code)
    execute(tree, resume, f"{run.name} resumed", True)


def compare(out: str, reference: str, side: str, name: str) -> tuple[int, int]:
    before, after = os.path.join(out, reference, name), os.path.join(out, side, name)
    written = sorted(f for f in os.listdir(before) if f.startswith(("eval", "model")) and f.endswith((".csv", ".pt")))
    differing = 0
    for file in written:
        same = os.path.exists(os.path.join(after, file)) and filecmp.cmp(
            os.path.join(before, file), os.path.join(after, file), shallow=False
        )
        differing += not same
        print(f"{'same     ' if same else 'DIFFERENT'} {side}/{name}/{file}")
    return differing, len(written)


def main(argv: list[str]) -> int:
    import tyro

    args = tyro.cli(Args, args=argv)
    sys.path.insert(0, ROOT)
    out = args.out or tempfile.mkdtemp(prefix="identity-")
    tree = os.path.join(out, "tree")
    added = subprocess.run(
        ["git", "-C", ROOT, "worktree", "add", "--detach", tree, args.against], capture_output=True, text=True
    )
    if added.returncode != 0:
        sys.exit(f"error: cannot check out {args.against}: {added.stderr.strip().splitlines()[-1:]}")
    start = time.time()
    runs = [run for run in RUNS if args.only is None or args.only in run.name]
    try:
        for run in runs:
            make_run(tree, run, os.path.join(out, "before"))
        for run in runs:
            make_run(ROOT, run, os.path.join(out, "after"), stop_in=ROOT if run.stopped else None)
        across = [run for run in runs if run.stopped] if args.resume_across else []
        for run in across:
            make_run(ROOT, run, os.path.join(out, "across"), stop_in=tree)
    finally:
        subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", tree], capture_output=True)
    differing, files = 0, 0
    for side, compared in (("after", runs), ("across", across)):
        for run in compared:
            d, n = compare(out, "before", side, run.name)
            differing, files = differing + d, files + n
    print(
        f"{len(runs)} runs (+{len(across)} resumed across), {files - differing} of {files} files byte-identical to "
        f"{args.against}; {time.time() - start:.0f} s; runs in {out}"
    )
    return 1 if differing else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
