"""Appendix E.2, Figure 8: how the states in an SPP run's replay buffer differ from a vanilla run's.

    python analysis/buffer_distribution.py runs/x/spp_td3_1 runs/x/spp_td3_vanilla_1
    # -> runs/x/buffer_distribution_spp_td3_1_vs_spp_td3_vanilla_1.png, .csv and .md
    python analysis/buffer_distribution.py runs/x/shadow_1     # a --shadow run: its SPP-TD3 and TD3 buffers
    # -> runs/x/buffer_distribution_shadow_1.png, .csv and .md

Each run's replay buffer is read from its last checkpoint with the training script's own ReplayBuffer and
Checkpoints code. The states s_t of both buffers go through one untrained random encoder, state dim -> 20 tanh
-> 10 tanh -> 2 (PyTorch's default nn.Linear init, as in the paper, drawn from a fixed seed), and are counted on
one common 2D grid. The figure shows each run's density histogram after several amounts of experience and
the cross-entropy of the two discretised distributions against the amount of experience.

Definitions (the paper leaves them open):
- amount of experience: the first n stored transitions after the random phase, in the order they were
  collected, the same n for both runs (the paper excludes the random phase; with one seed both scripts
  collect the very same random transitions). In a fifo buffer that has wrapped, the oldest transitions are
  gone and n counts from the oldest one kept.
- grid: `--bins` x `--bins` equal cells spanning the encodings of all compared transitions of both runs, or, with
  `--grid-runs`, of every run named there too (each cut to the fewest compared transitions any of them has, and
  the comparison with them): give each pair and control of a task the same `--grid-runs`, all of the task's runs,
  and every file of the task is counted on one grid (results/README.md, "The rules of part 3 (issue 44)"). The
  CSV's grid_* columns say which grid a file was counted on.
- distributions: p = (counts / n + epsilon) / (1 + cells * epsilon), so no cell is empty; both
  histograms are smoothed the same way, hence H(p, p) = H(p).
- cross-entropy, in nats: H(p, q) = -sum_i p_i log q_i, p the first run (SPP), q the second (vanilla): the
  cost of coding SPP's states with the vanilla buffer's distribution. It is at least H(p) (Gibbs), and it
  grows where SPP's states fall in cells the vanilla buffer rarely visits; a cell vanilla never visited costs
  log(1 / epsilon), 13.8 nats at 1e-6. The table also gives H(q, p), H(p) and H(q).
"""

from __future__ import annotations

import contextlib
import csv
import importlib
import io
import json
import math
import os
import sys
from dataclasses import dataclass
from typing import Annotated, Any, Optional

import numpy as np
import torch
import tyro

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:  # run as `python analysis/buffer_distribution.py`: the scripts are one level up
    sys.path.insert(0, ROOT)

from analysis import fail, parse_cli  # noqa: E402

SCRIPTS = ("spp_ddpg", "spp_td3", "spp_sac")  # their ReplayBuffer and Checkpoints are the same code
NAME = "buffer_distribution"
BUFFER = "replay"  # the name a run's own replay buffer has in its checkpoint
SHADOW_BUFFERS = (("spp_td3", "SPP-TD3"), ("td3", "TD3"))  # a --shadow run's two collectors, as spp_td3.py names them


@dataclass
class Args:
    """Figure 8 of the paper for two runs of one env: density histograms of their replay buffers' states under a
    random 2D encoder, and the cross-entropy of the two against the amount of experience."""

    runs: tyro.conf.Positional[Annotated[tuple[str, ...], tyro.conf.arg(metavar="SPP_RUN VANILLA_RUN | SHADOW_RUN")]]
    """two run directories of the same env, each with config.json and checkpoint/: the SPP run first, the vanilla run
    second (the cross-entropy is H(first, second)); or one --shadow run of spp_td3.py, whose SPP-TD3 and TD3 buffers are
    compared"""
    out: Optional[str] = None
    """directory for the PNG, CSV and markdown; default: the directory holding the first run"""
    seed: int = 0
    """seed of the random encoder's initial weights"""
    bins: int = 50
    """cells per axis of the common grid"""
    epsilon: float = 1e-6
    """probability added to every cell before renormalising (so that empty cells have a finite log)"""
    fractions: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0)
    """amounts of experience, as fractions of the compared transitions, at which the histograms are drawn"""
    curve_points: int = 20
    """amounts of experience (evenly spaced, the last one all) at which the cross-entropy is computed"""
    include_random_phase: bool = False
    """compare every stored transition, the random phase's included (the paper leaves it out)"""
    standardize: bool = False
    """standardise each state dim by the mean and std of both buffers before encoding (the paper encodes raw states; raw
    large-valued dims saturate the tanh layers)"""
    grid_runs: tuple[str, ...] = ()
    """run directories (plain runs of the same env) whose compared states the grid spans too, each run cut to the fewest
    compared transitions any of them or the two compared runs has (the comparison too); --standardize then uses all of
    them. Give every pair and control of a task the same list, all of its runs, to count them on one grid"""


# ----------------------------------------------------------------------------- reading a run's buffer
@dataclass
class Run:
    dir: str
    config: dict
    buffer_name: str  # its name in the checkpoint
    buffer: Any  # the training script's ReplayBuffer
    label: str
    start: int  # the first stored transition (0 = oldest kept) that the comparison uses

    @property
    def compared(self) -> int:
        return self.buffer.size - self.start

    @property
    def overwritten(self) -> int:
        """Transitions a fifo ring has dropped since the run began."""
        return self.buffer.added - self.buffer.size


def read_config(run_dir: str) -> dict:
    if not os.path.isdir(run_dir):
        fail(f"{run_dir}: no such run directory")
    path = os.path.join(run_dir, "config.json")
    try:
        with open(path) as f:
            config = json.load(f)
    except FileNotFoundError:
        fail(f"{run_dir}: not a run directory (it has no config.json)")
    except (OSError, ValueError) as error:
        fail(f"{path} is unreadable ({type(error).__name__}: {error})")
    args = config.get("args") if isinstance(config, dict) else None
    if not isinstance(args, dict):
        fail(f'{path} has no "args" (not a config.json of spp_*.py)')
    missing = [k for k in ("obs_dim", "action_dim") if k not in config]
    missing += [f"args.{k}" for k in ("env", "buffer_size", "buffer_mode", "random_samples") if k not in args]
    if missing:
        fail(f"{path} lacks {', '.join(missing)}")
    return config


def label_of(args: dict) -> str:
    """SPP-TD3, TD3, ... for a script's default exp_name; a variant's own name (fig7's spp_td3_no_consistency, ...)
    as it is, as plot.py shows them."""
    name = str(args.get("exp_name") or "spp_td3")
    base = name.removeprefix("spp_")
    if base not in ("ddpg", "td3", "sac"):
        return name
    return base.upper() if args.get("vanilla") else f"SPP-{base.upper()}"


def script_of(config: dict):
    """The module of the script that wrote the run (exp_name td3, spp_td3 or spp_td3_<variant>: spp_td3), so that
    its own code reads its buffer; spp_td3 for a name of no script (the three share that code)."""
    base = str(config["args"].get("exp_name") or "").removeprefix("spp_").split("_")[0]
    return importlib.import_module(f"spp_{base}" if f"spp_{base}" in SCRIPTS else "spp_td3")


def load_buffer(run_dir: str, config: dict, name: str):
    """The replay buffer `name` of the run's last checkpoint, on the CPU."""
    script, args = script_of(config), config["args"]
    buffer = script.harness.ReplayBuffer(
        args["buffer_size"], config["obs_dim"], config["action_dim"], args["buffer_mode"], torch.device("cpu")
    )
    captured = io.StringIO()
    try:
        # the script reports a damaged checkpoint with its own `error:` line, which tells a trainer to start over
        with contextlib.redirect_stderr(captured):
            state = script.harness.Checkpoints(run_dir, script.__name__).load({name: buffer})
    except SystemExit:
        reason = captured.getvalue().strip().removeprefix("error: ").split("; start the run again")[0]
        fail(f"{run_dir}: cannot read its replay buffer: {reason}")
    if state is None:
        fail(
            f"{run_dir} has no checkpoint/state.pt: its replay buffer is saved with each checkpoint "
            f"(--checkpoint-every and at the end of the run)"
        )
    return buffer


def load_run(run_dir: str, include_random_phase: bool, buffer_name: str = BUFFER, label: Optional[str] = None) -> Run:
    config = read_config(run_dir)
    buffer = load_buffer(run_dir, config, buffer_name)
    first_kept = buffer.added - buffer.size  # how many transitions were collected before the oldest one kept
    random_left = 0 if include_random_phase else max(0, config["args"]["random_samples"] - first_kept)
    start = min(random_left, buffer.size)
    run = Run(run_dir, config, buffer_name, buffer, label or label_of(config["args"]), start)
    if run.compared == 0:
        fail(
            f"{run_dir}: no stored transitions after the random phase ({buffer.size} stored, random_samples "
            f"{config['args']['random_samples']}); --include-random-phase compares them all"
        )
    return run


def states(buffer, first: int, stop: int) -> torch.Tensor:
    """s_t of the stored transitions first..stop-1, counted in collection order from the oldest kept (0)."""
    ages = buffer.size - 1 - torch.arange(first, stop)  # age 0 is the newest
    return buffer.get(ages).obs


def chunks(run: Run, size: int = 100_000):
    """The compared states in collection order, a chunk at a time: a whole 1M-row gather would double the buffer's
    memory."""
    for first in range(run.start, run.buffer.size, size):
        yield states(run.buffer, first, min(first + size, run.buffer.size))


# ----------------------------------------------------------------------------- the random encoder
def make_encoder(obs_dim: int, seed: int) -> torch.nn.Sequential:
    """obs_dim -> 20 tanh -> 10 tanh -> 2, untrained: PyTorch's default nn.Linear init (weights and biases
    uniform in +-1/sqrt(fan_in)), drawn after torch.manual_seed(seed) in a forked RNG so the caller's stream is
    untouched. The output layer is linear, as the paper's arrow list reads."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        encoder = torch.nn.Sequential(
            torch.nn.Linear(obs_dim, 20),
            torch.nn.Tanh(),
            torch.nn.Linear(20, 10),
            torch.nn.Tanh(),
            torch.nn.Linear(10, 2),
        )
    return encoder.requires_grad_(False)


def standardizer(runs: list[Run]) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and std of every state dim over both runs' compared states (one shift and scale for both, so the
    comparison stays fair); a constant dim keeps scale 1."""
    total, squares, count = 0.0, 0.0, 0
    for run in runs:
        for chunk in chunks(run):
            chunk = chunk.double()
            total, squares, count = total + chunk.sum(0), squares + (chunk**2).sum(0), count + len(chunk)
    mean = total / count
    std = (squares / count - mean**2).clamp(min=0).sqrt()
    return mean.float(), torch.where(std > 0, std, torch.ones_like(std)).float()


def encode(run: Run, encoder: torch.nn.Sequential, shift: torch.Tensor, scale: torch.Tensor) -> np.ndarray:
    with torch.no_grad():
        return torch.cat([encoder((chunk - shift) / scale) for chunk in chunks(run)]).double().numpy()


# ----------------------------------------------------------------------------- discretised distributions
def grid(encodings: list[np.ndarray], bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Cell edges spanning every point of every encoding; a flat axis gets a unit width."""
    points = np.concatenate(encodings)
    low, high = points.min(0), points.max(0)
    flat = high - low <= 0
    low, high = np.where(flat, low - 0.5, low), np.where(flat, high + 0.5, high)
    return np.linspace(low[0], high[0], bins + 1), np.linspace(low[1], high[1], bins + 1)


def cells(points: np.ndarray, edges: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The flat cell index of each point (x-major); points on the top edge belong to the last cell."""
    bins = len(edges[0]) - 1
    ix = np.clip(np.searchsorted(edges[0], points[:, 0], side="right") - 1, 0, bins - 1)
    iy = np.clip(np.searchsorted(edges[1], points[:, 1], side="right") - 1, 0, bins - 1)
    return ix * bins + iy


def smoothed(counts: np.ndarray, epsilon: float) -> np.ndarray:
    """counts -> probabilities with epsilon added to every cell, renormalised."""
    p = counts / counts.sum()
    return (p + epsilon) / (1 + epsilon * counts.size)


def cross_entropy(p: np.ndarray, q: np.ndarray) -> float:
    """H(p, q) = -sum p log q in nats; q must be positive wherever p is (smoothed() sees to it)."""
    p, q = np.ravel(p), np.ravel(q)
    where = p > 0
    return float(-(p[where] * np.log(q[where])).sum())


def entropy(p: np.ndarray) -> float:
    return cross_entropy(p, p)


def count_of(fraction: float, compared: int) -> int:
    """How many transitions a fraction of the compared ones is (at least one)."""
    return max(1, math.ceil(fraction * compared))


def amounts(compared: int, points: int) -> list[int]:
    """`points` evenly spaced amounts of experience, the last one all `compared` transitions."""
    return sorted({count_of(k / points, compared) for k in range(1, points + 1)})


def curve(cells_a: np.ndarray, cells_b: np.ndarray, n_cells: int, ns: list[int], epsilon: float) -> list[dict]:
    """H(p, q), H(q, p), H(p), H(q) of the first n transitions of each run, for each n."""
    rows = []
    for n in ns:
        p = smoothed(np.bincount(cells_a[:n], minlength=n_cells), epsilon)
        q = smoothed(np.bincount(cells_b[:n], minlength=n_cells), epsilon)
        rows.append(
            {
                "transitions": n,
                "fraction": n / ns[-1],
                "cross_entropy_ab": cross_entropy(p, q),
                "cross_entropy_ba": cross_entropy(q, p),
                "entropy_a": entropy(p),
                "entropy_b": entropy(q),
            }
        )
    return rows


# ----------------------------------------------------------------------------- outputs
def out_paths(args: Args) -> dict[str, str]:
    names = [os.path.basename(os.path.normpath(run)) for run in args.runs]
    out = args.out or os.path.dirname(os.path.abspath(args.runs[0]))
    stem = os.path.join(out, f"{NAME}_{'_vs_'.join(names)}")
    return {ext: f"{stem}.{ext}" for ext in ("png", "csv", "md")}


def plot(
    path: str, title: str, runs: list[Run], encodings: list[np.ndarray], edges, rows: list[dict], fractions, common: int
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    columns = len(fractions)
    figure = plt.figure(figsize=(3.2 * columns + 4.5, 6.4), layout="constrained")
    panels = figure.add_gridspec(2, columns + 1, width_ratios=[1] * columns + [1.5])
    counts = [
        [np.histogram2d(*points[: count_of(f, common)].T, bins=edges)[0] for f in fractions] for points in encodings
    ]
    cell_area = np.diff(edges[0])[0] * np.diff(edges[1])[0]
    densities = [[c / c.sum() / cell_area for c in run_counts] for run_counts in counts]
    positive = np.concatenate([d[d > 0] for run_d in densities for d in run_d])
    norm = LogNorm(vmin=positive.min(), vmax=positive.max())  # one scale for every panel: they compare
    histograms = []
    for r, (run, run_densities) in enumerate(zip(runs, densities)):
        for c, (fraction, density) in enumerate(zip(fractions, run_densities)):
            axis = figure.add_subplot(panels[r, c])
            image = axis.pcolormesh(edges[0], edges[1], np.ma.masked_equal(density, 0).T, norm=norm, cmap="viridis")
            axis.set_title(f"{run.label}: first {count_of(fraction, common)}", fontsize=9)
            axis.tick_params(labelsize=7)
            histograms.append(axis)
    figure.colorbar(image, ax=histograms, location="right", shrink=0.8, label="density of encoded states (log)")
    figure.suptitle(title, fontsize=11)
    axis = figure.add_subplot(panels[:, columns])
    ns = [row["transitions"] for row in rows]
    a, b = runs[0].label, runs[1].label
    axis.plot(ns, [row["cross_entropy_ab"] for row in rows], "o-", color="tab:blue", label=f"H({a}, {b})")
    axis.plot(ns, [row["cross_entropy_ba"] for row in rows], "o--", color="tab:orange", label=f"H({b}, {a})")
    axis.plot(ns, [row["entropy_a"] for row in rows], ":", color="tab:blue", label=f"H({a})")
    axis.plot(ns, [row["entropy_b"] for row in rows], ":", color="tab:orange", label=f"H({b})")
    axis.set_xlabel("transitions after the random phase, each run")
    axis.set_ylabel("nats")
    axis.set_title("cross-entropy of the discretised distributions", fontsize=10)
    axis.legend(fontsize=8)
    figure.savefig(path, dpi=120)
    plt.close(figure)


def with_grid(rows: list[dict], edges, bins: int) -> list[dict]:
    """Each row with the grid it was counted on (benchmarks/buffer_claims.py's one-grid check reads these)."""
    grid = {
        "grid_bins": bins,
        "grid_x_low": float(edges[0][0]),
        "grid_x_high": float(edges[0][-1]),
        "grid_y_low": float(edges[1][0]),
        "grid_y_high": float(edges[1][-1]),
    }
    return [{**row, **grid} for row in rows]


def write_csv(path: str, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows([{k: f"{v:.6g}" if isinstance(v, float) else v for k, v in row.items()} for row in rows])


def describe(run: Run) -> str:
    b, args = run.buffer, run.config["args"]
    lost = f", {run.overwritten} older ones overwritten" if run.overwritten else ""
    where = run.dir if run.buffer_name == BUFFER else f"{run.dir}, buffer {run.buffer_name}"
    return (
        f"{run.label} ({where}, seed {args.get('seed')}): {b.size} transitions stored ({args['buffer_mode']} "
        f"buffer of {args['buffer_size']}{lost}), {run.compared} compared from stored transition {run.start}"
    )


def markdown(args: Args, runs: list[Run], rows: list[dict]) -> str:
    a, b = runs[0].label, runs[1].label
    lines = [
        f"# Replay-buffer states, {runs[0].config['args']['env']}: {a} vs {b}",
        "",
        *(f"- {describe(run)}" for run in runs),
        f"- encoder {runs[0].config['obs_dim']} -> 20 tanh -> 10 tanh -> 2, seed {args.seed}"
        f"{', states standardised' if args.standardize else ''}; grid {args.bins} x {args.bins}; "
        f"epsilon {args.epsilon:g}; nats",
        "",
        f"| transitions | fraction | H({a}, {b}) | H({b}, {a}) | H({a}) | H({b}) |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['transitions']} | {r['fraction']:.2f} | {r['cross_entropy_ab']:.3f} | {r['cross_entropy_ba']:.3f} "
        f"| {r['entropy_a']:.3f} | {r['entropy_b']:.3f} |"
        for r in rows
    ]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- main
def check(args: Args) -> None:
    if len(args.runs) not in (1, 2):
        fail(f"{len(args.runs)} runs given: give two (SPP, then vanilla) or one --shadow run")
    if args.bins < 1:
        fail(f"--bins {args.bins}: must be at least 1")
    if not 0 < args.epsilon < 1:
        fail(f"--epsilon {args.epsilon}: must lie in (0, 1)")
    if not args.fractions or not all(0 < f <= 1 for f in args.fractions):
        fail(f"--fractions {' '.join(map(str, args.fractions))}: each must lie in (0, 1]")
    if args.curve_points < 1:
        fail(f"--curve-points {args.curve_points}: must be at least 1")


def sources(runs: tuple[str, ...], configs: list[dict]) -> list[tuple[str, str, Optional[str]]]:
    """(run directory, buffer name, label) of the two buffers to compare."""
    shadow = [run for run, config in zip(runs, configs) if config["args"].get("shadow")]
    if len(runs) == 1:
        if not shadow:
            fail(
                f"one run given ({runs[0]}), not a --shadow run: give an SPP run and a vanilla run, or one --shadow run"
            )
        return [(runs[0], name, label) for name, label in SHADOW_BUFFERS]
    if shadow:
        fail(f"{shadow[0]} is a --shadow run, which holds both buffers: give it alone")
    if configs[0]["args"]["env"] != configs[1]["args"]["env"]:
        fail(
            f"the runs are of different envs ({configs[0]['args']['env']} in {runs[0]}, "
            f"{configs[1]['args']['env']} in {runs[1]})"
        )
    return [(run, BUFFER, None) for run in runs]


def check_pair(runs: list[Run]) -> None:
    dims = [run.config["obs_dim"] for run in runs]
    if dims[0] != dims[1]:
        fail(f"the runs' states differ in size ({dims[0]} and {dims[1]} dims)")


def grid_sources(args: Args, runs: list[Run]) -> list[Run]:
    """The --grid-runs other than the two compared, read as the compared ones are (plain runs of the same env and
    state size); [] without --grid-runs."""
    compared = {os.path.abspath(run.dir) for run in runs}
    extra = []
    for run_dir in dict.fromkeys(args.grid_runs):
        if os.path.abspath(run_dir) in compared:
            continue
        config = read_config(run_dir)
        if config["args"].get("shadow"):
            fail(f"--grid-runs {run_dir}: a --shadow run; name plain runs")
        if config["args"]["env"] != runs[0].config["args"]["env"] or config["obs_dim"] != runs[0].config["obs_dim"]:
            fail(f"--grid-runs {run_dir}: another env or state size than the compared runs'")
        extra.append(load_run(run_dir, args.include_random_phase))
    return extra


def main(argv: Optional[list[str]] = None) -> dict[str, str]:
    args = parse_cli(Args, sys.argv[1:] if argv is None else argv, __doc__)
    check(args)
    configs = [read_config(run) for run in args.runs]  # every config before the slower buffer reads
    runs = [load_run(run, args.include_random_phase, name, label) for run, name, label in sources(args.runs, configs)]
    check_pair(runs)
    extra = grid_sources(args, runs)
    paths = out_paths(args)
    if not os.path.isdir(os.path.dirname(paths["png"])):
        fail(f"--out {os.path.dirname(paths['png'])}: no such directory")
    obs_dim = runs[0].config["obs_dim"]
    shift, scale = standardizer(runs + extra) if args.standardize else (torch.zeros(obs_dim), torch.ones(obs_dim))
    encoder = make_encoder(obs_dim, args.seed)
    common = min(run.compared for run in runs + extra)  # equal experience: the longer runs are cut to the shortest's
    encodings = [encode(run, encoder, shift, scale)[:common] for run in runs]
    others = [encode(run, encoder, shift, scale)[:common] for run in extra]
    edges = grid(encodings + others, args.bins)
    cell_a, cell_b = (cells(points, edges) for points in encodings)
    rows = curve(cell_a, cell_b, args.bins**2, amounts(common, args.curve_points), args.epsilon)
    title = (
        f"{runs[0].config['args']['env']}: replay-buffer states s_t after the random phase, random encoder "
        f"(seed {args.seed}){', standardised' if args.standardize else ''}"
    )
    plot(paths["png"], title, runs, encodings, edges, rows, args.fractions, common)
    write_csv(paths["csv"], with_grid(rows, edges, args.bins))
    text = markdown(args, runs, rows)
    with open(paths["md"], "w") as f:
        f.write(text)
    print(text, end="")
    print(f"wrote {paths['png']}, {paths['csv']} and {paths['md']}")
    return paths


if __name__ == "__main__":
    main()
