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
(AntPush's success rate, the shadow's paired intervals, the ablations, the buffer study's cross-entropy) have their
rules in results/README.md, "The rules for the claims not yet run".

With 3 seeds a group the interval has 2 to 4 degrees of freedom: only large differences can be told apart.
Prints a markdown table.
"""

from __future__ import annotations

import argparse
import os
import sys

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
    # (Fig. 6) has a paired rule of its own (results/README.md), not judged here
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
    if not rows:
        print("error: no env with both an SPP and a vanilla curve of 2 seeds or more at those frames", file=sys.stderr)
        return 2
    unverified = [run.path for run in runs if run.verified is not True]
    if unverified:
        print(f"\nUnverified runs (no {plot.FINISHED} marker, or read with --allow-mismatch): {', '.join(unverified)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
