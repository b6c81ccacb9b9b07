"""Steps per second of this working tree against an earlier commit, measured side by side in one run.

    python benchmarks/commit_speed.py --against b773361
    python benchmarks/commit_speed.py --against b773361 --scripts spp_td3 spp_sac --env Ant-v4 --rounds 3
    python benchmarks/commit_speed.py --against b773361 --one-at-a-time

The earlier commit is checked out in a temporary git worktree. Round after round, for each script and mode (SPP,
then vanilla), the earlier tree's run and this tree's run go at the same time, each a subprocess with one torch
thread pinned to its own core (the cores swapped between rounds), on the same seed and flags: whatever slows the
machine during a round (another VM on the host, a clock change) slows both runs alike, and their ratio keeps it out.
`--one-at-a-time` runs them one after the other instead (their order alternating between rounds), on one core each
round: it gives each tree's rate alone, but the ratio of two runs a minute apart scatters by about 15% on this VM.
A run's rate is its training phase's env steps per second, from its charts/SPS events (the random phase left out:
benchmarks/compare.py's `sps`). Printed per script and mode: each tree's median rate and the median over rounds of
this tree's rate over the earlier one's in the same round, with every round's ratio. Run it with nothing else on the
machine (it uses two cores): what it compares is a few percent.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field

import tyro

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)

from compare import sps  # noqa: E402


@dataclass
class Args:
    """This tree's steps per second against an earlier commit's, side by side."""

    against: str
    """the commit (or branch, tag) to compare with"""
    scripts: list[str] = field(default_factory=lambda: ["spp_td3"])
    """scripts to time, without .py (spp_ddpg, spp_td3, spp_sac)"""
    env: str = "Ant-v4"
    """env id of every run"""
    random_samples: int = 1000
    """the random phase of each run (not timed)"""
    train_steps: int = 4000
    """env steps of each run's training phase (timed)"""
    rounds: int = 3
    """rounds per script and mode; each round runs both trees once"""
    one_at_a_time: bool = False
    """run the two trees' runs one after the other on one core, not at once on two"""


def start(tree: str, script: str, vanilla: bool, args: Args, out: str, core: int) -> tuple[subprocess.Popen, str]:
    run_dir = tempfile.mkdtemp(dir=out)
    cmd = [
        sys.executable,
        os.path.join(tree, f"{script}.py"),
        *("--env", args.env, "--seed", "1", "--quiet", "--torch-threads", "1", "--run-dir", run_dir),
        *("--random-samples", str(args.random_samples)),
        *("--total-timesteps", str(args.random_samples + args.train_steps)),
        *("--eval-every", str(args.random_samples + args.train_steps), "--eval-episodes", "1"),
        *(["--vanilla"] if vanilla else []),
    ]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    pin = lambda: os.sched_setaffinity(0, {core})  # noqa: E731
    proc = subprocess.Popen(
        cmd, cwd=tree, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env, preexec_fn=pin
    )
    return proc, run_dir


def rate(proc: subprocess.Popen, run_dir: str, tree: str, script: str) -> float:
    _, err = proc.communicate()
    if proc.returncode != 0:
        sys.exit(f"error: {script} in {tree} exited {proc.returncode}: {err.strip().splitlines()[-1:]}")
    return sps(run_dir)[1]


def one_round(trees: list[str], script: str, vanilla: bool, args: Args, out: str, r: int) -> list[float]:
    """This round's rate of each tree, in the order of `trees`."""
    cores = sorted(os.sched_getaffinity(0))
    if args.one_at_a_time:
        order = range(len(trees)) if r % 2 == 0 else reversed(range(len(trees)))
        rates = {i: rate(*start(trees[i], script, vanilla, args, out, cores[0]), trees[i], script) for i in order}
        return [rates[i] for i in range(len(trees))]
    if len(cores) < 2:
        sys.exit("error: the side-by-side rounds need two cores; give --one-at-a-time")
    runs = [start(tree, script, vanilla, args, out, cores[(i + r) % 2]) for i, tree in enumerate(trees)]
    return [rate(proc, run_dir, tree, script) for (proc, run_dir), tree in zip(runs, trees)]


def main(argv: list[str]) -> int:
    args = tyro.cli(Args, args=argv)
    out = tempfile.mkdtemp(prefix="commit-speed-")
    tree = os.path.join(out, "tree")
    added = subprocess.run(["git", "-C", ROOT, "worktree", "add", "--detach", tree, args.against], capture_output=True)
    if added.returncode != 0:
        sys.exit(f"error: cannot check out {args.against}")
    try:
        print(f"| script | mode | {args.against} steps/s | this tree steps/s | this / {args.against} |")
        print("|---|---|---|---|---|")
        for script in args.scripts:
            for vanilla in (False, True):
                before, after = [], []
                for r in range(args.rounds):
                    old, new = one_round([tree, ROOT], script, vanilla, args, out, r)
                    before.append(old)
                    after.append(new)
                ratio = statistics.median(a / b for a, b in zip(after, before))
                mode = "vanilla" if vanilla else "SPP"
                print(
                    f"| {script} | {mode} | {statistics.median(before):.1f} | {statistics.median(after):.1f} | "
                    f"{ratio:.3f} (rounds: {', '.join(f'{a / b:.3f}' for a, b in zip(after, before))}) |"
                )
    finally:
        subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", tree], capture_output=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
