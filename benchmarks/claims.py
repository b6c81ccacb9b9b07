"""The paper's claims, tested on a grid's runs: SPP against its vanilla algorithm at given frame counts.

    python benchmarks/claims.py results/fig3-authors-300k results/fig4-authors-300k --at 100000 200000 300000

For each env and each algorithm run in both modes (SPP-TD3 and TD3, ...), at each --at frame count: every seed's
evaluation return there (as plot.py's table reads it: the first evaluation at or after the frame count, each
seed's curve read at the multiples of --eval-every under the authors' schedule), the difference of the means SPP -
vanilla and its 95% Welch t-interval (two independent groups of seeds, unequal variances). The rules, fixed before
the 300k grid's last seeds were in:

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
- The buffer study (Fig. 8), buffer_verdicts: on numbers (the cross-entropies of analysis/buffer_distribution.py);
  benchmarks/buffer_claims.py reads its files (which pair is a seed, which a control, from their names).

With 3 seeds a group the interval has 2 to 4 degrees of freedom: only large differences can be told apart.
Prints a markdown table.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
from typing import Optional

import numpy as np
from scipy import stats

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import plot  # noqa: E402  (the runs and curves, read as the figures read them)

PAR_MARGIN = 0.2  # "on par": the difference within 20% of the vanilla mean


RIVALS = ("D3G", "HIRO")  # baselines of their own beside SPP-TD3 (Figs. 3b, 3e, 4, 5a): "SPP better" than each


def claim_of(env: str, base: str) -> str:
    """The paper's claim for an env and algorithm (its Sec. 5.1): on par for TD3 on Ant and for SAC on Ant and
    Humanoid (Figs. 3b, 3c, 3f), SPP better elsewhere (DDPG on both, TD3 on Humanoid, the safety-gym tasks; on
    AntPush the rival is HIRO)."""
    mujoco = env.startswith(("Ant", "Humanoid")) and not env.startswith("AntPush")
    on_par = mujoco and (base == "sac" or (base == "td3" and env.startswith("Ant")))
    return "on par" if on_par else "SPP better"


def welch(a: np.ndarray, b: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """mean(a) - mean(b) and its Welch t-interval."""
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    diff = a.mean() - b.mean()
    se = np.sqrt(va + vb)
    if se == 0:
        return diff, diff, diff
    dof = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    half = stats.t.ppf(0.5 + level / 2, dof) * se
    return diff, diff - half, diff + half


def verdict(claim: str, low: float, high: float, vanilla_mean: float) -> str:
    if claim == "SPP better":
        return "holds" if low > 0 else "does not hold" if high < 0 else "cannot tell"
    margin = PAR_MARGIN * abs(vanilla_mean)
    if -margin <= low and high <= margin:
        return "holds"
    return "does not hold" if low > 0 or high < 0 else "cannot tell"


SHADOW = "TD3 shadow"  # plot.SHADOW_FILES' label for a --shadow run's eval_shadow.csv


def paired(a: np.ndarray, b: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """mean(a - b), a and b paired by index (by seed), and its paired t-interval (n - 1 degrees of freedom)."""
    d = a - b
    diff = d.mean()
    se = d.std(ddof=1) / np.sqrt(len(d))
    if se == 0:
        return diff, diff, diff
    half = stats.t.ppf(0.5 + level / 2, len(d) - 1) * se
    return diff, diff - half, diff + half


def success_at(curve: plot.Curve, step: int) -> Optional[np.ndarray]:
    """Each seed's success rate at `step`, read as its return is (plot.seeds_at on the curve's success), or None
    where the env reports none or the curve has no point there."""
    if curve.success is None:
        return None
    view = copy.copy(curve)
    view.values = curve.success
    return plot.seeds_at(view, step)


def succeeded(curve: plot.Curve, step: int) -> int:
    """How many seeds reach a success rate above 0 at any of their own evaluations up to the point seeds_at reads
    for `step`."""
    upto = curve.steps[curve.steps >= step][0]
    return sum(bool((run.success[run.steps <= upto] > 0).any()) for run in curve.runs)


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


def antpush_rows(curves: list[plot.Curve], at: list[int]) -> list[str]:
    """Fig. 5a, results/README.md "The rules for the claims not yet run": SPP-TD3 against HIRO on AntPush.
    Success: each seed's success rate at the frame count (success_verdict); beside it, not judged, the paper's
    count (how many seeds of each have a success rate above 0 at any evaluation up to the frame count) with
    Fisher's exact test, one-sided. Distance to the goal: the return is minus the distance summed over the
    episode, so the SPP-better rule on the returns; the row also gives each side's mean distance per step
    (-return / episode length)."""
    lines = []
    for env in dict.fromkeys(c.env for c in curves if c.env.startswith("AntPush")):
        sides = {c.label: c for c in curves if c.env == env and c.label in ("SPP-TD3", "HIRO")}
        if set(sides) != {"SPP-TD3", "HIRO"}:
            continue
        spp, hiro = sides["SPP-TD3"], sides["HIRO"]
        length = episode_length(env)
        for step in at:
            a, b = plot.seeds_at(spp, step), plot.seeds_at(hiro, step)
            if a is None or b is None or len(a) < 2 or len(b) < 2:
                lines.append(f"| {env} | SPP-TD3 vs HIRO | success, distance | {step:,} | | | | not reached | | |")
                continue
            sa, sb = success_at(spp, step), success_at(hiro, step)
            if sa is None or sb is None:
                lines.append(f"| {env} | SPP-TD3 vs HIRO | success | {step:,} | | | | no success_rate | | |")
            else:
                diff, low, high = welch(sa, sb)
                ka, kb = succeeded(spp, step), succeeded(hiro, step)
                p = fisher_one_sided(ka, len(sa), kb, len(sb))
                lines.append(
                    f"| {env} | SPP-TD3 vs HIRO | success: SPP-TD3 superior | {step:,} | {len(sa)}, {len(sb)} | "
                    f"{sa.mean():.2f} ± {sa.std():.2f} | {sb.mean():.2f} ± {sb.std():.2f} | "
                    f"{diff:.2f} [{low:.2f}, {high:.2f}] | {success_verdict(sa, sb, low, high)} | "
                    f"seeds with success > 0 by then: {ka} of {len(sa)}, {kb} of {len(sb)} (paper: 7 of 10, 1 of 10); "
                    f"Fisher one-sided p = {p:.3g}, not judged |"
                )
            diff, low, high = welch(a, b)
            per_step = (
                f"mean distance per step: {-a.mean() / length:.2f}, {-b.mean() / length:.2f} ({length} steps)"
                if length
                else "mean distance per step: - (episode length unknown)"
            )
            lines.append(
                f"| {env} | SPP-TD3 vs HIRO | distance to the goal: SPP better | {step:,} | {len(a)}, {len(b)} | "
                f"{a.mean():.1f} ± {a.std():.1f} | {b.mean():.1f} ± {b.std():.1f} | "
                f"{diff:.1f} [{low:.1f}, {high:.1f}] | {verdict('SPP better', low, high, b.mean())} | {per_step} |"
            )
    if lines:
        head = (
            "| env | comparison | claim | frames | seeds | SPP-TD3 | HIRO | SPP-TD3 - HIRO [95% Welch CI] | verdict | "
            "beside it |"
        )
        lines = ["", "AntPush (Fig. 5a):", "", head, "|---|---|---|---|---|---|---|---|---|---|", *lines]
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


def shadow_rows(runs: list[plot.RunData]) -> list[str]:
    """Fig. 6: each --shadow run holds SPP-TD3, TD3 and the shadow (plot.SHADOW_FILES), so they are paired by run
    directory (by seed), at the largest frame count the runs reached (the paper's "eventually"); shadow_verdicts."""
    lines = []
    for env in dict.fromkeys(r.env for r in runs if r.label == SHADOW):
        by_path: dict[str, dict[str, plot.RunData]] = {}
        for run in runs:
            if run.env == env and run.label in ("SPP-TD3", "TD3", SHADOW):
                by_path.setdefault(run.path, {})[run.label] = run
        whole = sorted((m for m in by_path.values() if len(m) == 3), key=lambda m: m[SHADOW].seed)
        if len(whole) < 2:
            lines.append(f"| {env} | | | {len(whole)} | | | | fewer than 2 shadow runs | |")
            continue
        three = {
            label: plot.Curve(env, label, "td3", label == "SPP-TD3", [m[label] for m in whole]) for label in whole[0]
        }
        if any(not c.steps.size for c in three.values()):
            continue
        step = int(min(c.steps[-1] for c in three.values()))
        shadow, td3, spp = (plot.seeds_at(three[label], step) for label in (SHADOW, "TD3", "SPP-TD3"))
        vs_td3, vs_spp = paired(shadow, td3), paired(shadow, spp)
        frames = f"{step:,} (the last; paper schedule, Table 4's 400k random steps included)"
        for claim, result in shadow_verdicts(env, vs_td3[1:], vs_spp[1:], spp.mean()).items():
            other = "TD3" if claim == "outperforms vanilla TD3" else "SPP-TD3"
            other_values, (diff, low, high) = (td3, vs_td3) if other == "TD3" else (spp, vs_spp)
            lines.append(
                f"| {env} | shadow vs {other} | {claim} | {frames} | {len(shadow)} | "
                f"{shadow.mean():.1f} ± {shadow.std():.1f} | {other_values.mean():.1f} ± {other_values.std():.1f} | "
                f"{diff:.1f} [{low:.1f}, {high:.1f}] | {result} |"
            )
    if lines:
        head = (
            "| env | comparison | claim | frames | seeds | shadow | other | shadow - other [95% paired CI] | verdict |"
        )
        lines = ["", "The shadow (Fig. 6), paired by seed:", "", head, "|---|---|---|---|---|---|---|---|---|", *lines]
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
                f"| {env} | {variant} vs SPP-TD3 | {protocol} | | {len(shared)} | | | no SPP-TD3 of those seeds | | |"
            )
            continue
        ablation = plot.Curve(
            env, label, label, True, sorted((r for r in members if r.seed in shared), key=lambda r: r.seed)
        )
        spp = plot.Curve(env, "SPP-TD3", "td3", True, sorted(base, key=lambda r: r.seed))
        if reading is None:
            paper = f"{said} (no direction to check)"
        elif reading == "cannot tell":
            paper = f"{said}: the rule can confirm it only as cannot tell"
        else:
            paper = f"{said}: {reading}"
        for step in at:
            a = plot.seeds_at(ablation, step) if ablation.steps.size else None
            b = plot.seeds_at(spp, step) if spp.steps.size else None
            if a is None or b is None:
                lines.append(
                    f"| {env} | {variant} vs SPP-TD3 | {protocol} | {step:,} | | | | not reached | | {paper} |"
                )
                continue
            diff, low, high = welch(a, b)
            lines.append(
                f"| {env} | {variant} vs SPP-TD3 | {protocol} | {step:,} | {len(a)}, {len(b)} | "
                f"{a.mean():.1f} ± {a.std():.1f} | {b.mean():.1f} ± {b.std():.1f} | "
                f"{diff:.1f} [{low:.1f}, {high:.1f}] | {ablation_verdict(low, high)} | {paper} |"
            )
    if lines:
        head = (
            "| env | comparison | protocol | frames | seeds | ablation | SPP-TD3 | ablation - SPP-TD3 [95% Welch CI] | "
            "verdict | the paper |"
        )
        lines = ["", "The ablations (Figs. 7a, 7b):", "", head, "|---|---|---|---|---|---|---|---|---|---|", *lines]
    return lines


def buffer_verdicts(
    amounts: np.ndarray, cross_entropy: np.ndarray, sac_control: list[float], spp_control: list[float]
) -> tuple[str, str]:
    """Fig. 8, results/README.md "The rules for the claims not yet run", the buffer study, on numbers (the
    cross-entropies analysis/buffer_distribution.py computes; benchmarks/buffer_claims.py reads them from its
    files). amounts: the amounts of experience after the random phase; cross_entropy:
    seeds x amounts, H(SPP-SAC, SAC) of each seed; the controls: the cross-entropy between two SAC seeds' buffers
    and between two SPP-SAC seeds', at the last amount (one value a pair of seeds).
    "Clearly increasing as the buffer is filled": the t-interval over the seeds (n - 1 degrees of freedom) of each
    seed's least-squares slope of cross-entropy against the amount lies above 0: holds; below 0: does not hold;
    else cannot tell. "Differ considerably": holds where every seed's H(SPP-SAC, SAC) at the last amount is above
    both controls (above each control value given); does not hold otherwise; cannot tell without a control."""
    slopes = np.array([np.polyfit(np.asarray(amounts, float), row, 1)[0] for row in np.asarray(cross_entropy, float)])
    if len(slopes) < 2:
        increasing = "cannot tell"
    else:
        _, low, high = paired(slopes, np.zeros_like(slopes))
        increasing = verdict("SPP better", low, high, 0.0)
    if not sac_control or not spp_control:
        differ = "cannot tell"
    else:
        last = np.asarray(cross_entropy, float)[:, -1]
        differ = "holds" if (last > max(max(sac_control), max(spp_control))).all() else "does not hold"
    return increasing, differ


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("roots", nargs="+")
    parser.add_argument("--at", type=int, nargs="+", default=[300_000], help="frame counts")
    parser.add_argument(
        "--allow-mismatch",
        action="store_true",
        help="read a run whose files differ from its FINISHED marker's digests, marked unverified, not refuse it",
    )
    options = parser.parse_args()
    try:
        runs = [run for root in options.roots for run in plot.read_root(root, options.allow_mismatch)]
    except plot.RunFileError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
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
    print("| env | SPP vs vanilla | claim | frames | seeds | SPP | vanilla | SPP - vanilla [95% Welch CI] | verdict |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows = 0
    for (env, base, rival), modes in pairs.items():
        if set(modes) != {True, False}:
            continue
        spp, vanilla = modes[True], modes[False]
        claim = "SPP better" if rival else claim_of(env, base)
        for step in options.at:
            a, b = plot.seeds_at(spp, step), plot.seeds_at(vanilla, step)
            if a is None or b is None or len(a) < 2 or len(b) < 2:
                print(f"| {env} | {spp.label} vs {vanilla.label} | {claim} | {step:,} | | | | not reached | |")
                continue
            diff, low, high = welch(a, b)
            print(
                f"| {env} | {spp.label} vs {vanilla.label} | {claim} | {step:,} | {len(a)}, {len(b)} | "
                f"{a.mean():.1f} ± {a.std():.1f} | {b.mean():.1f} ± {b.std():.1f} | "
                f"{diff:.1f} [{low:.1f}, {high:.1f}] | {verdict(claim, low, high, b.mean())} |"
            )
            rows += 1
    more = [*antpush_rows(curves, options.at), *shadow_rows(runs), *ablation_rows(runs, options.at)]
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
