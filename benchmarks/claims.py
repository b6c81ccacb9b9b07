"""The paper's claims, tested on a grid's runs: SPP against its vanilla algorithm at given frame counts.

    python benchmarks/claims.py results/fig3-authors-300k results/fig4-authors-300k --at 100000 200000 300000
    python benchmarks/claims.py --family     # the map's family of tests: p, Holm's correction, and the pools
    python benchmarks/claims.py --readme     # README.md's findings table, from the same

For each env and each algorithm run in both modes (SPP-TD3 and TD3, ...), at each --at frame count: every seed's
evaluation return at exactly that frame count (read_seeds; results/README.md, "The rules of part 3 (issue 44)"), the
difference of the means SPP - vanilla, its 95% Welch t-interval (two independent groups of seeds, unequal
variances), the Welch test's two-sided p, the verdict, and the verdict under Holm's correction over the map's family
of tests (FAMILY; "not in the family" for a row that is none of its tests). The rules, fixed before the 300k grid's
last seeds were in:

- "SPP better" (Fig. 3a: SPP-DDPG vs DDPG; Fig. 4: SPP-TD3 vs TD3): holds when the interval lies above 0; does
  not hold when it lies below 0 (vanilla better); cannot tell when it contains 0.
- "on par" (Fig. 3b: SPP-TD3 vs TD3 on Ant): holds when the interval lies within +-20% of the vanilla mean;
  does not hold when it excludes 0; cannot tell otherwise (too few seeds to tell a small difference from none).

Fixed before any of their runs (issue 31): "SPP better" also against D3G and HIRO where they ran beside SPP-TD3
(Figs. 3b, 3e, 4: "outperforms by far", "did not converge"; Fig. 5a's distance to the goal, the return), and "on
par" for SAC on Ant and Humanoid (Figs. 3c, 3f); SPP better for TD3 on Humanoid (3e). The other new kinds of claim
are encoded here as results/README.md, "The rules for the claims not yet run", states them (each function's
docstring says its rule), each in a table of its own after the first:

- AntPush (Fig. 5a), antpush_rows: the success rate (Welch interval of SPP-TD3 - HIRO; "cannot tell: neither
  succeeds" where every seed reads 0), beside it the count of seeds that ever succeed and Fisher's exact test,
  reported, not judged; the distance to the goal: SPP better on the returns, with the mean distance per step.
- The shadow (Fig. 6), shadow_rows: paired by --shadow run (by seed), at the last frame count reached:
  "outperforms vanilla TD3", "matches SPP-TD3" (+-20%), and on Doggo-Button "does not match SPP-TD3".
- The ablations (Figs. 7a, 7b), ablation_rows: Welch interval of ablation - SPP-TD3 of the same env, protocol and
  seeds: "hurts", "helps", "cannot tell", beside the paper's sentence.
- The buffer study (Fig. 8), buffer_tests: on numbers (the cross-entropies of analysis/buffer_distribution.py);
  benchmarks/buffer_claims.py reads its files (which pair is a seed, which a control, from their names).

Fixed before any run of issue 44 (results/README.md, "The rules of part 3 (issue 44)"): one reading rule for
every row (read_value, read_seeds); each test's p beside its interval (two_sided_p, within_p, rank_p, the pools'
bootstrap p); Holm's correction over the explicit family FAMILY (holm, holm_verdict); Fig. 8's "differ" with a
cannot-tell branch, on one grid (buffer_tests); and the pooled claims POOLS, the IQM difference of scores
normalised by results/authors-agents.md (anchors, pool_scores, pooled_iqm_difference, pool_outcome).

With 3 seeds a group the interval has 2 to 4 degrees of freedom: only large differences can be told apart.
Prints markdown tables.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import sys
import warnings
from dataclasses import dataclass
from typing import Optional, Sequence, Union

import numpy as np
from scipy import stats

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import plot  # noqa: E402  (the runs and curves, read as the figures read them)

PAR_MARGIN = 0.2  # "on par": the difference within 20% of the vanilla mean
ALPHA = 0.05  # every interval is a 95% one; a p at most ALPHA is a verdict, under Holm's correction too


RIVALS = ("D3G", "HIRO")  # baselines of their own beside SPP-TD3 (Figs. 3b, 3e, 4, 5a): "SPP better" than each


def claim_of(env: str, base: str) -> str:
    """The paper's claim for an env and algorithm (its Sec. 5.1): on par for TD3 on Ant and for SAC on Ant and
    Humanoid (Figs. 3b, 3c, 3f), SPP better elsewhere (DDPG on both, TD3 on Humanoid, the safety-gym tasks; on
    AntPush the rival is HIRO)."""
    mujoco = env.startswith(("Ant", "Humanoid")) and not env.startswith("AntPush")
    on_par = mujoco and (base == "sac" or (base == "td3" and env.startswith("Ant")))
    return "on par" if on_par else "SPP better"


# ----------------------------------------------------------------------------- the reading rule (issue 44)
def read_value(run: plot.RunData, frames: int, quantity: str = "return") -> Optional[float]:
    """results/README.md, "The rules of part 3 (issue 44)", the reading rule: a run's value at exactly `frames`,
    linearly interpolated between the two evaluations around it (its own value where an evaluation falls there),
    or its last evaluation where the run ended before `frames` (finished, and `frames` within its planned length:
    under the authors' schedule an evaluation can fall a few frames short of it). None: before the run's first
    evaluation, past the last evaluation of a run not finished (not reached yet), or past its planned length.
    quantity: "return" or "success" (None where the env reports no success)."""
    values = run.returns if quantity == "return" else run.success
    if not len(run.steps) or frames < run.steps[0]:
        return None
    if frames <= run.steps[-1]:
        value = float(np.interp(frames, run.steps, values))
    elif run.finished and run.total_timesteps is not None and frames <= run.total_timesteps:
        value = float(values[-1])
    else:
        return None
    return value if np.isfinite(value) else None


def read_seeds(
    curve: Union[plot.Curve, Sequence[plot.RunData]], frames: int, quantity: str = "return"
) -> Optional[np.ndarray]:
    """Each run's value at `frames` (read_value), in the curve's order of seeds; None where any has none."""
    runs = curve.runs if isinstance(curve, plot.Curve) else list(curve)
    values = [read_value(run, frames, quantity) for run in runs]
    return None if not values or any(v is None for v in values) else np.array(values)


# ----------------------------------------------------------------------------- intervals and their p
def welch_parts(a: np.ndarray, b: np.ndarray) -> tuple[float, float, Optional[float]]:
    """mean(a) - mean(b), its standard error and the Welch-Satterthwaite degrees of freedom (None where se is 0)."""
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    diff = float(a.mean() - b.mean())
    se = float(np.sqrt(va + vb))
    if se == 0:
        return diff, 0.0, None
    return diff, se, float((va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1)))


def paired_parts(a: np.ndarray, b: np.ndarray) -> tuple[float, float, Optional[float]]:
    """mean(a - b), a and b paired by index (by seed), its standard error and n - 1 degrees of freedom."""
    d = a - b
    se = float(d.std(ddof=1) / np.sqrt(len(d)))
    return float(d.mean()), se, (float(len(d) - 1) if se > 0 else None)


def t_interval(diff: float, se: float, dof: Optional[float], level: float = 0.95) -> tuple[float, float, float]:
    if se == 0:
        return diff, diff, diff
    half = stats.t.ppf(0.5 + level / 2, dof) * se
    return diff, diff - half, diff + half


def welch(a: np.ndarray, b: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """mean(a) - mean(b) and its Welch t-interval."""
    return t_interval(*welch_parts(a, b), level)


def paired(a: np.ndarray, b: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """mean(a - b), a and b paired by index (by seed), and its paired t-interval (n - 1 degrees of freedom)."""
    return t_interval(*paired_parts(a, b), level)


def two_sided_p(diff: float, se: float, dof: Optional[float]) -> float:
    """The t-test's two-sided p of a difference (Welch's or the paired one, by the parts given): p < 0.05 exactly
    where the 95% interval excludes 0. With no spread (se 0): 1 for a difference of 0, else 0."""
    if se == 0:
        return 1.0 if diff == 0 else 0.0
    return float(2 * stats.t.sf(abs(diff) / se, dof))


def welch_p(a: np.ndarray, b: np.ndarray) -> float:
    return two_sided_p(*welch_parts(a, b))


def paired_p(a: np.ndarray, b: np.ndarray) -> float:
    return two_sided_p(*paired_parts(a, b))


def within_p(diff: float, se: float, dof: Optional[float], margin: float) -> float:
    """ "On par"'s own test (two one-sided tests against -margin and +margin): twice the larger of the two one-sided
    p's, at most 1, so that p < 0.05 exactly where the 95% interval lies within +-margin, as the rule reads it."""
    if se == 0:
        return 0.0 if abs(diff) <= margin else 1.0
    below = stats.t.sf((diff + margin) / se, dof)  # against a difference of -margin or less
    above = stats.t.cdf((diff - margin) / se, dof)  # against +margin or more
    return float(min(1.0, 2 * max(below, above)))


def verdict(claim: str, low: float, high: float, vanilla_mean: float) -> str:
    if claim == "SPP better":
        return "holds" if low > 0 else "does not hold" if high < 0 else "cannot tell"
    margin = PAR_MARGIN * abs(vanilla_mean)
    if -margin <= low and high <= margin:
        return "holds"
    return "does not hold" if low > 0 or high < 0 else "cannot tell"


@dataclass
class Outcome:
    """One comparison: the difference, its 95% interval, the p of the difference, the verdict, and for "on par"
    the p of its within-the-margin test."""

    diff: float
    low: float
    high: float
    p: Optional[float]
    verdict: str
    p_within: Optional[float] = None


def judge(claim: str, a: np.ndarray, b: np.ndarray, by_seed: bool = False) -> Outcome:
    """a against b by the rule of `claim` ("SPP better" or "on par", the margin from b's mean), on the Welch
    interval, or on the paired one where by_seed (the shadow's runs)."""
    parts = paired_parts(a, b) if by_seed else welch_parts(a, b)
    diff, low, high = t_interval(*parts)
    p = two_sided_p(*parts)
    if claim == "on par":
        margin = PAR_MARGIN * abs(float(b.mean()))
        return Outcome(diff, low, high, p, verdict("on par", low, high, b.mean()), within_p(*parts, margin))
    return Outcome(diff, low, high, p, verdict("SPP better", low, high, 0.0))


def p_text(outcome: Outcome) -> str:
    if outcome.p is None:
        return "-"
    if outcome.p_within is None:
        return f"{outcome.p:.2g}"
    return f"{outcome.p:.2g} (within ±20%: {outcome.p_within:.2g})"


# ----------------------------------------------------------------------------- Holm's correction (issue 44)
def holm(pvalues: Sequence[Optional[float]]) -> list[float]:
    """Holm's step-down adjusted p's of a family, in the order given: sorted ascending, the k-th smallest (k from
    1) times m - k + 1, made non-decreasing along the order and capped at 1. A test with no p yet (None: its runs
    are not in) counts as p = 1, so the family keeps its full size m."""
    p = np.array([1.0 if v is None else float(v) for v in pvalues])
    m = len(p)
    adjusted = np.empty(m)
    running = 0.0
    for rank, i in enumerate(np.argsort(p, kind="stable")):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adjusted[i] = running
    return adjusted.tolist()


def holm_verdict(
    verdict_: str, adjusted: Optional[float], adjusted_within: Optional[float] = None, alpha: float = ALPHA
) -> str:
    """The verdict under Holm's correction: "holds" or "does not hold" stays where the test that decides it has an
    adjusted p at most alpha (for "on par", "holds" is decided by its within-the-margin test, "does not hold" by
    the difference's), else "cannot tell"; any other verdict ("cannot tell", "cannot tell: neither succeeds", ...)
    stays as it is."""
    if verdict_ == "holds" and adjusted_within is not None:
        return "holds" if adjusted_within <= alpha else "cannot tell"
    if verdict_ in ("holds", "does not hold"):
        return verdict_ if adjusted is not None and adjusted <= alpha else "cannot tell"
    return verdict_


SHADOW = "TD3 shadow"  # plot.SHADOW_FILES' label for a --shadow run's eval_shadow.csv


def success_at(curve: plot.Curve, step: int) -> Optional[np.ndarray]:
    """Each seed's success rate at `step`, read as its return is (read_seeds), or None where the env reports none
    or a seed has no value there."""
    if curve.success is None:
        return None
    return read_seeds(curve, step, "success")


def succeeded(curve: plot.Curve, step: int) -> int:
    """How many seeds reach a success rate above 0 at any of their own evaluations up to `step`, or at `step`
    itself as read_value reads it."""
    count = 0
    for run in curve.runs:
        at = read_value(run, step, "success")
        count += bool((run.success[run.steps <= step] > 0).any() or (at is not None and at > 0))
    return count


def success_verdict(a: np.ndarray, b: np.ndarray, low: float, high: float) -> str:
    """results/README.md, "The rules for the claims not yet run", AntPush (Fig. 5a), success: SPP-TD3 superior to
    HIRO holds when the Welch interval of SPP-TD3 - HIRO on the seeds' success rates lies above 0, does not hold
    below 0, cannot tell otherwise; where every seed of both reads 0: "cannot tell: neither succeeds"."""
    if not a.any() and not b.any():
        return "cannot tell: neither succeeds"
    return verdict("SPP better", low, high, b.mean())


def fisher_one_sided(k_a: int, n_a: int, k_b: int, n_b: int) -> float:
    """Fisher's exact test, one-sided (a succeeds more often than b), on the counts of seeds that succeed."""
    return float(stats.fisher_exact([[k_a, n_a - k_a], [k_b, n_b - k_b]], alternative="greater")[1])


def episode_length(env: str) -> Optional[int]:
    """The env's TimeLimit (envs/__init__.py; AntPush never terminates, so every episode runs it out)."""
    try:
        import gymnasium

        import envs  # noqa: F401  (registers the ids)

        return gymnasium.spec(env).max_episode_steps
    except Exception:  # an id this checkout does not register
        return None


def where(runs: Sequence[plot.RunData]) -> Optional[str]:
    """The directory holding all the runs, relative to the repository (None where they are in several)."""
    roots = {os.path.relpath(os.path.dirname(os.path.abspath(run.path)), ROOT) for run in runs}
    return roots.pop() if len(roots) == 1 else None


def antpush_rows(curves: list[plot.Curve], at: list[int], book: Optional["Book"] = None) -> list[str]:
    """Fig. 5a, results/README.md "The rules for the claims not yet run": SPP-TD3 against HIRO on AntPush.
    Success: each seed's success rate at the frame count (success_verdict); beside it, not judged, the paper's
    count (how many seeds of each have a success rate above 0 at any evaluation up to the frame count) with
    Fisher's exact test, one-sided. Distance to the goal: the return is minus the distance summed over the
    episode, so the SPP-better rule on the returns; the row also gives each side's mean distance per step
    (-return / episode length)."""
    book = book or Book()
    lines = []
    for env in dict.fromkeys(c.env for c in curves if c.env.startswith("AntPush")):
        sides = {c.label: c for c in curves if c.env == env and c.label in ("SPP-TD3", "HIRO")}
        if set(sides) != {"SPP-TD3", "HIRO"}:
            continue
        spp, hiro = sides["SPP-TD3"], sides["HIRO"]
        length = episode_length(env)
        seeds = tuple(sorted({r.seed for r in spp.runs} | {r.seed for r in hiro.runs}))
        root = where(spp.runs + hiro.runs)
        for step in at:
            a, b = read_seeds(spp, step), read_seeds(hiro, step)
            if a is None or b is None or len(a) < 2 or len(b) < 2:
                lines.append(f"| {env} | SPP-TD3 vs HIRO | success, distance | {step:,} | | | | not reached | | | | |")
                continue
            sa, sb = success_at(spp, step), success_at(hiro, step)
            if sa is None or sb is None:
                lines.append(f"| {env} | SPP-TD3 vs HIRO | success | {step:,} | | | | no success_rate | | | | |")
            else:
                parts = welch_parts(sa, sb)
                diff, low, high = t_interval(*parts)
                result = success_verdict(sa, sb, low, high)
                outcome = Outcome(diff, low, high, two_sided_p(*parts), result)
                ka, kb = succeeded(spp, step), succeeded(hiro, step)
                p = fisher_one_sided(ka, len(sa), kb, len(sb))
                holm_cell = book.cell(env, "SPP-TD3 vs HIRO", "success", step, seeds, root)
                lines.append(
                    f"| {env} | SPP-TD3 vs HIRO | success: SPP-TD3 superior | {step:,} | {len(sa)}, {len(sb)} | "
                    f"{sa.mean():.2f} ± {sa.std():.2f} | {sb.mean():.2f} ± {sb.std():.2f} | "
                    f"{diff:.2f} [{low:.2f}, {high:.2f}] | {p_text(outcome)} | {result} | {holm_cell} | "
                    f"seeds with success > 0 by then: {ka} of {len(sa)}, {kb} of {len(sb)} (paper: 7 of 10, 1 of 10); "
                    f"Fisher one-sided p = {p:.3g}, not judged |"
                )
            outcome = judge("SPP better", a, b)
            per_step = (
                f"mean distance per step: {-a.mean() / length:.2f}, {-b.mean() / length:.2f} ({length} steps)"
                if length
                else "mean distance per step: - (episode length unknown)"
            )
            holm_cell = book.cell(env, "SPP-TD3 vs HIRO", "distance", step, seeds, root)
            lines.append(
                f"| {env} | SPP-TD3 vs HIRO | distance to the goal: SPP better | {step:,} | {len(a)}, {len(b)} | "
                f"{a.mean():.1f} ± {a.std():.1f} | {b.mean():.1f} ± {b.std():.1f} | "
                f"{outcome.diff:.1f} [{outcome.low:.1f}, {outcome.high:.1f}] | {p_text(outcome)} | "
                f"{outcome.verdict} | {holm_cell} | {per_step} |"
            )
    if lines:
        head = (
            "| env | comparison | claim | frames read (exactly) | seeds | SPP-TD3 | HIRO | "
            f"SPP-TD3 - HIRO [95% Welch CI] | p | verdict | Holm ({len(FAMILY)} tests) | beside it |"
        )
        lines = ["", "AntPush (Fig. 5a):", "", head, "|---|---|---|---|---|---|---|---|---|---|---|---|", *lines]
    return lines


def shadow_verdicts(env: str, vs_td3: tuple[float, float], vs_spp: tuple[float, float], spp_mean: float) -> dict:
    """results/README.md "The rules for the claims not yet run", the shadow (Fig. 6), on paired intervals:
    "outperforms vanilla TD3" holds when shadow - TD3 lies above 0, does not hold below 0, cannot tell otherwise;
    "matches SPP-TD3" holds when shadow - SPP-TD3 lies within +-20% of SPP-TD3's mean, does not hold when it
    excludes 0, cannot tell otherwise. On Doggo-Button (the paper's "excluding Doggo-Button") the claim is that the
    shadow does not match, judged by the same rule: it holds where "matches" does not, and the reverse."""
    verdicts = {"outperforms vanilla TD3": verdict("SPP better", *vs_td3, 0.0)}
    match = verdict("on par", *vs_spp, spp_mean)
    if env.startswith("DoggoButton"):
        verdicts["does not match SPP-TD3"] = {"holds": "does not hold", "does not hold": "holds"}.get(match, match)
    else:
        verdicts["matches SPP-TD3"] = match
    return verdicts


def shadow_triples(runs: list[plot.RunData], env: str) -> list[dict[str, plot.RunData]]:
    """The --shadow runs of env, each {label: run} of its three agents, by seed; runs missing one are left out."""
    by_path: dict[str, dict[str, plot.RunData]] = {}
    for run in runs:
        if run.env == env and run.label in ("SPP-TD3", "TD3", SHADOW) and shadow_run(run):
            by_path.setdefault(run.path, {})[run.label] = run
    return sorted((m for m in by_path.values() if len(m) == 3), key=lambda m: m[SHADOW].seed)


def shadow_rows(runs: list[plot.RunData], book: Optional["Book"] = None) -> list[str]:
    """Fig. 6: each --shadow run holds SPP-TD3, TD3 and the shadow (plot.SHADOW_FILES), so they are paired by run
    directory (by seed), at the largest frame count every run reached (the paper's "eventually"), read exactly
    there (read_seeds); shadow_verdicts."""
    book = book or Book()
    lines = []
    for env in dict.fromkeys(r.env for r in runs if r.label == SHADOW):
        whole = shadow_triples(runs, env)
        if len(whole) < 2:
            lines.append(f"| {env} | | | {len(whole)} | | | | fewer than 2 shadow runs | | | |")
            continue
        step = int(min(m[label].steps[-1] for m in whole for label in m))
        shadow, td3, spp = ([m[label] for m in whole] for label in (SHADOW, "TD3", "SPP-TD3"))
        shadow, td3, spp = (read_seeds(side, step) for side in (shadow, td3, spp))
        vs_td3, vs_spp = judge("SPP better", shadow, td3, by_seed=True), judge("on par", shadow, spp, by_seed=True)
        frames = f"{step:,} (the last; paper schedule, Table 4's 400k random steps included)"
        seeds = tuple(m[SHADOW].seed for m in whole)
        root = where([m[SHADOW] for m in whole])
        results = shadow_verdicts(env, (vs_td3.low, vs_td3.high), (vs_spp.low, vs_spp.high), spp.mean())
        for claim, result in results.items():
            other = "TD3" if claim == "outperforms vanilla TD3" else "SPP-TD3"
            other_values, outcome = (td3, vs_td3) if other == "TD3" else (spp, vs_spp)
            holm_cell = book.cell(env, f"shadow vs {other}", claim, step, seeds, root)
            lines.append(
                f"| {env} | shadow vs {other} | {claim} | {frames} | {len(shadow)} | "
                f"{shadow.mean():.1f} ± {shadow.std():.1f} | {other_values.mean():.1f} ± {other_values.std():.1f} | "
                f"{outcome.diff:.1f} [{outcome.low:.1f}, {outcome.high:.1f}] | {p_text(outcome)} | {result} | "
                f"{holm_cell} |"
            )
    if lines:
        head = (
            "| env | comparison | claim | frames read (exactly) | seeds | shadow | other | "
            f"shadow - other [95% paired CI] | p (paired t-test) | verdict | Holm ({len(FAMILY)} tests) |"
        )
        lines = [
            "",
            "The shadow (Fig. 6), paired by seed:",
            "",
            head,
            "|---|---|---|---|---|---|---|---|---|---|---|",
            *lines,
        ]
    return lines


# The paper's sentence for each ablation (results/README.md's claim map, rows 7a and 7b) and the verdict it reads
# as; None: a sentence with no direction the rule can check. "each of SPP-TD3's parts matters" is row 7a's summary.
ABLATIONS_SAID = {
    ("Ant", "less_init_samples"): ('"no considerable effect"', "cannot tell"),
    ("Ant", "lambda_1"): ('"tends to work well in Ant"', None),
    ("Ant", "state_critic"): ('"did not converge in several cases"', "hurts"),
    ("Ant", "no_consistency"): ("each of SPP-TD3's parts matters", "hurts"),
    ("Ant", "no_normalization"): ("each of SPP-TD3's parts matters", "hurts"),
    ("DoggoGoal", "lambda_1"): ('"results in lack of convergence"', "hurts"),
    ("DoggoGoal", "lambda_0.1"): ('"even better performance than the base SPP-TD3"', "helps"),
}
ABLATION_PREFIX = "spp_td3_"  # benchmark.py's exp_name for a fig7 variant, which plot.py keeps as the label


def ablation_verdict(low: float, high: float) -> str:
    """results/README.md "The rules for the claims not yet run", the ablations (Figs. 7a, 7b): the Welch interval
    of ablation - SPP-TD3 (same protocol and seeds): "hurts" below 0, "helps" above 0, "cannot tell" otherwise."""
    return "hurts" if high < 0 else "helps" if low > 0 else "cannot tell"


def protocol_of(run: plot.RunData) -> Optional[str]:
    return plot.read_config(os.path.join(run.path, "config.json"))["args"].get("protocol")


def shadow_run(run: plot.RunData) -> bool:
    return bool(plot.read_config(os.path.join(run.path, "config.json"))["args"].get("shadow"))


def ablation_rows(runs: list[plot.RunData], at: list[int]) -> list[str]:
    """Figs. 7a, 7b: each ablation against SPP-TD3 runs of the same env, protocol and seeds (no --shadow run's),
    ablation_verdict at each frame count, beside the paper's sentence (ABLATIONS_SAID)."""
    groups: dict[tuple, list[plot.RunData]] = {}
    for run in runs:
        if run.label.startswith(ABLATION_PREFIX):
            groups.setdefault((run.env, run.label, protocol_of(run)), []).append(run)
    lines = []
    for (env, label, protocol), members in groups.items():
        variant = label.removeprefix(ABLATION_PREFIX)
        family = "DoggoGoal" if env.startswith("DoggoGoal") else "Ant" if env.startswith("Ant") else env
        said, reading = ABLATIONS_SAID.get((family, variant), ("-", None))
        seeds = {r.seed for r in members}
        base = [
            r
            for r in runs
            if r.env == env
            and r.label == "SPP-TD3"
            and r.seed in seeds
            and not shadow_run(r)
            and protocol_of(r) == protocol
        ]
        shared = seeds & {r.seed for r in base}
        if len(shared) < 2:
            lines.append(
                f"| {env} | {variant} vs SPP-TD3 | {protocol} | | {len(shared)} | | | no SPP-TD3 of those seeds | | | |"
            )
            continue
        ablation = sorted((r for r in members if r.seed in shared), key=lambda r: r.seed)
        spp = sorted(base, key=lambda r: r.seed)
        if reading is None:
            paper = f"{said} (no direction to check)"
        elif reading == "cannot tell":
            paper = f"{said}: the rule can confirm it only as cannot tell"
        else:
            paper = f"{said}: {reading}"
        for step in at:
            a, b = read_seeds(ablation, step), read_seeds(spp, step)
            if a is None or b is None:
                lines.append(
                    f"| {env} | {variant} vs SPP-TD3 | {protocol} | {step:,} | | | | not reached | | | {paper} |"
                )
                continue
            parts = welch_parts(a, b)
            diff, low, high = t_interval(*parts)
            lines.append(
                f"| {env} | {variant} vs SPP-TD3 | {protocol} | {step:,} | {len(a)}, {len(b)} | "
                f"{a.mean():.1f} ± {a.std():.1f} | {b.mean():.1f} ± {b.std():.1f} | "
                f"{diff:.1f} [{low:.1f}, {high:.1f}] | {two_sided_p(*parts):.2g} | {ablation_verdict(low, high)} | "
                f"{paper} |"
            )
    if lines:
        head = (
            "| env | comparison | protocol | frames read (exactly) | seeds | ablation | SPP-TD3 | "
            "ablation - SPP-TD3 [95% Welch CI] | p | verdict | the paper |"
        )
        lines = ["", "The ablations (Figs. 7a, 7b):", "", head, "|---|---|---|---|---|---|---|---|---|---|---|", *lines]
    return lines


# ----------------------------------------------------------------------------- the buffer study (Fig. 8)
def rank_p(pairs: Sequence[float], controls: Sequence[float]) -> float:
    """The exact two-sided p of the Mann-Whitney U test of the pairs' values against the controls': where every
    pair lies above every control (or every one below), 2 / C(n_pairs + n_controls, n_pairs), the least p the
    numbers allow. It takes the values as exchangeable, which the controls' shared seeds make them only roughly."""
    result = stats.mannwhitneyu(np.asarray(pairs, float), np.asarray(controls, float), method="exact")
    return float(result.pvalue)


def buffer_tests(
    amounts: np.ndarray,
    cross_entropy: np.ndarray,
    sac_control: list[float],
    spp_control: list[float],
    one_grid: bool = False,
) -> dict[str, tuple[str, Optional[float]]]:
    """Fig. 8, results/README.md "The rules for the claims not yet run" and "The rules of part 3 (issue 44)", on
    numbers (the cross-entropies analysis/buffer_distribution.py computes; benchmarks/buffer_claims.py reads them
    from its files). amounts: the amounts of experience after the random phase; cross_entropy: seeds x amounts,
    H(SPP-SAC, SAC) of each seed; the controls: the cross-entropies between two SAC seeds' buffers and between two
    SPP-SAC seeds', at the last amount (each value given counts; both directions of a pair of seeds are given);
    one_grid: every pair and control of the task was counted on one histogram grid.
    "Clearly increasing as the buffer is filled": the t-interval over the seeds (n - 1 degrees of freedom) of each
    seed's least-squares slope of cross-entropy against the amount lies above 0: holds; below 0: does not hold;
    else cannot tell (fewer than 2 seeds: cannot tell); p: the one-sample t-test's two-sided p of the slopes.
    "Differ considerably", at the last amount: holds where every seed's H(SPP-SAC, SAC) lies above every control
    value; does not hold where every seed's lies at or below every control value (SPP-SAC's buffer is no further
    from SAC's than a seed's buffer from another seed's of one algorithm); cannot tell where they interleave, with
    fewer than 2 seeds, without a control of each algorithm, or where the pairs and controls were not counted on
    one grid (one_grid False: "cannot tell: not on one grid"); p: rank_p of the seeds' values against the controls'.
    Returns {"increasing": (verdict, p), "differ": (verdict, p)}, p None where there is none."""
    amounts = np.asarray(amounts, float)
    cross_entropy = np.asarray(cross_entropy, float)
    slopes = np.array([np.polyfit(amounts, row, 1)[0] for row in cross_entropy])
    if len(slopes) < 2:
        increasing: tuple[str, Optional[float]] = ("cannot tell", None)
    else:
        parts = paired_parts(slopes, np.zeros_like(slopes))
        _, low, high = t_interval(*parts)
        increasing = (verdict("SPP better", low, high, 0.0), two_sided_p(*parts))
    last = cross_entropy[:, -1]
    controls = [*sac_control, *spp_control]
    if not one_grid:
        differ: tuple[str, Optional[float]] = ("cannot tell: not on one grid", None)
    elif len(last) < 2 or not sac_control or not spp_control:
        differ = ("cannot tell", None)
    else:
        p = rank_p(last, controls)
        if last.min() > max(controls):
            differ = ("holds", p)
        elif last.max() <= min(controls):
            differ = ("does not hold", p)
        else:
            differ = ("cannot tell", p)
    return {"increasing": increasing, "differ": differ}


def buffer_verdicts(
    amounts: np.ndarray,
    cross_entropy: np.ndarray,
    sac_control: list[float],
    spp_control: list[float],
    one_grid: bool = False,
) -> tuple[str, str]:
    """buffer_tests' two verdicts: ("clearly increasing", "differ considerably")."""
    tests = buffer_tests(amounts, cross_entropy, sac_control, spp_control, one_grid)
    return tests["increasing"][0], tests["differ"][0]


# ----------------------------------------------------------------------------- the pooled claims (issue 44)
AUTHORS_AGENTS = os.path.join(ROOT, "results", "authors-agents.md")


class PoolRefused(ValueError):
    """A pool that cannot be computed on the runs given, in one line: why."""


def md_rows(text: str, first: str) -> list[dict[str, str]]:
    """The rows of the markdown table whose header's first cell is `first`, as {header cell: cell}."""
    lines = text.splitlines()
    cells = [[c.strip() for c in line.strip().strip("|").split("|")] for line in lines]
    for i, row in enumerate(cells):
        if lines[i].startswith("|") and row[0] == first:
            body = []
            for line, values in zip(lines[i + 2 :], cells[i + 2 :]):
                if not line.startswith("|"):
                    break
                body.append(dict(zip(row, values)))
            return body
    raise ValueError(f"no table headed {first!r}")


def number(cell: str) -> Optional[float]:
    """3392.8 of "3392.8 ± 694.7"; None for a dash or no number."""
    match = re.match(r"\s*(-?[0-9]+(?:\.[0-9]+)?)", cell.replace("−", "-"))
    return float(match[1]) if match else None


def anchors(path: str = AUTHORS_AGENTS) -> dict[str, tuple[Optional[float], Optional[float]]]:
    """results/README.md, "The rules of part 3 (issue 44)", the normalisation: env id -> (0's return, 1's return),
    both from results/authors-agents.md on that env id: 0 the random policy's (its "random floor" column of the
    version), 1 the best of the authors' released agents run on that id (the highest "ours" of the version among
    the agents whose "env ids" name it). None where the file gives no number, or agents of the id disagree on its
    random floor."""
    with open(path, encoding="utf-8") as f:
        text = f.read()
    floors = {row["agent"]: row for row in md_rows(text, "agent")}
    best: dict[str, list[float]] = {}
    random_: dict[str, set] = {}
    for row in md_rows(text, "agent (file)"):
        agent = row["agent (file)"].split(" (")[0]
        for env in re.findall(r"`([^`]+)`", row["env ids"]):
            version = env[env.rindex("-") :]
            score = number(row.get(f"ours {version}", ""))
            if score is not None:
                best.setdefault(env, []).append(score)
            floor = number(floors.get(agent, {}).get(f"random floor {version}", ""))
            random_.setdefault(env, set()).add(floor)
    out = {}
    for env in dict.fromkeys([*best, *random_]):
        zero = random_.get(env, {None})
        out[env] = (zero.pop() if len(zero) == 1 else None, max(best[env]) if best.get(env) else None)
    return out


@dataclass(frozen=True)
class Pool:
    """A pooled claim: SPP against vanilla over several tasks, each column (env, SPP label, vanilla label) a task,
    on the seeds given, at `frames`, under --protocol authors."""

    name: str
    columns: tuple[tuple[str, str, str], ...]
    seeds: tuple[int, ...]
    frames: int = 100_000
    note: str = ""


SAFETY = ("DoggoGoal-v1", "DoggoButton-v1", "DoggoColumns-v1", "CarPush-v1")
P3_COLUMNS = (
    *((env, "SPP-TD3", "TD3") for env in SAFETY),
    *((env, "SPP-SAC", "SAC") for env in SAFETY),
    ("AntContacts-v1", "SPP-DDPG", "DDPG"),
    ("HumanoidZeroContacts-v1", "SPP-DDPG", "DDPG"),
    ("HumanoidZeroContacts-v1", "SPP-TD3", "TD3"),
    ("AntZeroContacts-v1", "SPP-SAC", "SAC"),
    ("HumanoidZeroContacts-v1", "SPP-SAC", "SAC"),
)
POOLS = (
    Pool(
        "P1 TD3, seeds 4-6",
        tuple((env, "SPP-TD3", "TD3") for env in SAFETY),
        (4, 5, 6),
        note="out of sample: every run after the rules",
    ),
    Pool(
        "P1 TD3, seeds 1-6",
        tuple((env, "SPP-TD3", "TD3") for env in SAFETY),
        (1, 2, 3, 4, 5, 6),
        note="partly in sample: DoggoButton's, DoggoColumns' and CarPush's seeds 1-3 were seen before the rules",
    ),
    Pool(
        "P1 SAC",
        tuple((env, "SPP-SAC", "SAC") for env in SAFETY),
        (1, 2, 3),
        note="partly in sample: DoggoGoal's seeds 1-3 were seen before the rules",
    ),
    Pool(
        "P2 DDPG",
        (("AntContacts-v1", "SPP-DDPG", "DDPG"), ("HumanoidZeroContacts-v1", "SPP-DDPG", "DDPG")),
        (1, 2, 3),
        note="partly in sample: Humanoid's runs were seen before the rules",
    ),
    Pool(
        "P3",
        P3_COLUMNS,
        (1, 2, 3),
        note=(
            "every SPP-vs-vanilla pair of the map at 100k under --protocol authors on -v1 (the shadow's "
            "paper-protocol runs are not in it); partly in sample: the five -v1 pairs run before the rules"
        ),
    ),
)


def pool_scores(
    cells: dict[tuple[str, str], dict[int, float]],
    columns: Sequence[tuple[str, str, str]],
    anchor_map: dict[str, tuple[Optional[float], Optional[float]]],
) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """The pool's normalised scores, seeds x columns for SPP and for vanilla, and the seeds (rows, ascending).
    cells: (env, label) -> {seed: value at the frames}. PoolRefused, in one line, for a column that is not a -v1
    id, seeds that are not the same for every column and both algorithms (not rectangular), or an env without
    both anchors (anchors): (value - random) / (best - random)."""
    for env, _, _ in columns:
        if not env.endswith("-v1"):
            raise PoolRefused(f"{env}: pools take -v1 runs only")
    seeds: Optional[tuple[int, ...]] = None
    for env, spp, vanilla in columns:
        for label in (spp, vanilla):
            got = tuple(sorted(cells.get((env, label), {})))
            seeds = got if seeds is None else seeds
            if not got or got != seeds:
                raise PoolRefused(
                    f"not rectangular: {label} on {env} has seeds {list(got)}, the pool's first column {list(seeds)}"
                )
    for env, _, _ in columns:
        zero, one = anchor_map.get(env, (None, None))
        if zero is None or one is None or one == zero:
            raise PoolRefused(f"not computable: results/authors-agents.md gives no random and best agent's {env}")
    matrices = []
    for side in (1, 2):
        columns_ = []
        for column in columns:
            zero, one = anchor_map[column[0]]
            values = np.array([cells[column[0], column[side]][seed] for seed in seeds])
            columns_.append((values - zero) / (one - zero))
        matrices.append(np.stack(columns_, axis=1))
    return matrices[0], matrices[1], seeds


def pooled_iqm_difference(
    spp: np.ndarray, vanilla: np.ndarray, reps: int = 50_000, seed: int = 0
) -> tuple[float, float, float, float, float, float]:
    """IQM(SPP), IQM(vanilla) over runs x tasks (rliable's metrics.aggregate_iqm), their difference, its 95%
    percentile interval from rliable's stratified bootstrap of both matrices jointly (one StratifiedBootstrap of
    the two: each resample draws, within every task, the same run positions for both), and the two-sided bootstrap
    p: twice the smaller share of resampled differences at or below 0 and at or above 0, at most 1."""
    from rliable import library as rly
    from rliable import metrics

    spp, vanilla = np.asarray(spp, float), np.asarray(vanilla, float)
    if spp.shape != vanilla.shape or spp.ndim != 2:
        raise PoolRefused(f"not rectangular: SPP's scores are {spp.shape}, vanilla's {vanilla.shape}")

    def difference(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(x) - metrics.aggregate_iqm(y)])

    with warnings.catch_warnings(), plot.global_numpy_seed(seed):
        warnings.simplefilter("ignore", FutureWarning)
        boot = rly.StratifiedBootstrap(spp, vanilla, random_state=np.random.RandomState(seed))
        draws = np.asarray(boot.apply(difference, reps))[:, 0]
    low, high = np.percentile(draws, [100 * ALPHA / 2, 100 * (1 - ALPHA / 2)])
    p = min(1.0, 2 * min(float((draws <= 0).mean()), float((draws >= 0).mean())))
    a, b = float(metrics.aggregate_iqm(spp)), float(metrics.aggregate_iqm(vanilla))
    return a, b, a - b, float(low), float(high), p


def pool_outcome(
    pool: Pool, runs: list[plot.RunData], anchor_map: dict, reps: int = 50_000
) -> tuple[Optional[Outcome], str]:
    """The pool on the runs given (every run under results/ with --protocol authors, not --shadow, planned to
    reach the frames, of the pool's envs, labels and seeds): its Outcome (None where it cannot be computed) and one
    line, the result, or which runs are missing, or why it is refused."""
    missing, cells = [], {}
    for env, spp, vanilla in pool.columns:
        for label in (spp, vanilla):
            lacking = []
            for seed in pool.seeds:
                found = [
                    r
                    for r in runs
                    if r.env == env
                    and r.label == label
                    and r.seed == seed
                    and (r.total_timesteps or 0) >= pool.frames
                    and protocol_of(r) == "authors"
                    and not shadow_run(r)
                ]
                if len(found) > 1:
                    paths = ", ".join(os.path.relpath(r.path, ROOT) for r in found)
                    return None, f"{pool.name}: refused: {len(found)} runs of {env} {label} seed {seed} ({paths})"
                value = read_value(found[0], pool.frames) if found else None
                if value is None:
                    lacking.append(f"{seed}" if not found else f"{seed} (not at {pool.frames:,} yet)")
                else:
                    cells.setdefault((env, label), {})[seed] = value
            if lacking:
                missing.append(f"{env} {label} seeds {', '.join(lacking)}")
    if missing:
        count = sum(len(m.split(" seeds ")[1].split(", ")) for m in missing)
        return None, f"{pool.name}: not computable yet: {count} runs missing: {'; '.join(missing)}"
    try:
        spp_scores, vanilla_scores, seeds = pool_scores(cells, pool.columns, anchor_map)
        a, b, diff, low, high, p = pooled_iqm_difference(spp_scores, vanilla_scores, reps)
    except PoolRefused as error:
        return None, f"{pool.name}: refused: {error}"
    outcome = Outcome(diff, low, high, p, verdict("SPP better", low, high, 0.0))
    return outcome, (
        f"{pool.name}: IQM(SPP) {a:.3f}, IQM(vanilla) {b:.3f}, difference {diff:.3f} [{low:.3f}, {high:.3f}], "
        f"p {p:.2g}: {outcome.verdict} ({len(seeds)} seeds x {len(pool.columns)} tasks; {pool.note})"
    )


# ----------------------------------------------------------------------------- the family of tests (issue 44)
@dataclass(frozen=True)
class Test:
    """One test of the claim map's family: its row (the map's fig. column), env (a pool: its name), comparison,
    claim, branch (an "on par" claim is two tests: "difference", which decides "does not hold", and "within
    ±20%", which decides "holds"; "" otherwise), the frames read, the seeds, and where its runs are (relative to
    the repository; None: not run before the rules, any run under results/ with --protocol authors)."""

    row: str
    env: str
    comparison: str
    claim: str
    branch: str
    frames: int
    seeds: tuple[int, ...]
    root: Optional[str]


S3 = (1, 2, 3)
Q100 = (25_000, 50_000, 75_000, 100_000)
T300 = (100_000, 200_000, 300_000)
# (row, env, comparison, claim, frames, seeds, root): fixed in the commit of issue 44's rules, before any of its
# runs. First the tests of the map's verdicts so far (43), then those of step 4's rows (36) and the pools (5).
FAMILY_ROWS = (
    ("3a", "AntContacts-v0", "SPP-DDPG vs DDPG", "SPP better", T300, S3, "results/fig3-authors-300k"),
    ("3b", "AntZeroContacts-v0", "SPP-TD3 vs TD3", "on par", T300, S3, "results/fig3-authors-300k"),
    ("3d", "HumanoidZeroContacts-v1", "SPP-DDPG vs DDPG", "SPP better", Q100, S3, "results/fig3-authors-100k"),
    ("4", "DoggoGoal-v0", "SPP-TD3 vs TD3", "SPP better", T300, S3, "results/fig4-authors-300k"),
    ("4", "DoggoGoal-v1", "SPP-SAC vs SAC", "SPP better", Q100, S3, "results/fig4-sac-authors-100k"),
    ("4", "DoggoButton-v1", "SPP-TD3 vs TD3", "SPP better", Q100, S3, "results/fig4-authors-100k"),
    ("4", "DoggoColumns-v1", "SPP-TD3 vs TD3", "SPP better", Q100, S3, "results/fig4-authors-100k"),
    ("4", "CarPush-v1", "SPP-TD3 vs TD3", "SPP better", Q100, S3, "results/fig4-authors-100k"),
    ("5a", "AntPush-v1", "SPP-TD3 vs HIRO", "success", T300, S3, "results/fig5-authors-300k"),
    ("5a", "AntPush-v1", "SPP-TD3 vs HIRO", "distance", T300, S3, "results/fig5-authors-300k"),
    ("6", "DoggoGoal-v1", "shadow vs TD3", "outperforms vanilla TD3", (500_000,), S3, "results/fig6-500k"),
    ("6", "DoggoGoal-v1", "shadow vs SPP-TD3", "matches SPP-TD3", (500_000,), S3, "results/fig6-500k"),
    ("8", "DoggoGoal-v1", "SPP-SAC vs SAC buffers", "clearly increasing", (100_000,), S3, "results/fig8-buffer-100k"),
    ("8", "DoggoGoal-v1", "SPP-SAC vs SAC buffers", "differ considerably", (100_000,), S3, "results/fig8-buffer-100k"),
    ("3a", "AntContacts-v1", "SPP-DDPG vs DDPG", "SPP better", Q100, S3, None),
    ("3e", "HumanoidZeroContacts-v1", "SPP-TD3 vs TD3", "SPP better", Q100, S3, None),
    ("3c", "AntZeroContacts-v1", "SPP-SAC vs SAC", "on par", Q100, S3, None),
    ("3f", "HumanoidZeroContacts-v1", "SPP-SAC vs SAC", "on par", Q100, S3, None),
    ("4", "DoggoButton-v1", "SPP-SAC vs SAC", "SPP better", Q100, S3, None),
    ("4", "DoggoColumns-v1", "SPP-SAC vs SAC", "SPP better", Q100, S3, None),
    ("4", "CarPush-v1", "SPP-SAC vs SAC", "SPP better", Q100, S3, None),
    ("P1", "P1 TD3, seeds 4-6", "SPP vs vanilla, pooled", "pool", (100_000,), (4, 5, 6), None),
    ("P1", "P1 TD3, seeds 1-6", "SPP vs vanilla, pooled", "pool", (100_000,), (1, 2, 3, 4, 5, 6), None),
    ("P1", "P1 SAC", "SPP vs vanilla, pooled", "pool", (100_000,), S3, None),
    ("P2", "P2 DDPG", "SPP vs vanilla, pooled", "pool", (100_000,), S3, None),
    ("P3", "P3", "SPP vs vanilla, pooled", "pool", (100_000,), S3, None),
)
ON_PAR_CLAIMS = ("on par", "matches SPP-TD3")  # judged by the on-par rule: two tests each
FAMILY = tuple(
    Test(row, env, comparison, claim, branch, frames, seeds, root)
    for row, env, comparison, claim, at, seeds, root in FAMILY_ROWS
    for frames in at
    for branch in (("difference", "within ±20%") if claim in ON_PAR_CLAIMS else ("",))
)
FAMILY_COUNT = 84  # len(FAMILY), as results/README.md states it


def family_list() -> list[str]:
    """FAMILY as a markdown table (results/README.md, "The rules of part 3 (issue 44)")."""
    lines = [
        "| # | row | env | comparison | claim | test | frames | seeds | runs |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for i, test in enumerate(FAMILY, start=1):
        seeds = f"{test.seeds[0]}-{test.seeds[-1]}"
        lines.append(
            f"| {i} | {test.row} | {test.env} | {test.comparison} | {test.claim} | {test.branch or '-'} | "
            f"{test.frames:,} | {seeds} | {test.root or 'not run before the rules'} |"
        )
    return lines


class Book:
    """The family's outcomes and Holm's correction, computed once from every run under results/ (and
    results/fig8-buffer-100k's files) when a row first asks for them."""

    def __init__(self, results: Optional[str] = None, reps: int = 50_000):
        self.results = results or os.path.join(ROOT, "results")
        self.reps = reps
        self._rows: Optional[list[dict]] = None

    def rows(self) -> list[dict]:
        if self._rows is None:
            with contextlib.redirect_stderr(io.StringIO()):  # read_root's notes on runs no row here asked about
                self._rows = evaluate_family(self.results, self.reps)
        return self._rows

    def cell(self, env: str, comparison: str, claim: str, frames: int, seeds: tuple, root: Optional[str]) -> str:
        """The Holm column of a printed row: the Holm verdict and adjusted p of the family's test of this env,
        comparison, claim, frames and seeds whose runs are in `root`; "not in the family" for any other row."""
        tests = [
            t
            for t in FAMILY
            if (t.env, t.comparison, t.claim, t.frames, t.seeds) == (env, comparison, claim, frames, tuple(seeds))
        ]
        if not tests or not any(t.root in (None, root) for t in tests):
            return "not in the family"
        found = [r for r in self.rows() if r["test"] in tests and (r["test"].root == root or r["test"].root is None)]
        if not found or found[0]["outcome"] is None:
            return "not in the family"
        adjusted = ", ".join(f"{r['adjusted']:.2g}" for r in found)
        return f"{found[0]['holm']} (adjusted p {adjusted})"


def evaluate_family(results: str, reps: int = 50_000) -> list[dict]:
    """Every test of FAMILY on the runs under `results`: {"test", "outcome" (None: not computable yet), "status"
    (one line), "p" (the test's own), "adjusted" (Holm's, over all len(FAMILY) tests, p 1 for those without one),
    "holm" (holm_verdict)}."""
    import buffer_claims

    runs = [run for run in plot.read_root(results)]
    anchor_map = anchors()
    outcomes: dict[tuple, tuple[Optional[Outcome], str]] = {}
    for test in FAMILY:
        key = (test.row, test.env, test.comparison, test.claim, test.frames, test.seeds, test.root)
        if key not in outcomes:
            outcomes[key] = family_outcome(test, runs, anchor_map, buffer_claims, reps)
    rows = []
    for test in FAMILY:
        outcome, status = outcomes[test.row, test.env, test.comparison, test.claim, test.frames, test.seeds, test.root]
        p = None if outcome is None else outcome.p_within if test.branch == "within ±20%" else outcome.p
        rows.append({"test": test, "outcome": outcome, "status": status, "p": p})
    for row, adjusted in zip(rows, holm([row["p"] for row in rows])):
        row["adjusted"] = adjusted
    for i, row in enumerate(rows):
        test, outcome = row["test"], row["outcome"]
        if outcome is None:
            row["holm"] = "-"
        elif test.branch:
            pair = [r for r in rows if r["test"] == Test(**{**test.__dict__, "branch": "difference"})]
            within = [r for r in rows if r["test"] == Test(**{**test.__dict__, "branch": "within ±20%"})]
            row["holm"] = holm_verdict(outcome.verdict, pair[0]["adjusted"], within[0]["adjusted"])
        else:
            row["holm"] = holm_verdict(outcome.verdict, row["adjusted"])
    return rows


def pick(runs: list[plot.RunData], test: Test, label: str) -> tuple[Optional[list[plot.RunData]], str]:
    """The test's runs of one label, one per seed in seed order, or None and what is missing or ambiguous."""
    chosen = []
    for seed in test.seeds:
        found = [
            r
            for r in runs
            if r.env == test.env
            and r.label == label
            and r.seed == seed
            and (r.total_timesteps or 0) >= test.frames
            and not shadow_run(r)
            and (where([r]) == test.root if test.root else protocol_of(r) == "authors")
        ]
        if len(found) != 1:
            what = "no run" if not found else f"{len(found)} runs"
            return None, f"{what} of {test.env} {label} seed {seed}"
        chosen.append(found[0])
    return chosen, ""


def family_outcome(test: Test, runs, anchor_map, buffer_claims, reps: int) -> tuple[Optional[Outcome], str]:
    """One test's Outcome, by the rule its claim names, and a line saying what it found."""
    if test.claim == "pool":
        pool = next(p for p in POOLS if p.name == test.env)
        return pool_outcome(pool, runs, anchor_map, reps)
    if test.claim in ("clearly increasing", "differ considerably"):
        path = os.path.join(ROOT, test.root)
        if not os.path.isdir(path):
            return None, f"no {test.root}"
        tests = buffer_claims.outcomes(buffer_claims.read_study([path])).get(test.env)
        if tests is None:
            return None, f"no buffer files of {test.env}"
        result, p = tests["increasing" if test.claim == "clearly increasing" else "differ"]
        return Outcome(np.nan, np.nan, np.nan, p, result), result
    if test.claim in ON_PAR_CLAIMS + ("outperforms vanilla TD3",) and test.comparison.startswith("shadow"):
        whole = [m for m in shadow_triples([r for r in runs if where([r]) == test.root], test.env)]
        whole = [m for m in whole if m[SHADOW].seed in test.seeds]
        if sorted(m[SHADOW].seed for m in whole) != list(test.seeds):
            return None, f"not every --shadow run of seeds {test.seeds}"
        other = test.comparison.removeprefix("shadow vs ")
        a, b = read_seeds([m[SHADOW] for m in whole], test.frames), read_seeds([m[other] for m in whole], test.frames)
        if a is None or b is None:
            return None, f"not at {test.frames:,}"
        rule = "on par" if test.claim in ON_PAR_CLAIMS else "SPP better"
        outcome = judge(rule, a, b, by_seed=True)
        return outcome, outcome.verdict
    spp_label, other_label = test.comparison.split(" vs ")
    spp, why = pick(runs, test, spp_label)
    other, why_other = pick(runs, test, other_label) if spp else (None, "")
    if spp is None or other is None:
        return None, f"not run yet: {why or why_other}"
    quantity = "success" if test.claim == "success" else "return"
    a, b = read_seeds(spp, test.frames, quantity), read_seeds(other, test.frames, quantity)
    if a is None or b is None:
        return None, f"not at {test.frames:,}"
    if test.claim == "success":
        parts = welch_parts(a, b)
        diff, low, high = t_interval(*parts)
        result = success_verdict(a, b, low, high)
        return Outcome(diff, low, high, two_sided_p(*parts), result), result
    outcome = judge("on par" if test.claim == "on par" else "SPP better", a, b)
    return outcome, outcome.verdict


def family_table(rows: list[dict]) -> list[str]:
    """The family with its outcomes: each test's interval, p, verdict, Holm-adjusted p and Holm verdict."""
    lines = [
        f"Holm's correction over the family of {len(FAMILY)} tests (a test not computable yet counts as p = 1):",
        "",
        "| # | row | env | comparison | claim | test | frames | seeds | difference [95% CI] | p | verdict | "
        "Holm-adjusted p | Holm verdict |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for i, row in enumerate(rows, start=1):
        test, outcome = row["test"], row["outcome"]
        seeds = f"{test.seeds[0]}-{test.seeds[-1]}"
        if outcome is None:
            interval, p, result = "-", "-", row["status"]
        else:
            span = max(abs(outcome.low), abs(outcome.high)) if np.isfinite(outcome.low) else 0.0
            digits = 3 if test.claim == "pool" else 2 if span < 10 else 1
            interval = (
                "-"
                if np.isnan(outcome.diff)
                else f"{outcome.diff:.{digits}f} [{outcome.low:.{digits}f}, {outcome.high:.{digits}f}]"
            )
            p = "-" if row["p"] is None else f"{row['p']:.2g}"
            result = outcome.verdict
        lines.append(
            f"| {i} | {test.row} | {test.env} | {test.comparison} | {test.claim} | {test.branch or '-'} | "
            f"{test.frames:,} | {seeds} | {interval} | {p} | {result} | {row['adjusted']:.2g} | {row['holm']} |"
        )
    return lines


README_BEGIN = "<!-- the findings table: printed by `python benchmarks/claims.py --readme`; docs check compares -->"
README_END = "<!-- end of the findings table -->"


def short(frames: int) -> str:
    return f"{frames // 1000}k" if frames % 1000 == 0 else f"{frames:,}"


def readme_cell(rows: list[dict]) -> tuple[str, str]:
    """One claim's cells of README's findings table: the verdict at each frame count read (difference [95% CI], p;
    "holds" and "does not hold" in bold) and the Holm verdicts, from the family's rows of that claim (an "on par"
    claim's two tests give one verdict, both p's: the difference's, then the within-±20% test's)."""
    if all(row["outcome"] is None for row in rows):  # nothing in yet: one word for the whole claim
        return ("not computable yet" if rows[0]["test"].claim == "pool" else "not run yet"), "-"
    verdicts, holm = [], []
    by_frames: dict[int, list[dict]] = {}
    for row in rows:
        by_frames.setdefault(row["test"].frames, []).append(row)
    for frames, tests in by_frames.items():
        outcome, test = tests[0]["outcome"], tests[0]["test"]
        if outcome is None:
            state = "not computable yet" if test.claim == "pool" else "not run yet"
            verdicts.append(f"{short(frames)}: {state}")
            holm.append(f"{short(frames)}: -")
            continue
        word = outcome.verdict
        word = f"**{word}**" if word in ("holds", "does not hold") else word
        if np.isnan(outcome.diff):
            interval = ""
        else:
            span = max(abs(outcome.low), abs(outcome.high))
            digits = 3 if test.claim == "pool" else 2 if span < 10 else 1
            interval = f" {outcome.diff:.{digits}f} [{outcome.low:.{digits}f}, {outcome.high:.{digits}f}]"
        ps = [f"{r['p']:.2g}" for r in tests if r["p"] is not None]
        verdicts.append(f"{short(frames)}: {word}{interval}{', p ' + ' / '.join(ps) if ps else ''}")
        adjusted = " / ".join(f"{r['adjusted']:.2g}" for r in tests)
        holm.append(f"{short(frames)}: {tests[0]['holm']} (p {adjusted})")
    return "; ".join(verdicts), "; ".join(holm)


def readme_table(rows: list[dict]) -> list[str]:
    """README.md's findings table: one line per claim of the family (FAMILY_ROWS, the pools last), each seed read at
    exactly the frames named (results/README.md, "The rules of part 3 (issue 44)")."""
    lines = [
        README_BEGIN,
        "",
        f"| fig. | env | comparison | claim | seeds | verdict at the frames read (SPP - other [95% CI], p) | "
        f"Holm over the {len(FAMILY)} tests (adjusted p) |",
        "|---|---|---|---|---|---|---|",
    ]
    for row, env, comparison, claim, _, seeds, root in FAMILY_ROWS:
        mine = [
            r
            for r in rows
            if (r["test"].row, r["test"].env, r["test"].comparison, r["test"].claim, r["test"].root)
            == (row, env, comparison, claim, root)
        ]
        verdicts, holm = readme_cell(mine)
        lines.append(f"| {row} | {env} | {comparison} | {claim} | {seeds[0]}-{seeds[-1]} | {verdicts} | {holm} |")
    return [*lines, "", README_END]


def readme_block(text: str) -> Optional[tuple[int, list[str]]]:
    """README's findings table as it stands: (its first line's number, its lines), None where it has no markers."""
    lines = text.splitlines()
    if README_BEGIN not in lines or README_END not in lines:
        return None
    first, last = lines.index(README_BEGIN), lines.index(README_END)
    return first + 1, lines[first : last + 1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("roots", nargs="*")
    parser.add_argument("--at", type=int, nargs="+", default=[300_000], help="frame counts, each read exactly")
    parser.add_argument(
        "--allow-mismatch",
        action="store_true",
        help="read a run whose files differ from its FINISHED marker's digests, marked unverified, not refuse it",
    )
    parser.add_argument(
        "--family",
        action="store_true",
        help="print the map's family of tests from every run under results/: p, Holm's correction, the pools",
    )
    parser.add_argument(
        "--readme",
        action="store_true",
        help="print README.md's findings table from every run under results/ (the docs check compares the two)",
    )
    options = parser.parse_args()
    if options.readme:
        try:
            print("\n".join(readme_table(evaluate_family(os.path.join(ROOT, "results")))))
        except (plot.RunFileError, ValueError) as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
        return 0
    if options.family:
        try:
            rows = evaluate_family(os.path.join(ROOT, "results"))
        except (plot.RunFileError, ValueError) as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
        print("\n".join(family_table(rows)))
        print('\nThe pools (results/README.md, "The rules of part 3 (issue 44)"):\n')
        print("\n".join(f"- {row['status']}" for row in rows if row["test"].claim == "pool"))
        return 0
    if not options.roots:
        parser.error("give the roots of runs to judge, or --family")
    try:
        runs = [run for root in options.roots for run in plot.read_root(root, options.allow_mismatch)]
    except plot.RunFileError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    book = Book()
    curves = plot.curves_of(runs)
    # each SPP curve against its vanilla algorithm and against D3G or HIRO where they ran beside it; the TD3 shadow
    # (Fig. 6) has a paired rule of its own (shadow_rows)
    pairs = {}
    for curve in curves:
        if curve.label != "TD3 shadow":
            key = (curve.env, curve.base, curve.label if curve.label in RIVALS else "")
            pairs.setdefault(key, {})[curve.spp and curve.label not in RIVALS] = curve  # a rival in vanilla's place
    for (env, base, rival), modes in list(pairs.items()):
        if rival and (env, base, "") in pairs and True in pairs[env, base, ""]:
            modes[True] = pairs[env, base, ""][True]
    print(
        "| env | SPP vs vanilla | claim | frames read (exactly) | seeds | SPP | vanilla | "
        f"SPP - vanilla [95% Welch CI] | p (Welch) | verdict | Holm ({len(FAMILY)} tests) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    rows = 0
    for (env, base, rival), modes in pairs.items():
        if set(modes) != {True, False}:
            continue
        spp, vanilla = modes[True], modes[False]
        claim = "SPP better" if rival else claim_of(env, base)
        comparison = f"{spp.label} vs {vanilla.label}"
        family_claim = "distance" if rival == "HIRO" else claim  # antpush_rows' distance row, the family's test
        seeds = tuple(sorted({r.seed for r in spp.runs} | {r.seed for r in vanilla.runs}))
        root = where(spp.runs + vanilla.runs)
        for step in options.at:
            a, b = read_seeds(spp, step), read_seeds(vanilla, step)
            if a is None or b is None or len(a) < 2 or len(b) < 2:
                print(f"| {env} | {comparison} | {claim} | {step:,} | | | | not reached | | | |")
                continue
            outcome = judge(claim, a, b)
            print(
                f"| {env} | {comparison} | {claim} | {step:,} | {len(a)}, {len(b)} | "
                f"{a.mean():.1f} ± {a.std():.1f} | {b.mean():.1f} ± {b.std():.1f} | "
                f"{outcome.diff:.1f} [{outcome.low:.1f}, {outcome.high:.1f}] | {p_text(outcome)} | "
                f"{outcome.verdict} | {book.cell(env, comparison, family_claim, step, seeds, root)} |"
            )
            rows += 1
    more = [*antpush_rows(curves, options.at, book), *shadow_rows(runs, book), *ablation_rows(runs, options.at)]
    if more:
        print("\n".join(more))
    rows += sum(line.startswith("| ") and not line.startswith("| env |") for line in more)
    if not rows:
        print("error: no env with both an SPP and a vanilla curve of 2 seeds or more at those frames", file=sys.stderr)
        return 2
    unverified = [run.path for run in runs if run.verified is not True]
    if unverified:
        print(f"\nUnverified runs (no {plot.FINISHED} marker, or read with --allow-mismatch): {', '.join(unverified)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
