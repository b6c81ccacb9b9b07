"""Steps per second of this working tree against an earlier commit, measured side by side in one run.

    python benchmarks/commit_speed.py --against b773361
    python benchmarks/commit_speed.py --against b773361 --scripts spp_td3 spp_sac --env Ant-v4 --rounds 3

The earlier commit is checked out in a temporary git worktree. Round after round, for each script and mode (SPP,
then vanilla), the earlier tree's run and this tree's run go one after the other (their order alternating between
rounds, so a drift of the machine's speed falls on both alike), each a subprocess with one torch thread on the same
seed and flags. A run's rate is its training phase's env steps per second, from its charts/SPS events (the random
phase left out: benchmarks/compare.py's `sps`). Printed per script and mode: each tree's median rate and the median
over rounds of this tree's rate over the earlier one's in the same round. Run it with nothing else on the machine:
what it compares is a few percent.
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


def run_once(tree: str, script: str, vanilla: bool, args: Args, out: str) -> float:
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
    result = subprocess.run(cmd, cwd=tree, capture_output=True, text=True, env=dict(os.environ, OMP_NUM_THREADS="1"))
    if result.returncode != 0:
        sys.exit(f"error: {script} in {tree} exited {result.returncode}: {result.stderr.strip().splitlines()[-1:]}")
    return sps(run_dir)[1]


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
                    order = [(tree, before), (ROOT, after)]
                    for where, rates in order if r % 2 == 0 else order[::-1]:
                        rates.append(run_once(where, script, vanilla, args, out))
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
