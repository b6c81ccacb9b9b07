"""Draw the paper's figures and a results table from benchmark.py's runs.

    python plot.py runs/fig3                     # runs/fig3/fig3.png, fig3.pdf and fig3.md
    python plot.py runs/fig3 runs/fig4 runs/fig5 --out results

Each runs root gives one figure: evaluation return against env steps, the mean over seeds with a shaded band
of one standard deviation, as in Figures 3-5. Runs are grouped by env and algorithm from their config.json
(exp_name, vanilla, env, seed). Layout `pairs` (Fig. 3) draws one panel per env and base algorithm, SPP in
blue and vanilla in orange; layout `envs` (Fig. 4) one panel per env holding every algorithm, SPP-TD3 blue,
TD3 orange, SPP-SAC red, SAC green. An env whose runs report a success rate (AntPush-v0, Fig. 5a) gets a
success-rate panel too. The table gives, per env and algorithm, the final evaluation's mean +- std over seeds
and the interquartile mean with a 95% stratified-bootstrap confidence interval (Agarwal et al. 2021, rliable).
Below it, per algorithm over the envs it ran on, rliable's aggregates of the min-max normalised final returns
(IQM, mean, median, optimality gap, each with a 95% stratified-bootstrap CI), and {name}_profiles.png, their
performance profiles (the fraction of runs above each normalised score tau).
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import os
import re
import sys
import textwrap
from dataclasses import dataclass, field
from typing import Literal, Optional

import numpy as np
import tyro

import analysis
from analysis import fail

# The paper names the colours: Fig. 3 "SPP RL algorithms in blue, corresponding vanilla RL in orange"; Fig. 4
# "SPP-TD3 algorithm blue, vanilla TD3 orange, SPP-SAC red, vanilla SAC green". DDPG is in no Fig. 4 panel:
# its two colours here are our choice, and neither is Fig. 4's D3G purple.
PAIR_COLOURS = {True: "tab:blue", False: "tab:orange"}  # SPP, vanilla
ALGO_COLOURS = {
    "SPP-TD3": "tab:blue",
    "TD3": "tab:orange",
    "SPP-SAC": "tab:red",
    "SAC": "tab:green",
    "SPP-DDPG": "tab:pink",
    "DDPG": "tab:brown",
    "TD3 shadow": "black",
    "D3G": "tab:purple",  # Fig. 4's D3G
}
D3G_PAIR_COLOUR = "tab:green"  # Fig. 3b, 3e: D3G in green in the TD3 panels
OTHER_COLOURS = ["tab:gray", "tab:olive", "tab:cyan", "tab:purple"]
LABELS = {
    "spp_ddpg": "SPP-DDPG",
    "ddpg": "DDPG",
    "spp_td3": "SPP-TD3",
    "td3": "TD3",
    "spp_sac": "SPP-SAC",
    "sac": "SAC",
    "d3g": "D3G",
    "hiro": "HIRO",
}
BASE_OF = {"d3g": "td3", "hiro": "td3"}  # Fig. 3 draws D3G in the TD3 panels, Fig. 5a HIRO beside SPP-TD3
BASE_ORDER = ["ddpg", "td3", "sac"]


@dataclass
class Args:
    """Figures (PNG and PDF) and a markdown table of final returns from one or more benchmark.py runs roots."""

    roots: tyro.conf.Positional[tuple[str, ...]]
    """runs roots (benchmark.py's --out), each holding one directory per run"""
    out: Optional[str] = None
    """where the PNG, PDF and table go; default: each runs root itself"""
    name: Optional[str] = None
    """file name of the figure and table; default: the paper suite that benchmark.py ran there, else the root's name"""
    layout: Literal["auto", "pairs", "envs"] = "auto"
    """pairs: a panel per env and algorithm, SPP vs vanilla (Fig. 3); envs: a panel per env with every algorithm (Fig.
    4); auto: envs for fig4, fig6 and fig7, else pairs"""
    bootstrap_reps: int = 50_000
    """bootstrap resamples of each row's IQM confidence interval (rliable's default: 50000)"""
    aggregate_reps: int = 2000
    """bootstrap resamples of rliable's aggregates and performance profiles (rliable runs each resample in Python:
    50000 took 30-50 s per algorithm here; 2000 is rliable's default for profiles)"""
    seed: int = 0
    """seed of the bootstrap's resampling"""
    at: tuple[int, ...] = ()
    """env steps (frames under --protocol authors) at which the table gives each curve's mean ± std too, e.g. 100000
    200000 300000"""
    allow_mismatch: bool = False
    """read a run whose files differ from its FINISHED marker's digests (edited since it finished), marked
    unverified in the table, rather than refuse it"""


def parse_cli(argv: list[str]) -> Args:
    """tyro's parse, a usage error as one `error:` line (analysis/ holds the one copy of that)."""
    return analysis.parse_cli(Args, argv, __doc__)


# ----------------------------------------------------------------------------- reading runs
# The one reading of a run directory: plot.py, benchmarks/claims.py, benchmarks/cost.py and benchmark.py's skip rule
# all come here, so each checks a run's FINISHED marker and refuses a malformed file the same way.
class RunFileError(ValueError):
    """A run's file that cannot be read as written: one line naming the file (and the line, where there is one)."""


class DigestMismatch(RunFileError):
    """A file whose sha256 is not the one its run's FINISHED marker records: edited since the run finished."""


FINISHED = "FINISHED"  # benchmark.py's marker: {"sha256": {file name: digest of what the finished run wrote}, ...}
EVAL_COLUMNS = ("env_step", "return_mean")  # what every reader needs; success_rate and the rest are optional


def read_json(path: str) -> dict:
    """A JSON object from `path`, or RunFileError naming the file and the line where it stops being JSON."""
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except UnicodeDecodeError as error:
        raise RunFileError(f"{path}: not UTF-8 text (byte {error.start})") from None
    try:
        value = json.loads(text)
    except ValueError as error:
        line = getattr(error, "lineno", 1)
        raise RunFileError(f"{path}: line {line}: not JSON ({getattr(error, 'msg', error)}); truncated?") from None
    if not isinstance(value, dict):
        raise RunFileError(f"{path}: line 1: a JSON {type(value).__name__}, not an object")
    return value


def read_config(path: str) -> dict:
    """A run's config.json, its args' fields that the readers use checked."""
    config = read_json(path)
    args = config.get("args")
    if not isinstance(args, dict):
        raise RunFileError(f'{path}: has no "args" object')
    for name, kind in (("env", str), ("seed", int)):
        if not isinstance(args.get(name), kind) or isinstance(args.get(name), bool):
            raise RunFileError(f"{path}: args.{name} is {args.get(name)!r}, not a {kind.__name__}")
    return config


def verify_marker(run_dir: str) -> Optional[bool]:
    """True where the run has a FINISHED marker and every file it holds a digest of has that digest (a file other
    than eval*.csv may be absent: results/ keeps no model.pt); None: no marker, the run is unverified.
    A mismatch raises DigestMismatch, a malformed marker RunFileError."""
    path = os.path.join(run_dir, FINISHED)
    if not os.path.isfile(path):
        return None
    digests = read_json(path).get("sha256")
    if not isinstance(digests, dict) or not digests:
        raise RunFileError(f'{path}: has no "sha256" object of file digests')
    for name, digest in digests.items():
        if os.path.basename(name) != name or name in ("", ".", ".."):
            raise RunFileError(f"{path}: names {name!r}, not a file of the run's directory")
        if not (isinstance(digest, str) and len(digest) == 64 and all(c in "0123456789abcdef" for c in digest)):
            raise RunFileError(f"{path}: the digest of {name} is {digest!r}, not a sha256")
        file = os.path.join(run_dir, name)
        if not os.path.exists(file):
            if not name.startswith("eval"):  # what a reader reads must be there; results/ keeps no model.pt
                continue
            raise DigestMismatch(f"{file}: missing, but {FINISHED} holds its digest")
        with open(file, "rb") as f:
            if hashlib.sha256(f.read()).hexdigest() != digest:
                raise DigestMismatch(f"{file}: its sha256 is not the one {FINISHED} records (edited since the run?)")
    return True


def read_eval(path: str) -> list[tuple[int, float, float]]:
    """(env_step, return_mean, success_rate or nan) per row of an eval*.csv, columns read by name. RunFileError,
    naming the file and the line, for a missing or duplicated column, a row of another length or without its line
    end (a truncated file), a value that is not a number, NaN or infinite, or steps that do not increase."""
    with open(path, newline="", encoding="utf-8", errors="replace") as f:
        text = f.read()
    reader = csv.reader(io.StringIO(text))
    try:
        lines = list(reader)
    except csv.Error as error:
        raise RunFileError(f"{path}: line {reader.line_num}: {error}") from None
    if not lines:
        raise RunFileError(f"{path}: line 1: empty, no header")
    if not text.endswith("\n"):  # every row is written whole with its line end: one without was cut short
        raise RunFileError(f"{path}: line {len(lines)}: no line end; truncated?")
    header = lines[0]
    repeated = sorted({name for name in header if header.count(name) > 1})
    if repeated:
        raise RunFileError(f"{path}: line 1: column {repeated[0]!r} is named twice")
    missing = [name for name in EVAL_COLUMNS if name not in header]
    if missing:
        raise RunFileError(f"{path}: line 1: no column {missing[0]!r} (the header: {','.join(header)})")
    column = {name: header.index(name) for name in header}
    rows = []
    for number, line in enumerate(lines[1:], start=2):
        if len(line) != len(header):
            raise RunFileError(f"{path}: line {number}: {len(line)} fields, the header has {len(header)}; truncated?")
        try:
            step = int(line[column["env_step"]])
            value = float(line[column["return_mean"]])
            text = line[column["success_rate"]] if "success_rate" in column else ""
            success = float(text) if text else np.nan  # empty: the env reports no success
        except ValueError as error:
            raise RunFileError(f"{path}: line {number}: not a number ({error})") from None
        if not np.isfinite(value) or (text and not np.isfinite(success)):
            raise RunFileError(f"{path}: line {number}: return_mean {value}, success_rate {text!r}: not finite")
        if rows and step <= rows[-1][0]:
            raise RunFileError(f"{path}: line {number}: env_step {step} does not follow {rows[-1][0]}")
        rows.append((step, value, success))
    return rows


@dataclass
class RunData:
    env: str
    label: str  # SPP-TD3, TD3, ... (exp_name when it is not a script's default)
    base: str  # td3: the algorithm without SPP
    spp: bool
    seed: int
    steps: np.ndarray
    returns: np.ndarray
    success: np.ndarray  # nan where the env reports no success
    finished: bool
    commit: Optional[str]
    eval_episodes: Optional[int]
    path: str
    eval_every: Optional[int] = None
    verified: Optional[bool] = None  # True: its FINISHED marker's digests hold; None: no marker; False: they do not
    total_timesteps: Optional[int] = None  # the run's planned length (config.json's, an extension's included)


# A --shadow run (Fig. 6) holds three agents: SPP-TD3 in eval.csv, TD3 and the shadow in these ("the darkest
# colour" for the shadow, Fig. 6's caption).
SHADOW_FILES = {
    "eval.csv": ("SPP-TD3", "td3", True),
    "eval_td3.csv": ("TD3", "td3", False),
    "eval_shadow.csv": ("TD3 shadow", "td3", False),
}


def read_run(path: str, file: str = "eval.csv", allow_mismatch: bool = False) -> Optional[RunData]:
    """A run directory's config.json and eval.csv (columns by name, unknown ones ignored), its FINISHED marker
    verified; None: no evaluation yet. RunFileError for a malformed file or, unless allow_mismatch, a file that
    differs from the marker's digest (then the run is read, marked unverified)."""
    config = read_config(os.path.join(path, "config.json"))
    args = config["args"]
    try:
        verified = verify_marker(path)
    except DigestMismatch as error:
        if not allow_mismatch:
            raise RunFileError(f"{error}; refused (--allow-mismatch reads it, marked unverified)") from None
        print(f"note: {error}; read anyway, marked unverified (--allow-mismatch)", file=sys.stderr)
        verified = False
    try:
        rows = read_eval(os.path.join(path, file))
    except FileNotFoundError:
        rows = []
    if not rows:
        return None
    steps, returns, success = (np.array(column) for column in zip(*rows))
    exp_name = args.get("exp_name") or ""
    label, base, spp = LABELS.get(exp_name, exp_name), exp_name.removeprefix("spp_"), not args.get("vanilla", False)
    base = BASE_OF.get(base, base)
    if args.get("shadow"):
        label, base, spp = SHADOW_FILES[file]
    return RunData(
        env=args["env"],
        label=label,
        base=base,
        spp=spp,
        seed=int(args["seed"]),
        steps=steps,
        returns=returns,
        success=success,
        finished=any(os.path.exists(os.path.join(path, name)) for name in ("model.pt", FINISHED)),
        commit=(config.get("versions") or {}).get("git_commit"),
        eval_episodes=args.get("eval_episodes"),
        path=path,
        eval_every=args.get("eval_every"),
        verified=verified,
        total_timesteps=args.get("total_timesteps"),
    )


def read_root(root: str, allow_mismatch: bool = False) -> list[RunData]:
    """Every run under root (a directory with config.json), in directory order; checkpoints are not descended into.
    RunFileError for the first file that cannot be read (read_run)."""
    runs = []
    for directory, subdirs, files in os.walk(root):
        subdirs.sort()
        if "config.json" in files:
            subdirs.clear()
            shadow = read_config(os.path.join(directory, "config.json"))["args"].get("shadow", False)
            for file in SHADOW_FILES if shadow else ["eval.csv"]:
                run = read_run(directory, file, allow_mismatch)
                if run is None:
                    print(f"note: {directory} has no evaluation in {file} yet; left out", file=sys.stderr)
                else:
                    runs.append(run)
    unverified = [run.path for run in runs if run.verified is None]
    if unverified:
        shown = ", ".join(dict.fromkeys(unverified))
        print(f"note: unverified (no {FINISHED} marker to check them against): {shown}", file=sys.stderr)
    return runs


# ----------------------------------------------------------------------------- statistics
def iqm(scores) -> float:
    """Interquartile mean (rliable): the mean of the middle 50% of all scores, 25% cut off at each end.

    The cut is floor(n / 4) scores at each end, as scipy.stats.trim_mean(scores, 0.25) that rliable calls.
    """
    x = np.sort(np.asarray(scores, dtype=float).ravel())
    cut = int(0.25 * x.size)
    return float(x[cut : x.size - cut].mean())


def iqm_ci(scores, reps: int = 50_000, size: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile confidence interval of the IQM from a stratified bootstrap (rliable's StratifiedBootstrap).

    scores is runs x tasks (a vector: one task). Each resample draws, within every task separately, as many runs
    as it has, with replacement, so every task keeps its weight; the IQM is taken over the whole resample.
    """
    scores = np.asarray(scores, dtype=float)
    scores = scores[:, None] if scores.ndim == 1 else scores
    runs, tasks = scores.shape
    rng = np.random.default_rng(seed)
    stats = np.empty(reps)
    cut = int(0.25 * runs * tasks)
    for start in range(0, reps, 10_000):  # in chunks: 50000 resamples of a large matrix need not sit in memory
        n = min(10_000, reps - start)
        index = rng.integers(0, runs, size=(n, runs, tasks))
        resample = np.sort(np.take_along_axis(scores[None], index, axis=1).reshape(n, -1), axis=1)
        stats[start : start + n] = resample[:, cut : runs * tasks - cut].mean(axis=1)
    low, high = np.percentile(stats, [50 * (1 - size), 50 * (1 + size)])
    return float(low), float(high)


def normalised_finals(curves: list[Curve]) -> dict[str, tuple[list[str], np.ndarray]]:
    """Per algorithm: the envs it ran on and its seeds' final returns there, runs x envs, each env's returns mapped
    onto [0, 1] by the lowest and highest final return of any run on that env (a score of 1: the best run seen).
    An algorithm's envs keep as many seeds as its fewest-seeded env has (the lowest seeds)."""
    by_env: dict[str, list[Curve]] = {}
    for curve in curves:
        by_env.setdefault(curve.env, []).append(curve)
    bounds = {}
    for env, members in by_env.items():
        finals = np.concatenate([c.values[:, -1] for c in members])
        bounds[env] = (finals.min(), finals.max())
    scores: dict[str, tuple[list[str], list[np.ndarray]]] = {}
    for curve in curves:
        low, high = bounds[curve.env]
        normalised = (curve.values[:, -1] - low) / (high - low) if high > low else np.ones(curve.seeds)
        envs, columns = scores.setdefault(curve.label, ([], []))
        envs.append(curve.env)
        columns.append(normalised)
    out = {}
    for label, (envs, columns) in scores.items():
        n = min(len(c) for c in columns)
        out[label] = (envs, np.stack([c[:n] for c in columns], axis=1))
    return out


def rliable_aggregates(scores: dict[str, np.ndarray], reps: int, seed: int) -> tuple[dict, dict]:
    """rliable's IQM, mean, median and optimality gap (threshold 1) with 95% stratified-bootstrap CIs:
    ({label: point estimates}, {label: 2 x 4 interval})."""
    import warnings

    from rliable import library as rly
    from rliable import metrics

    def aggregates(x: np.ndarray) -> np.ndarray:
        return np.array(
            [
                metrics.aggregate_iqm(x),
                metrics.aggregate_mean(x),
                metrics.aggregate_median(x),
                metrics.aggregate_optimality_gap(x),
            ]
        )

    with warnings.catch_warnings(), global_numpy_seed(seed):
        warnings.simplefilter("ignore", FutureWarning)  # arch's notice that RandomState gives way to Generator
        return rly.get_interval_estimates(scores, aggregates, reps=reps, random_state=np.random.RandomState(seed))


@contextlib.contextmanager
def global_numpy_seed(seed: int):
    """rliable 1.2's StratifiedBootstrap draws its resamples from numpy's global RNG whatever random_state it is
    given (update_indices calls np.random.choice), so its results are seeded there, and the state put back."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def draw_profiles(scores: dict[str, np.ndarray], reps: int, seed: int, title: str):
    """rliable's performance profiles of the normalised final returns, with their 95% CIs."""
    import warnings

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import library as rly
    from rliable import plot_utils

    taus = np.linspace(0.0, 1.0, 101)
    with warnings.catch_warnings(), global_numpy_seed(seed):
        warnings.simplefilter("ignore", FutureWarning)
        profiles, cis = rly.create_performance_profile(scores, taus, reps=reps)
    fig, ax = plt.subplots(figsize=(6, 4))
    colours = {label: ALGO_COLOURS.get(label, "tab:gray") for label in scores}
    plot_utils.plot_performance_profiles(
        profiles, taus, performance_profile_cis=cis, colors=colours, ax=ax, xlabel="normalised final return (tau)"
    )
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title(f"{title}: performance profiles")
    fig.tight_layout()
    return fig


@dataclass
class Curve:
    """One algorithm on one env: the evaluations every seed reached, mean and std over seeds."""

    env: str
    label: str
    base: str
    spp: bool
    runs: list[RunData]
    steps: np.ndarray = field(init=False)
    values: np.ndarray = field(init=False)  # seeds x steps
    success: Optional[np.ndarray] = field(init=False)  # seeds x steps, or None

    interpolated: bool = field(init=False)

    def __post_init__(self):
        # a run still going has fewer evaluations: the curve stops where the slowest seed is, so every point
        # averages the same seeds
        common = sorted(set.intersection(*(set(r.steps.tolist()) for r in self.runs)))
        every = {r.eval_every for r in self.runs}
        self.interpolated = (
            len(self.runs) > 1
            and len(common) < min(len(r.steps) for r in self.runs) // 2
            and len(every) == 1
            and None not in every
        )
        if self.interpolated:
            # the authors' schedule evaluates at epoch ends, which are episode ends: each seed at its own frames.
            # Each seed's curve is read at the multiples of --eval-every that it spans, linearly between its own
            # evaluations (no extrapolation)
            step = every.pop()
            first = max(r.steps[0] for r in self.runs)
            self.steps = np.arange(-(-first // step) * step, min(r.steps[-1] for r in self.runs) + 1, step)
            self.values = np.array([np.interp(self.steps, r.steps, r.returns) for r in self.runs])
            success = np.array([np.interp(self.steps, r.steps, r.success) for r in self.runs])
        else:
            self.steps = np.array(common, dtype=int)
            pick = [np.searchsorted(r.steps, self.steps) for r in self.runs]
            self.values = np.array([r.returns[i] for r, i in zip(self.runs, pick)])
            success = np.array([r.success[i] for r, i in zip(self.runs, pick)])
        self.success = success if self.steps.size and np.isfinite(success).all() else None

    @property
    def seeds(self) -> int:
        return len(self.runs)


def curves_of(runs: list[RunData]) -> list[Curve]:
    groups: dict[tuple, list[RunData]] = {}
    for run in runs:
        groups.setdefault((run.env, run.label, run.base, run.spp), []).append(run)
    curves = []
    for (env, label, base, spp), members in groups.items():
        seeds = [r.seed for r in members]
        if len(set(seeds)) < len(seeds):
            print(
                f"note: {env} {label} has {len(seeds)} runs for {len(set(seeds))} seeds; each run counts once",
                file=sys.stderr,
            )
        curve = Curve(env, label, base, spp, sorted(members, key=lambda r: r.seed))
        if curve.steps.size == 0:
            print(f"note: the runs of {env} {label} share no evaluation step; left out", file=sys.stderr)
            continue
        curves.append(curve)
    return curves


# ----------------------------------------------------------------------------- figure
def order_key(curve: Curve, env_order: list[str]):
    base = BASE_ORDER.index(curve.base) if curve.base in BASE_ORDER else len(BASE_ORDER)
    env = env_order.index(curve.env) if curve.env in env_order else len(env_order)
    return env, base, curve.base, not curve.spp, curve.label


def panels_of(curves: list[Curve], layout: str, env_order: list[str]) -> list[list[tuple[str, str, list[Curve]]]]:
    """Rows of panels (title, quantity, curves): one row per env; quantity is 'return' or 'success'."""
    curves = sorted(curves, key=lambda c: order_key(c, env_order))
    rows = []
    for env in dict.fromkeys(c.env for c in curves):
        mine = [c for c in curves if c.env == env]
        if layout == "pairs":
            groups = [[c for c in mine if c.base == base] for base in dict.fromkeys(c.base for c in mine)]
            titles = [f"{env}: " + " vs ".join(c.label for c in group) for group in groups]
        else:
            groups, titles = [mine], [env]
        row = [(title, "return", group) for title, group in zip(titles, groups)]
        row += [
            (
                f"{env}: success rate" + (f" ({', '.join(c.label for c in group)})" if len(groups) > 1 else ""),
                "success",
                [c for c in group if c.success is not None],
            )
            for group in groups
            if any(c.success is not None for c in group)
        ]
        rows.append(row)
    return rows


def colour(curve: Curve, layout: str, others: dict[str, str]) -> str:
    if layout == "pairs":
        if curve.label == "HIRO":  # Fig. 5a names no colours: the baseline's orange beside SPP-TD3's blue, our choice
            return PAIR_COLOURS[False]
        return D3G_PAIR_COLOUR if curve.label == "D3G" else PAIR_COLOURS[curve.spp]
    if curve.label in ALGO_COLOURS:
        return ALGO_COLOURS[curve.label]
    return others.setdefault(curve.label, OTHER_COLOURS[len(others) % len(OTHER_COLOURS)])


FIG4_PANELS = ("DoggoGoal", "DoggoButton", "CarPush", "DoggoColumns")  # Fig. 4's and Fig. 6's, left to right


def paper_letter(suite: Optional[str], env: str, base: str, quantity: str) -> Optional[str]:
    """The letter of the paper's panel that a panel draws, or None where the paper's figure has no such panel:
    Fig. 3 a-c Ant's DDPG, TD3, SAC and d-f Humanoid's (any of our Ant and Humanoid ids); Figs. 4 and 6 by task;
    Fig. 5a AntPush's success rate; Fig. 7a Ant, 7b DoggoGoal."""
    family = re.sub(r"(Zero)?Contacts$", "", re.sub(r"-v\d+$", "", env.split(":")[-1]))
    if suite == "fig3" and family in ("Ant", "Humanoid") and base in ("ddpg", "td3", "sac"):
        return "abcdef"[3 * (family == "Humanoid") + ("ddpg", "td3", "sac").index(base)]
    if suite in ("fig4", "fig6") and family in FIG4_PANELS:
        return "abcd"[FIG4_PANELS.index(family)]
    if suite == "fig5" and family == "AntPush" and quantity == "success":
        return "a"
    if suite == "fig7" and family in ("Ant", "DoggoGoal"):
        return "ab"[family == "DoggoGoal"]
    return None


def draw(
    curves: list[Curve],
    layout: str,
    title: str,
    env_order: list[str],
    xlabel: str = "env steps",
    suite: Optional[str] = None,
):
    """The figure: a grid of panels (pairs: a row per env; envs: up to 4 panels a row). With a paper suite, each
    panel is lettered as the paper's figure letters it (none where the figure has no such panel); without one, a, b,
    c, ... in order."""
    import matplotlib

    matplotlib.use("Agg")  # headless: files only
    import matplotlib.pyplot as plt
    from matplotlib.ticker import EngFormatter

    rows = panels_of(curves, layout, env_order)
    if layout == "envs":
        flat = [panel for row in rows for panel in row]
        rows = [flat[i : i + 4] for i in range(0, len(flat), 4)]
    ncols = max(len(row) for row in rows)
    fig, axes = plt.subplots(len(rows), ncols, figsize=(4.2 * ncols, 3.3 * len(rows)), squeeze=False)
    others: dict[str, str] = {}
    letter = iter("abcdefghijklmnopqrstuvwxyz")
    for r, row in enumerate(rows):
        for c in range(ncols):
            ax = axes[r][c]
            if c >= len(row):
                ax.set_visible(False)
                continue
            panel_title, quantity, group = row[c]
            for curve in group:
                values = curve.values if quantity == "return" else curve.success
                mean, std = values.mean(axis=0), values.std(axis=0)
                col = colour(curve, layout, others)
                ax.plot(curve.steps, mean, color=col, lw=1.5, label=f"{curve.label} ({curve.seeds} seeds)")
                ax.fill_between(curve.steps, mean - std, mean + std, color=col, alpha=0.2, lw=0)
            paper = paper_letter(suite, group[0].env, group[0].base, quantity) if suite and group else None
            shown = next(letter) if suite in (None, "custom") else paper
            ax.set_title(f"({shown}) {panel_title}" if shown else panel_title, fontsize=10)
            ax.set_xlabel(xlabel)
            ax.set_ylabel("eval return" if quantity == "return" else "eval success rate")
            ax.xaxis.set_major_formatter(EngFormatter(sep=""))
            if quantity == "success":
                ax.set_ylim(-0.05, 1.05)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8, loc="best")
    # about 8 characters an inch at this size: a one-panel figure's title wraps rather than being cut at its edges
    heading = textwrap.fill(f"{title}: evaluation return, mean over seeds ± 1 std", int(8 * fig.get_figwidth()))
    fig.suptitle(heading, fontsize=11)
    fig.tight_layout()
    return fig


# ----------------------------------------------------------------------------- table
def seeds_at(curve: Curve, step: int) -> Optional[np.ndarray]:
    """Each seed's return at the curve's first point at or after `step`, within two evaluation intervals (the
    authors' epochs run past --eval-every frames to the end of an episode), or None where it has none there.
    The figures' tables (table(), --at) read this way; the claims read each seed at exactly the frames named
    (benchmarks/claims.py's read_seeds, results/README.md "The rules of part 3")."""
    later = np.nonzero(curve.steps >= step)[0]
    every = curve.runs[0].eval_every or 0
    if not len(later) or curve.steps[later[0]] - step > 2 * every:
        return None
    return curve.values[:, later[0]]


def value_at(curve: Curve, step: int) -> str:
    """mean ± std over seeds at `step` (seeds_at), or - where the curve has no point there yet."""
    values = seeds_at(curve, step)
    return "-" if values is None else f"{values.mean():.1f} ± {values.std():.1f}"


def table(
    curves: list[Curve], name: str, root: str, env_order: list[str], reps: int, seed: int, at: tuple[int, ...] = ()
) -> str:
    """Markdown: a row per env and algorithm, then what the numbers are."""
    curves = sorted(curves, key=lambda c: order_key(c, env_order))
    with_success = any(c.success is not None for c in curves)
    header = [
        "env",
        "algorithm",
        "seeds",
        *(f"at {a // 1000}k" if a % 1000 == 0 else f"at {a}" for a in at),
        "env steps",
        "final return, mean ± std",
        "IQM [95% CI]",
    ]
    if with_success:
        header.append("final success rate, mean ± std")
    lines = [f"# {name}: final evaluation return", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for curve in curves:
        final = curve.values[:, -1]
        low, high = iqm_ci(final, reps=reps, seed=seed)
        unfinished = sum(not r.finished for r in curve.runs)
        unverified = sum(r.finished and r.verified is not True for r in curve.runs)  # an unfinished one is too
        marks = [f"{n} {what}" for n, what in ((unfinished, "unfinished"), (unverified, "unverified")) if n]
        cells = [
            curve.env,
            curve.label,
            f"{curve.seeds}" + (f" ({', '.join(marks)})" if marks else ""),
            *(value_at(curve, a) for a in at),
            f"{curve.steps[-1]}",
            f"{final.mean():.1f} ± {final.std():.1f}",
            f"{iqm(final):.1f} [{low:.1f}, {high:.1f}]",
        ]
        if with_success:
            s = curve.success
            cells.append("" if s is None else f"{s[:, -1].mean():.2f} ± {s[:, -1].std():.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    commits = sorted({r.commit[:7] for c in curves for r in c.runs if r.commit})
    episodes = sorted({r.eval_episodes for c in curves for r in c.runs if r.eval_episodes})
    lines += [
        "",
        f"- Runs: `{root}`" + (f", git commit {', '.join(commits)}" if commits else "") + ".",
        "- Final: the last evaluation that every seed of the row reached, at the env steps given; a row's "
        "unfinished runs (neither model.pt nor FINISHED yet) are counted there.",
        "- mean ± std over seeds (population std) of the evaluation returns, each the mean of "
        f"{' or '.join(str(e) for e in episodes) or 'its'} episodes of the deterministic policy.",
        "- IQM (rliable, Agarwal et al. 2021): the mean of the middle 50% of the seeds' final returns, "
        "floor(n/4) cut at each end; 95% CI: percentile interval of "
        f"{reps} stratified-bootstrap resamples of the seeds.",
    ]
    if any(r.finished and r.verified is not True for c in curves for r in c.runs):
        lines.append(
            f"- unverified: a finished run with no {FINISHED} marker (not run by benchmark.py) whose digests its "
            "files could be checked against, or one whose files differ from them, read with --allow-mismatch."
        )
    if at:
        lines.append(
            "- at N: mean ± std over seeds at the first evaluation at or after N (within two evaluation "
            "intervals; - where a row has none there yet)."
        )
    if any(c.interpolated for c in curves):
        lines.append(
            "- Rows whose seeds evaluate at different steps (the authors' schedule: epochs end at episode "
            "ends) read each seed's curve at the multiples of --eval-every, linearly between its own "
            "evaluations."
        )
    if any(c.seeds < 4 for c in curves):
        lines.append("- With fewer than 4 seeds nothing is cut: the IQM is the mean.")
    return "\n".join(lines) + "\n"


def aggregate_table(curves: list[Curve], reps: int, seed: int) -> str:
    """Markdown: rliable's aggregates per algorithm over the envs it ran on."""
    finals = normalised_finals(curves)
    points, intervals = rliable_aggregates({label: x for label, (_, x) in finals.items()}, reps, seed)
    header = ["algorithm", "envs", "seeds", "IQM", "mean", "median", "optimality gap"]
    lines = ["", "## Aggregates over envs (rliable)", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for label, (envs, x) in finals.items():
        cells = [label, ", ".join(envs), str(x.shape[0])]
        cells += [f"{p:.3f} [{lo:.3f}, {hi:.3f}]" for p, lo, hi in zip(points[label], *intervals[label])]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "- Scores: each env's final returns mapped onto [0, 1] by the lowest and the highest final return of any run "
        "on that env (every algorithm of this table): 1 is the best run seen, not an expert score.",
        "- IQM and mean over all of an algorithm's runs and envs, median of its per-env means, optimality gap: "
        "the mean shortfall below 1 (rliable's definitions). "
        f"95% CIs: percentile intervals of {reps} stratified-bootstrap resamples (seeds resampled within each env), "
        "rliable's get_interval_estimates.",
        "- An algorithm's envs keep as many seeds as its fewest-seeded env has.",
    ]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- main
def plot_root(root: str, args: Args) -> list[str]:
    """Figure (PNG, PDF) and table (markdown) of one runs root; returns the paths written."""
    if not os.path.isdir(root):
        fail(f"{root} is not a directory")
    grid = {}
    if os.path.exists(os.path.join(root, "benchmark.json")):
        with open(os.path.join(root, "benchmark.json")) as f:
            grid = json.load(f)
    suite = grid.get("suite")
    name = args.name or (suite if suite and suite != "custom" else os.path.basename(os.path.abspath(root)))
    layout = args.layout if args.layout != "auto" else ("envs" if suite in ("fig4", "fig6", "fig7") else "pairs")
    try:
        curves = curves_of(read_root(root, args.allow_mismatch))
    except RunFileError as error:
        fail(str(error))
    if not curves:
        fail(f"no run with an evaluation under {root} (a run is a directory with config.json and eval.csv)")
    out = args.out or root
    os.makedirs(out, exist_ok=True)
    env_order = grid.get("envs", [])
    xlabel = "frames (SPP: after the CM pre-training)" if grid.get("protocol") == "authors" else "env steps"
    if grid.get("protocol") == "authors" and any(c.label == "HIRO" for c in curves):  # Fig. 5a
        # two lines: one would run into the next panel's label
        xlabel = "frames after the random phase\n(SPP's CM pre-training, HIRO's random steps)"
    fig = draw(curves, layout, name, env_order, xlabel, suite)
    paths = [os.path.join(out, f"{name}.{ext}") for ext in ("png", "pdf", "md")]
    fig.savefig(paths[0], dpi=150)
    fig.savefig(paths[1])
    text = table(curves, name, root, env_order, args.bootstrap_reps, args.seed, args.at)
    text += aggregate_table(curves, args.aggregate_reps, args.seed)
    profiles = draw_profiles(
        {label: x for label, (_, x) in normalised_finals(curves).items()}, args.aggregate_reps, args.seed, name
    )
    paths.append(os.path.join(out, f"{name}_profiles.png"))
    profiles.savefig(paths[-1], dpi=150)
    with open(paths[2], "w") as f:
        f.write(text)
    print(text)
    return paths


def main(argv: list[str]) -> int:
    args = parse_cli(argv)
    if not args.roots:
        fail("give at least one runs root, e.g. python plot.py runs/fig3")
    if args.bootstrap_reps <= 0 or args.aggregate_reps <= 0:
        fail(
            f"--bootstrap-reps and --aggregate-reps must be positive, got {args.bootstrap_reps}, {args.aggregate_reps}"
        )
    if any(a <= 0 for a in args.at):
        fail(f"--at takes positive env steps, got {' '.join(map(str, args.at))}")
    for root in args.roots:
        for path in plot_root(root, args):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
