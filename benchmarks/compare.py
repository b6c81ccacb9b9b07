"""Run SPP and vanilla modes of the scripts side by side and print final eval returns and steps per second.

    python benchmarks/compare.py --env Ant-v4 --total-timesteps 30000 --seeds 1 2 3

Runs `--jobs` trainings at a time (default 2, one per core, one torch thread each), each in its own run
directory under --out, then prints one row per algorithm and mode: the final evaluation return of every
seed, their mean and std, the best evaluation of every seed, the steps per second of the whole run
(charts/SPS at the end, random phase and evaluations included), and of its training phase alone (env steps
over wall time between the first and last charts/SPS point, which come after the random phase;
evaluations included).
Extra flags after `--` go to every run.
"""

import argparse
import csv
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ALGORITHMS = {"spp_ddpg.py": ("SPP-DDPG", "DDPG"), "spp_td3.py": ("SPP-TD3", "TD3"), "spp_sac.py": ("SPP-SAC", "SAC")}


def sps(run_dir: str) -> tuple[float, float]:
    """(steps per second of the whole run, of the training phase) from the charts/SPS events."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(run_dir, size_guidance={"scalars": 0})
    acc.Reload()
    events = acc.Scalars("charts/SPS")
    first, last = events[0], events[-1]
    return last.value, (last.step - first.step) / max(last.wall_time - first.wall_time, 1e-9)


def run(job):
    script, vanilla, seed, args, extra = job
    name = f"{os.path.splitext(script)[0]}{'_vanilla' if vanilla else ''}_{seed}"
    run_dir = os.path.join(args.out, name)
    cmd = [
        sys.executable,
        os.path.join(ROOT, script),
        "--env",
        args.env,
        "--total-timesteps",
        str(args.total_timesteps),
        "--seed",
        str(seed),
        "--run-dir",
        run_dir,
        "--quiet",
        *(["--vanilla"] if vanilla else []),
        *extra,
    ]
    start = time.time()
    result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0:
        return (
            job,
            None,
            f"failed: {result.stderr.strip().splitlines()[-1] if result.stderr.strip() else result.returncode}",
        )
    with open(os.path.join(run_dir, "eval.csv")) as f:
        rows = list(csv.DictReader(f))
    returns = [float(r["return_mean"]) for r in rows]
    return job, (returns[-1], max(returns), *sps(run_dir), time.time() - start), None


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="Ant-v4")
    parser.add_argument("--total-timesteps", type=int, default=30_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument(
        "--scripts", nargs="+", default=[s for s in ALGORITHMS if os.path.exists(os.path.join(ROOT, s))]
    )
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", default=os.path.join(ROOT, "runs", f"compare_{int(time.time())}"))
    argv = sys.argv[1:]
    extra = argv[argv.index("--") + 1 :] if "--" in argv else []
    args = parser.parse_args(argv[: argv.index("--")] if "--" in argv else argv)
    jobs = [(s, v, seed, args, extra) for s in args.scripts for v in (False, True) for seed in args.seeds]
    with ThreadPoolExecutor(args.jobs) as pool:
        results = list(pool.map(run, jobs))
    print(
        f"env {args.env}, {args.total_timesteps} env steps, seeds {args.seeds}, {args.jobs} runs at a time, "
        f"extra flags {extra or 'none'}; runs in {args.out}"
    )
    print(
        f"{'algorithm':<10} {'final eval return per seed':<28} {'mean':>8} {'std':>7}  {'best eval per seed':<24} "
        f"{'SPS':>5} {'train SPS':>9} {'wall s':>6}"
    )
    for script in args.scripts:
        for vanilla in (False, True):
            rows = [(job, res, err) for job, res, err in results if job[0] == script and job[1] == vanilla]
            ok = [res for _, res, err in rows if res is not None]
            errors = [err for _, _, err in rows if err]
            returns = [r[0] for r in ok]
            label = ALGORITHMS[script][1 if vanilla else 0]
            per_seed = " ".join(f"{r:.1f}" for r in returns)
            best = " ".join(f"{r[1]:.1f}" for r in ok)
            if ok:
                print(
                    f"{label:<10} {per_seed:<28} {np.mean(returns):>8.1f} {np.std(returns):>7.1f}  {best:<24} "
                    f"{np.mean([r[2] for r in ok]):>5.0f} {np.mean([r[3] for r in ok]):>9.0f} "
                    f"{np.mean([r[4] for r in ok]):>6.0f}"
                )
            for err in errors:
                print(f"{label:<10} {err}")


if __name__ == "__main__":
    main()
