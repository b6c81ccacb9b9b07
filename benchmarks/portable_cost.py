"""What the portable mode costs: env steps per second of a training with --portable against --no-portable.

    python benchmarks/portable_cost.py --env Ant-v4 --rounds 3

Per protocol (paper, authors), round after round, one run of the script in each mode, the order alternating from
round to round (the machine's speed drifts, so the two are measured interleaved): `--total-timesteps random +
train` with one torch thread. Two figures a run: its wall-clock rate from the charts/SPS events of the training
phase (after the random phase; evaluation left out: one 1-episode evaluation at the very end), which other work on
the machine slows, and the CPU seconds the whole process used (start-up, random phase and evaluation included, the
same work in both modes), which it slows far less. Per protocol: each mode's medians and the median over rounds of
the portable run's figure over the unpinned run's of the same round; the 1-minute load average before each run.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODES = ("--no-portable", "--portable")


def measure(script: str, env_id: str, protocol: str, mode: str, random_samples: int, train: int) -> tuple[float, float]:
    """(training env steps per wall-clock second, CPU seconds of the whole run)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    total = random_samples + train
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = os.path.join(tmp, "run")
        cmd = [sys.executable, os.path.join(ROOT, script), "--env", env_id, "--protocol", protocol, mode, "--quiet"]
        cmd += ["--run-dir", run_dir, "--total-timesteps", str(total), "--random-samples", str(random_samples)]
        cmd += ["--buffer-size", str(total), "--eval-every", str(total), "--eval-episodes", "1"]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        done = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, OMP_NUM_THREADS="1"))
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        if done.returncode != 0:
            sys.exit(f"error: {' '.join(cmd)} failed: {done.stderr.strip().splitlines()[-1:]}")
        acc = EventAccumulator(run_dir, size_guidance={"scalars": 0})
        acc.Reload()
        events = [e for e in acc.Scalars("charts/SPS") if e.step > random_samples]
    if len(events) < 2:
        sys.exit(f"error: {script} under --protocol {protocol} logged too few SPS points past its random phase")
    first, last = events[0], events[-1]
    return (last.step - first.step) / (last.wall_time - first.wall_time), cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--script", default="spp_td3.py")
    parser.add_argument("--env", default="Ant-v4")
    parser.add_argument("--protocols", nargs="+", default=["paper", "authors"], choices=["paper", "authors"])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--random-samples", type=int, default=1000)
    parser.add_argument("--train-steps", type=int, default=4000, help="env steps after the random phase")
    args = parser.parse_args()
    rates = {(p, m): [] for p in args.protocols for m in MODES}
    cpus = {(p, m): [] for p in args.protocols for m in MODES}
    loads = []
    for round_ in range(args.rounds):
        for protocol in args.protocols:
            for mode in MODES if round_ % 2 == 0 else MODES[::-1]:
                loads.append(os.getloadavg()[0])
                sps, cpu = measure(args.script, args.env, protocol, mode, args.random_samples, args.train_steps)
                rates[protocol, mode].append(sps)
                cpus[protocol, mode].append(cpu)
                line = f"round {round_ + 1} {protocol:7s} {mode:13s} {sps:7.1f} steps/s {cpu:6.1f} CPU s"
                print(f"{line} (load {loads[-1]:.2f})", flush=True)
    print(f"\n{args.script} on {args.env}, {args.train_steps} training steps a run, {args.rounds} rounds")
    print(f"load average (1 min) before the runs: {min(loads):.2f} to {max(loads):.2f}")
    print("protocol  steps/s unpinned  portable  ratio  |  CPU s unpinned  portable  ratio  (ratios: median of rounds)")
    for protocol in args.protocols:
        plain, portable = rates[protocol, "--no-portable"], rates[protocol, "--portable"]
        ratio = statistics.median(b / a for a, b in zip(plain, portable))
        cpu_plain, cpu_portable = cpus[protocol, "--no-portable"], cpus[protocol, "--portable"]
        cpu_ratio = statistics.median(b / a for a, b in zip(cpu_plain, cpu_portable))
        print(
            f"{protocol:8s}  {statistics.median(plain):16.1f}  {statistics.median(portable):8.1f}  {ratio:5.2f}  |  "
            f"{statistics.median(cpu_plain):14.1f}  {statistics.median(cpu_portable):8.1f}  {cpu_ratio:5.2f}"
        )


if __name__ == "__main__":
    main()
