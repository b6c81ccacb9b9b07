"""Fault injection: SIGKILL runs at random moments, resume them, and compare with the uninterrupted run.

    python benchmarks/fault_injection.py --kills 10            # each script, SPP and vanilla
    python benchmarks/fault_injection.py --scripts spp_td3.py --modes spp --kills 4

For each script and mode it makes one uninterrupted run, then runs the same config again, killing it with
SIGKILL after a random delay (anywhere in a process's life: start-up, the random phase, updates, evaluation, a
checkpoint being written, the replay of a resume) and resuming it with --resume, until it has been killed
--kills times; the last resume runs to the end. The run checkpoints every --checkpoint-every steps, so kills
often land inside a checkpoint write. It prints how many kills each run survived and whether its eval.csv
and final networks are identical to the uninterrupted run's; the exit code is 1 if any differs.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field

import torch
import tyro

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@dataclass
class Args:
    scripts: list[str] = field(default_factory=lambda: ["spp_td3.py", "spp_ddpg.py", "spp_sac.py"])
    """the training scripts to torment"""
    modes: list[str] = field(default_factory=lambda: ["spp", "vanilla"])
    """spp, vanilla or both"""
    kills: int = 10
    """SIGKILLs per run"""
    env: str = "Pendulum-v1"
    """env id of the runs"""
    total_timesteps: int = 3000
    """env steps of each run"""
    checkpoint_every: int = 100
    """env steps between checkpoints: small, so kills often hit a checkpoint being written"""
    seed: int = 0
    """seed of the kill delays (the runs themselves use --seed 1)"""
    out: str = ""
    """where the runs go; default a new temporary directory"""


def run_flags(args: Args, mode: str) -> list[str]:
    return [
        "--env",
        args.env,
        "--total-timesteps",
        str(args.total_timesteps),
        "--random-samples",
        "300",
        "--eval-every",
        "250",
        "--eval-episodes",
        "2",
        "--batch-size",
        "32",
        "--cm-batch-size",
        "32",
        "--gradient-steps",
        "10",
        "--cm-update-every",
        "100",
        "--cm-update-batches",
        "5",
        "--buffer-mode",
        "fifo",
        "--buffer-size",
        "1000",
        "--checkpoint-every",
        str(args.checkpoint_every),
        "--quiet",
        *(["--vanilla"] if mode == "vanilla" else []),
    ]


def launch(script: str, flags: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, os.path.join(HERE, script), *flags],
        cwd=HERE,
        env=dict(os.environ, OMP_NUM_THREADS="1"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def checkpoint_step(run_dir: str) -> int:
    path = os.path.join(run_dir, "checkpoint", "state.pt")
    return torch.load(path, weights_only=True)["step"] if os.path.exists(path) else 0


def same_models(a: str, b: str) -> bool:
    ma, mb = (torch.load(os.path.join(d, "model.pt"), weights_only=True) for d in (a, b))

    def flat(m):
        return {(k, n): t for k, v in m.items() for n, t in (v.items() if isinstance(v, dict) else [("", v)])}

    fa, fb = flat(ma), flat(mb)
    return fa.keys() == fb.keys() and all(
        torch.equal(fa[k], fb[k]) if torch.is_tensor(fa[k]) else fa[k] == fb[k] for k in fa
    )


def torment(args: Args, script: str, mode: str, out: str, rng: random.Random) -> dict:
    reference, faulty = os.path.join(out, f"{script}-{mode}-reference"), os.path.join(out, f"{script}-{mode}-killed")
    began, startup = time.time(), None
    process = launch(script, [*run_flags(args, mode), "--run-dir", reference])
    while process.poll() is None:  # start-up ends when the logs open (imports, envs, networks)
        if startup is None and os.path.exists(os.path.join(reference, "eval.csv")):
            startup = time.time() - began
        time.sleep(0.01)
    if process.returncode != 0:
        sys.exit(f"the uninterrupted {script} {mode} run failed: {process.stderr.read().strip()}")
    duration = time.time() - began
    # a resume starts up slower than a fresh run (it loads and replays): delays from half a start-up to one and
    # a half plus half a share of the run land some kills in start-up and most in training, and a run moves
    # on by less than a share per kill, so it is still going when the last kill comes
    shortest, longest = 0.5 * startup, 1.5 * startup + 0.5 * (duration - startup) / max(args.kills, 1)
    kills, resumed_from, flags = 0, [], [*run_flags(args, mode), "--run-dir", faulty]
    while True:
        process = launch(script, flags)
        if kills < args.kills:
            try:  # a delay anywhere in a process's life, start-up included
                process.wait(timeout=rng.uniform(shortest, longest))
            except subprocess.TimeoutExpired:
                process.send_signal(signal.SIGKILL)
                process.wait()
                kills += 1
                resumed_from.append(checkpoint_step(faulty))
                # a kill before the run wrote its config.json leaves nothing to resume: it starts afresh (as
                # benchmark.py's relaunch would), over whatever it left
                started = os.path.exists(os.path.join(faulty, "config.json"))
                flags = (
                    ["--resume", faulty] if started else [*run_flags(args, mode), "--run-dir", faulty, "--overwrite"]
                )
                continue
        if process.wait() != 0:
            sys.exit(f"{script} {mode}: a resumed run failed: {process.stderr.read().strip()}")
        break
    with open(os.path.join(reference, "eval.csv"), "rb") as a, open(os.path.join(faulty, "eval.csv"), "rb") as b:
        identical = a.read() == b.read() and same_models(reference, faulty)
    return {"kills": kills, "resumed_from": resumed_from, "identical": identical}


def main(args: Args) -> int:
    out = args.out or tempfile.mkdtemp(prefix="spp-fault-injection-")
    rng = random.Random(args.seed)
    print(f"{'script':12} {'mode':8} {'kills':>5}  {'eval.csv and model':18}  resumed from env steps")
    failed = False
    for script in args.scripts:
        for mode in args.modes:
            result = torment(args, script, mode, out, rng)
            failed |= not result["identical"]
            verdict = "identical" if result["identical"] else "DIFFERENT"
            print(f"{script:12} {mode:8} {result['kills']:>5}  {verdict:18}  {result['resumed_from']}", flush=True)
    print(f"runs in {out}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(tyro.cli(Args)))
