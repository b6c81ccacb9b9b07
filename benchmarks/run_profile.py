"""Where a real training run's time goes: one of the scripts, run as usual, with its pieces timed.

    python benchmarks/run_profile.py spp_td3.py --env Ant-v4 --total-timesteps 10000 --random-samples 5000
    python benchmarks/run_profile.py spp_td3.py --env Ant-v4 --total-timesteps 10000 --random-samples 5000 --vanilla

The script's own parse_args() and train() run in this process (with the script's one torch thread), a timer
around each of its top-level steps: update_block, train_cm, pretrain_cm, env_step, the agent's explore, the normaliser's
recomputation, evaluate, checkpoints and logging. It prints each one's total, calls and time per call, and the rate of
the training phase (the env steps after the random phase over the time from the first of them to the end of the run,
evaluation and checkpoints included). The run goes to a temporary directory unless --run-dir names one. Unlike
benchmarks/throughput.py (random transitions), the networks here train on the env's own data.
"""

import collections
import functools
import importlib
import os
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def timed(owner, name: str, totals: dict, calls: collections.Counter, label: str) -> None:
    function = getattr(owner, name)

    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            totals[label] += time.perf_counter() - start
            calls[label] += 1

    setattr(owner, name, wrapper)


def main() -> None:
    if len(sys.argv) < 2 or not sys.argv[1].endswith(".py"):
        sys.exit("usage: python benchmarks/run_profile.py spp_td3.py|spp_ddpg.py|spp_sac.py [the script's flags]")
    sys.path.insert(0, ROOT)
    mod = importlib.import_module(os.path.splitext(os.path.basename(sys.argv[1]))[0])
    agent_class = next(
        c
        for c in vars(mod).values()
        if isinstance(c, type) and c.__module__ == mod.__name__ and c.__name__.startswith("SPP")
    )
    totals, calls = collections.defaultdict(float), collections.Counter()
    for owner, name, label in [
        (mod, "update_block", "update_block"),
        (mod, "train_cm", "train_cm"),
        (mod, "pretrain_cm", "pretrain_cm"),
        (mod, "env_step", "env_step"),
        (agent_class, "explore", "explore"),
        (mod.TargetNormalizer, "update", "normaliser"),
        (mod.harness, "evaluate", "evaluate"),
        (mod.harness.Checkpoints, "save", "checkpoint"),
        (mod.harness.RunLog, "scalars", "logging"),
    ]:
        timed(owner, name, totals, calls, label)
    flags = sys.argv[2:]
    with tempfile.TemporaryDirectory() as tmp:
        if "--run-dir" not in flags:
            flags += ["--run-dir", os.path.join(tmp, "run"), "--quiet"]
        args = mod.parse_args(flags)
        mod.validate(args)
        marks = {}
        original_env_step = mod.env_step

        def env_step(env, buffer, obs, action, step):  # notes when the training phase starts
            if step == args.random_samples + 1:
                marks["train_start"] = time.perf_counter()
            return original_env_step(env, buffer, obs, action, step)

        mod.env_step = env_step
        start = time.perf_counter()
        mod.train(args)
        end = time.perf_counter()
    print(f"{sys.argv[1]} {' '.join(sys.argv[2:])}")
    print(f"{'piece':14s} {'total s':>9s} {'calls':>7s} {'us/call':>10s}")
    for label in sorted(totals, key=lambda k: -totals[k]):
        print(f"{label:14s} {totals[label]:9.2f} {calls[label]:7d} {totals[label] / calls[label] * 1e6:10.1f}")
    if "train_start" in marks:
        steps, seconds = args.total_timesteps - args.random_samples, end - marks["train_start"]
        print(
            f"training phase: {steps} env steps in {seconds:.2f} s, {steps / seconds:.0f} env steps/s "
            f"(evaluation and checkpoints included); whole run {end - start:.2f} s"
        )


if __name__ == "__main__":
    main()
