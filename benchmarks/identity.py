"""Prove that a change did not change results: a fixed set of small runs, made by an earlier commit and by this
working tree, compared byte for byte (eval.csv and model.pt).

    python benchmarks/identity.py --against eda369e

The set: each script (spp_ddpg, spp_td3, spp_sac) in SPP and vanilla mode under both protocols (paper, authors), and a
spp_td3 --shadow run (SPP-TD3, TD3 and the shadow: three eval files and three models), 1500 steps of InvertedPendulum-v5
with a 300-step random phase and an evaluation every 500, one torch thread: 13 runs per tree, about 10 s each here;
every eval*.csv and model*.pt a run writes is compared. The earlier commit is checked out in a temporary git worktree;
both trees run with this Python and the portable mode's kernel settings. Exits 1 if any file differs.
"""

from __future__ import annotations

import filecmp
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from typing import Optional

import tyro

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from spp_td3 import PORTABLE_SETTINGS  # noqa: E402  (the kernels both trees run with)

FLAGS = [
    "--env",
    "InvertedPendulum-v5",
    "--total-timesteps",
    "1500",
    "--random-samples",
    "300",
    "--eval-every",
    "500",
    "--normalize-every",
    "500",
    "--eval-episodes",
    "2",
    "--batch-size",
    "32",
    "--cm-batch-size",
    "32",
    "--gradient-steps",
    "5",
    "--quiet",
    "--torch-threads",
    "1",
]
RUNS = [
    (script, flags, protocol)
    for script in ("spp_ddpg", "spp_td3", "spp_sac")
    for flags in ((), ("--vanilla",))
    for protocol in ("paper", "authors")
] + [("spp_td3", ("--shadow",), "paper")]


@dataclass
class Args:
    """Compare the fixed small runs of an earlier commit and of this working tree, byte for byte."""

    against: str
    """the commit (or branch, tag) whose runs are the reference"""
    out: Optional[str] = None
    """where both sets of runs go; default a temporary directory"""


def make_runs(tree: str, out: str) -> list[str]:
    names = []
    for script, flags, protocol in RUNS:
        name = f"{script}{''.join('_' + f.strip('-') for f in flags)}_{protocol}"
        cmd = [
            sys.executable,
            os.path.join(tree, f"{script}.py"),
            *FLAGS,
            "--protocol",
            protocol,
            *flags,
            "--run-dir",
            os.path.join(out, name),
        ]
        # Both trees under the same kernels, whether or not the earlier one has the portable mode: the environment
        # pins what --portable pins, for both (a tree with the mode leaves variables set outside it alone).
        env = dict(os.environ, OMP_NUM_THREADS="1", **PORTABLE_SETTINGS)
        result = subprocess.run(cmd, cwd=tree, capture_output=True, text=True, env=env)
        if result.returncode != 0:
            sys.exit(f"error: {name} failed in {tree}: {result.stderr.strip().splitlines()[-1:]}")
        names.append(name)
    return names


def main(argv: list[str]) -> int:
    args = tyro.cli(Args, args=argv)
    out = args.out or tempfile.mkdtemp(prefix="identity-")
    tree = os.path.join(out, "tree")
    added = subprocess.run(
        ["git", "-C", ROOT, "worktree", "add", "--detach", tree, args.against], capture_output=True, text=True
    )
    if added.returncode != 0:
        sys.exit(f"error: cannot check out {args.against}: {added.stderr.strip().splitlines()[-1:]}")
    try:
        names = make_runs(tree, os.path.join(out, "before"))
        make_runs(ROOT, os.path.join(out, "after"))
    finally:
        subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", tree], capture_output=True)
    differing, files = 0, 0
    for name in names:
        before, after = (os.path.join(out, side, name) for side in ("before", "after"))
        written = sorted(
            f for f in os.listdir(before) if f.startswith(("eval", "model")) and f.endswith((".csv", ".pt"))
        )
        for file in written:
            same = os.path.exists(os.path.join(after, file)) and filecmp.cmp(
                os.path.join(before, file), os.path.join(after, file), shallow=False
            )
            differing, files = differing + (not same), files + 1
            print(f"{'same     ' if same else 'DIFFERENT'} {name}/{file}")
    print(f"{len(names)} runs, {files - differing} of {files} files byte-identical to {args.against}; runs in {out}")
    return 1 if differing else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
