"""What a full reproduction costs, from the speed of the runs made here: CPU-hours for S seeds of F frames each.

    python benchmarks/cost.py results/fig3-authors-300k results/fig4-authors-300k --seeds 10 --frames 3000000
    python benchmarks/cost.py results/fig3-authors-300k results/fig4-authors-300k --suite fig3 fig4 --protocol authors
    python benchmarks/cost.py results/fig4-authors-100k --windows

Per finished run under the roots that wrote timing.csv (issue 31; committed with the run, so a clone prices it): the
CPU seconds per frame of its 25k-frame windows past the random phase, what the run cost whatever shared the cores.
Else, per finished run: its learning phase's wall-clock seconds per env frame, from the TensorBoard
event files it wrote (they stay on the machine that ran it; git keeps eval.csv, config.json and the FINISHED
marker only): between two consecutive evaluations past the random phase (and, for SPP under the authors'
protocol, past the CM pre-training samples), within one process (a resumed run writes a new event file, so the
time between sessions is not counted), evaluations included. Then per env and algorithm: the median over its
runs, hence hours for `--seeds` runs of `--frames` frames, one torch thread each (what benchmark.py launches). The
random phase and the pre-training samples (no updates) are left out of the cost: a few minutes a run.

With --suite, a second table prices benchmark.py's grid of those suites (its runs and their frames, e.g. the
authors' run lengths under --protocol authors) at the measured rates; an env and algorithm with no run measured
here is listed with its frames and left out of the total.

--probes ROOT...: short runs made only to time a pair that the long runs do not cover, e.g. every pair of both
suites at 10k frames with a 2k random phase and a small buffer (results/README.md has the command). A probe's
rate prices a pair only where no run under the roots measures it; where both measure a pair, a table sets the
probe's rate beside the long runs' (how far an early, short run's speed is from a long run's).

--windows: instead, one row per finished run with timing.csv: what a frame cost from its first 25k-frame window
of learning to its last (CPU ms per frame of each, and of all of them), the CPU seconds of the phase before it
(random steps, CM pre-training samples; none for the authors' vanilla runs, which update from their first full batch
on) where one process timed it, the wall ms per frame and the load it ran beside.

The rate is what this machine gave with two trainings at once on its two cores (and, at times, other work
beside them: the rate depends on the load). Prints markdown tables.
"""

from __future__ import annotations

import argparse
import csv
import glob
import os
import statistics
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import benchmark  # noqa: E402  (the grid of a suite)
import plot  # noqa: E402  (the labels of runs, as the figures name them)


def timing_rows(path: str) -> list[dict]:
    """timing.csv's rows, each with `taken` (every env step, the CM pre-training's among them) and `frame` (the env
    steps as eval.csv counts them), in either of the file's forms: `env_step,steps_taken,...` (from issue 45 on:
    env_step counts as eval.csv's does) or the earlier `env_step,frame,...` (env_step the steps taken)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    try:
        for row in rows:
            row["taken"], row["frame"] = (
                (row["env_step"], row["frame"]) if "frame" in row else (row["steps_taken"], row["env_step"])
            )
    except KeyError as error:
        raise plot.RunFileError(f"{path}: not timing.csv's columns (KeyError: {error})") from None
    return rows


def cpu_rate(run_dir: str, start: int) -> tuple[float, int]:
    """(CPU seconds per frame, frames measured) from the run's timing.csv: its windows that begin at or past the
    step taken `start` (the random phase, the CM pre-training samples) and were timed within one process. What the run
    itself cost, whatever shared the cores; (nan, 0) where it has no such window."""
    path = os.path.join(run_dir, "timing.csv")
    seconds = frames = 0.0
    if os.path.isfile(path):
        rows = timing_rows(path)
        try:
            for before, row in zip(rows, rows[1:]):
                if row["cpu_s"] and int(before["taken"]) >= start:
                    seconds, frames = seconds + float(row["cpu_s"]), frames + int(row["frame"]) - int(before["frame"])
        except (KeyError, TypeError, ValueError) as error:
            raise plot.RunFileError(f"{path}: not timing.csv's columns ({type(error).__name__}: {error})") from None
    return (seconds / frames if frames else float("nan")), int(frames)


def windows(run_dir: str, start: int) -> dict:
    """What a frame of the run cost, window by window, from its timing.csv: `ms` the CPU ms per frame of each window
    that begins at or past the step taken `start` and was timed within one process, in order; `before` the CPU
    seconds of the windows that end at or before `start` ("none" where there are none, None where any of them was not
    timed in one process: a resume); `wall_ms` the wall ms per frame past `start`; `load` the (min, max) 1-minute
    load over the run's rows."""
    rows = timing_rows(os.path.join(run_dir, "timing.csv"))
    try:
        pairs = [
            (int(a["taken"]), int(b["taken"]), int(b["frame"]) - int(a["frame"]), b) for a, b in zip(rows, rows[1:])
        ]
        ms = [1000 * float(b["cpu_s"]) / frames for s0, _, frames, b in pairs if s0 >= start and frames and b["cpu_s"]]
        early = [b["cpu_s"] for _, s1, _, b in pairs if s1 <= start]
        before = (sum(map(float, early)) if all(early) else None) if early else "none"
        past = [(a, b) for a, b in zip(rows, rows[1:]) if int(a["taken"]) >= start]
        wall = sum(float(b["wall_s"]) - float(a["wall_s"]) for a, b in past)
        frames = sum(int(b["frame"]) - int(a["frame"]) for a, b in past)
        loads = [float(r["load1"]) for r in rows if r["load1"]]
    except (KeyError, TypeError, ValueError) as error:
        raise plot.RunFileError(
            f"{run_dir}/timing.csv: not timing.csv's columns ({type(error).__name__}: {error})"
        ) from None
    wall_ms = 1000 * wall / frames if frames else float("nan")
    return dict(ms=ms, before=before, wall_ms=wall_ms, load=(min(loads), max(loads)) if loads else None)


def print_windows(roots: list[str], allow_mismatch: bool) -> int:
    """--windows: a row per finished run with timing.csv (what a frame cost from the first window to the last)."""
    print("| run | windows | first | last | all: mean (min-max) | before learning, CPU s | wall ms per frame | load |")
    print("|---|---|---|---|---|---|---|---|")
    shown = 0
    for root in roots:
        for run in plot.read_root(root, allow_mismatch):
            if not (run.finished and os.path.isfile(os.path.join(run.path, "timing.csv"))):
                continue
            args = plot.read_config(os.path.join(run.path, "config.json"))["args"]
            # the authors' vanilla runs update from their first full batch on, inside their random phase
            learns_at_once = args.get("schedule") == "episodes" and args.get("vanilla", False)
            cost = windows(run.path, 0 if learns_at_once else args.get("random_samples") or 0)
            ms = cost["ms"]
            if not ms:
                continue
            shown += 1
            spread = f"{statistics.fmean(ms):.2f} ({min(ms):.2f}-{max(ms):.2f})"
            before = {None: "resumed", "none": "none"}.get(cost["before"]) or f"{cost['before']:.1f}"
            load = "" if cost["load"] is None else f"{cost['load'][0]:.1f}-{cost['load'][1]:.1f}"
            print(
                f"| {run.env} {run.label} {run.seed} | {len(ms)} | {ms[0]:.2f} | {ms[-1]:.2f} | {spread} | {before} | "
                f"{cost['wall_ms']:.2f} | {load} |"
            )
    if not shown:
        print("error: no finished run with timing.csv under the roots", file=sys.stderr)
        return 2
    return 0


def learning_rates(run_dir: str) -> tuple[float, int]:
    """(seconds per frame, frames measured) past the run's random phase: timing.csv's CPU seconds where the run wrote
    it (issue 31), else the wall time between its evaluations from its TensorBoard events."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    args = plot.read_config(os.path.join(run_dir, "config.json"))["args"]
    timed = cpu_rate(run_dir, args.get("random_samples") or 0)
    if timed[1]:
        return timed
    # the evaluations' x axis: frames after the CM pre-training samples (authors' protocol, SPP), else every frame
    shifted = args.get("frame_budget") == "after-pretraining" and not args.get("vanilla", False)
    start = 0 if shifted else args.get("random_samples") or 0
    seconds = frames = 0.0
    for path in sorted(glob.glob(os.path.join(run_dir, "events.out.tfevents.*"))):
        events = EventAccumulator(path, size_guidance={"scalars": 0})
        events.Reload()
        if "charts/eval_return" not in events.Tags()["scalars"]:
            continue
        points = [(e.step, e.wall_time) for e in events.Scalars("charts/eval_return")]
        past = [(step, wall) for step, wall in points if step > start]
        for (s0, w0), (s1, w1) in zip(past, past[1:]):
            seconds, frames = seconds + (w1 - w0), frames + (s1 - s0)
    return (seconds / frames if frames else float("nan")), int(frames)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("roots", nargs="+")
    parser.add_argument("--seeds", type=int, default=10, help="runs per env and algorithm (the paper: 10)")
    parser.add_argument("--frames", type=int, default=3_000_000, help="frames per run (the paper's curves: 2-3M)")
    parser.add_argument("--suite", nargs="*", default=[], help="price benchmark.py's grid of these suites, too")
    parser.add_argument("--protocol", default="authors", choices=["paper", "authors"], help="the suites' protocol")
    parser.add_argument("--probes", nargs="*", default=[], help="roots of short timing runs, for pairs the roots lack")
    parser.add_argument(
        "--allow-mismatch",
        action="store_true",
        help="read a run whose files differ from its FINISHED marker's digests, marked unverified, not refuse it",
    )
    parser.add_argument(
        "--windows", action="store_true", help="a row per run: CPU ms per frame from its first window to its last"
    )
    options = parser.parse_args()
    try:
        if options.windows:
            return print_windows(options.roots, options.allow_mismatch)
        groups = measured_rates(options.roots, options.allow_mismatch)
        probed = measured_rates(options.probes, options.allow_mismatch) if options.probes else {}
    except plot.RunFileError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if not groups:
        print("error: no finished run with event files under the roots", file=sys.stderr)
        return 2
    print(f"| env | algorithm | runs | ms per frame (median, range) | hours for {options.seeds} x {options.frames:,} |")
    print("|---|---|---|---|---|")
    total = 0.0
    for (env, label), rates in sorted(groups.items()):
        ms = sorted(1000 * rate for rate, _ in rates)
        hours = statistics.median(ms) / 1000 * options.frames * options.seeds / 3600
        total += hours
        spread = f"{ms[0]:.1f}-{ms[-1]:.1f}" if len(ms) > 1 else "one run"
        print(f"| {env} | {label} | {len(ms)} | {statistics.median(ms):.1f} ({spread}) | {hours:,.0f} |")
    print(f"| all | | | | {total:,.0f} CPU-hours |")
    median = {key: statistics.median(rate for rate, _ in rates) for key, rates in groups.items()}
    source = dict.fromkeys(median, "runs")
    if options.probes:
        probed = {key: statistics.median(r for r, _ in rates) for key, rates in probed.items()}
        print()
        print("| env | algorithm | probe ms per frame | long runs' ms per frame | probe / long runs |")
        print("|---|---|---|---|---|")
        for key, rate in sorted(probed.items()):
            long_runs = f"{1000 * median[key]:.1f} | {rate / median[key]:.2f}" if key in median else "none | "
            print(f"| {key[0]} | {key[1]} | {1000 * rate:.1f} | {long_runs} |")
        for key, rate in probed.items():
            if key not in median:
                median[key], source[key] = rate, "probe"
    if options.suite:
        print()
        price_suites(options.suite, options.protocol, options.seeds, median, source)
    return 0


def measured_rates(roots: list[str], allow_mismatch: bool = False) -> dict[tuple[str, str], list[tuple[float, int]]]:
    """(env, algorithm) -> [(seconds per frame, frames measured)] of the finished runs under the roots; a run's
    files are checked against its FINISHED marker (plot.read_root), a run without one is noted as unverified."""
    groups: dict[tuple[str, str], list[tuple[float, int]]] = {}
    for root in roots:
        for run in plot.read_root(root, allow_mismatch):
            timed = os.path.isfile(os.path.join(run.path, "timing.csv"))  # committed: priced in a clone too
            if run.finished and (timed or glob.glob(os.path.join(run.path, "events.out.tfevents.*"))):
                rate, frames = learning_rates(run.path)
                if frames:
                    groups.setdefault((run.env, run.label), []).append((rate, frames))
                else:
                    print(f"note: {run.path} has no two evaluations past its random phase; left out", file=sys.stderr)
    return groups


def earlier_version(env: str) -> str:
    """The -v0 id of one of envs/'s -v1 ids (the -v1 physics weighs capsules as MuJoCo before 2.1.1 did: other body
    masses and inertias, the same geoms, contacts and steps, so a -v0 run's seconds per frame price its -v1 twin;
    DoggoGoal steps at the same speed under both within noise); any other id is itself."""
    return env[: -len("-v1")] + "-v0" if env.endswith("-v1") else env


def price_suites(
    suites: list[str], protocol: str, seeds: int, rate: dict[tuple[str, str], float], source: dict[tuple[str, str], str]
) -> None:
    """benchmark.py's runs of the suites with `seeds` seeds, at the measured seconds per frame of their env and
    algorithm (`source`: measured by the long runs or by a probe)."""
    cost: dict[tuple[str, str, str], list[int]] = {}
    for suite in suites:
        # fig6 and fig7 (the shadow, the ablations) run the paper protocol only; a variant is its own algorithm
        chosen = "paper" if suite in benchmark.VARIANT_SUITES else protocol
        args = benchmark.parse_cli(["--suite", suite, "--protocol", chosen, "--seeds", f"1-{seeds}"])
        for run in benchmark.build_grid(args, ())[0]:
            label = plot.LABELS.get(run.algo, run.algo)
            cost.setdefault((suite, run.env, label), []).append(run.total_timesteps)
    print(
        f"| suite | env | algorithm | runs | frames each | rate from | CPU-hours ({protocol} protocol, {seeds} seeds) |"
    )
    print("|---|---|---|---|---|---|---|")
    measured = 0.0
    missing = []
    for (suite, env, label), frames in cost.items():
        key = (env, label) if (env, label) in rate else (earlier_version(env), label)
        if key in rate:
            hours = rate[key] * sum(frames) / 3600
            measured += hours
            shown = f"{source[key]}{'' if key[0] == env else f' ({key[0]})'} | {hours:,.0f}"
        else:
            missing.append(len(frames))
            shown = "none | not measured here"
        print(f"| {suite} | {env} | {label} | {len(frames)} | {frames[0]:,} | {shown} |")
    print(f"| all measured | | | | | | {measured:,.0f} |")
    if missing:
        print(f"\n{len(missing)} of {len(cost)} env-algorithm pairs ({sum(missing)} runs) have no measured rate here.")


if __name__ == "__main__":
    sys.exit(main())
