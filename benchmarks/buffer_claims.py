"""Fig. 8's claims judged on the files analysis/buffer_distribution.py wrote: SPP's and vanilla's buffers differ.

    python benchmarks/buffer_claims.py results/fig8-buffer-100k

Reads every buffer_distribution_{A}_vs_{B}.csv in the directories given, A and B run directory names
({env}__{algo}__{seed}, as benchmark.py names them). A pair of one seed, an SPP run against its vanilla run
(spp_sac__1 vs sac__1), is a seed of the claim; a pair of two seeds of one algorithm (sac__1 vs sac__2, spp_sac__1
vs spp_sac__3) is a control. Each env is judged by `claims.buffer_verdicts` (results/README.md, "The rules for the
claims not yet run", the buffer study): "clearly increasing as the buffer is filled" from the t-interval over the
seeds of each seed's least-squares slope of H(SPP, vanilla) against the amount of experience; "differ considerably"
where every seed's H(SPP, vanilla) at the last amount lies above every control's at the same amount (linear
between a control's two nearest amounts; both directions of a control, H(a, b) and H(b, a), since the rule names
neither). Both verdicts have a p beside them (claims.buffer_tests). "Differ" needs every file of an env, the
pairs' and the controls', counted on one histogram grid (results/README.md, "The rules of part 3 (issue 44)"):
analysis/buffer_distribution.py's --grid-runs writes its grid into each CSV (the grid_* columns), and files
without them, or with grids that differ, make it "cannot tell: not on one grid". Prints a markdown table.
"""

from __future__ import annotations

import argparse
import csv
import glob
import os
import re
import sys
from collections import defaultdict
from typing import Optional

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import claims  # noqa: E402  (the committed rule)

NAME = re.compile(r"buffer_distribution_(?P<a>.+__.+__\d+)_vs_(?P<b>.+__.+__\d+)\.csv$")


def split_run(name: str) -> tuple[str, str, int]:
    env, algo, seed = name.rsplit("__", 2)
    return env, algo, int(seed)


def read_curve(path: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(amounts, H(A, B), H(B, A)) of one file: its transitions and cross-entropy columns."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    columns = ("transitions", "cross_entropy_ab", "cross_entropy_ba")
    if not rows or not set(columns) <= set(rows[0]):
        raise ValueError(f"{path}: not a buffer_distribution.py CSV (no {', '.join(columns)} columns)")
    return tuple(np.array([float(r[c]) for r in rows]) for c in columns)


GRID_COLUMNS = ("grid_bins", "grid_x_low", "grid_x_high", "grid_y_low", "grid_y_high")


def read_grid(path: str) -> Optional[tuple[str, ...]]:
    """The grid a file was counted on (its grid_* columns, as written), or None where it does not say (a file of
    the per-pair grid, before --grid-runs) or its rows disagree."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or not set(GRID_COLUMNS) <= set(rows[0]):
        return None
    grids = {tuple(row[c] for c in GRID_COLUMNS) for row in rows}
    return grids.pop() if len(grids) == 1 else None


def read_study(directories: list[str]) -> dict:
    """env -> {"pairs": {seed: (amounts, H)}, "controls": {algo: [(A, B, amounts, H(A, B), H(B, A))]},
    "algos": (spp, vanilla), "grids": {each file's read_grid}}."""
    study: dict = defaultdict(lambda: {"pairs": {}, "controls": defaultdict(list), "algos": None, "grids": set()})
    for directory in directories:
        if not os.path.isdir(directory):
            raise ValueError(f"{directory}: no such directory")
        for path in sorted(glob.glob(os.path.join(directory, "buffer_distribution_*_vs_*.csv"))):
            match = NAME.search(os.path.basename(path))
            if match is None:
                continue
            (env_a, algo_a, seed_a), (env_b, algo_b, seed_b) = split_run(match["a"]), split_run(match["b"])
            if env_a != env_b:
                raise ValueError(f"{path}: two envs ({env_a}, {env_b})")
            amounts, entropy, reverse = read_curve(path)
            entry = study[env_a]
            entry["grids"].add(read_grid(path))
            if algo_a == algo_b:
                entry["controls"][algo_a].append((match["a"], match["b"], amounts, entropy, reverse))
            elif seed_a == seed_b:
                if not algo_a.startswith("spp_") or algo_b.startswith("spp_"):
                    raise ValueError(f"{path}: the SPP run comes first (H(SPP, vanilla)), here {algo_a} vs {algo_b}")
                if entry["algos"] not in (None, (algo_a, algo_b)):
                    raise ValueError(f"{path}: {algo_a} vs {algo_b}, where the others compare {entry['algos']}")
                entry["algos"] = (algo_a, algo_b)
                entry["pairs"][seed_a] = (amounts, entropy)
            else:
                raise ValueError(f"{path}: two algorithms of two seeds is neither a seed's pair nor a control")
    if not study:
        raise ValueError(f"no buffer_distribution_{{env}}__{{algo}}__{{seed}}_vs_...csv in {', '.join(directories)}")
    return study


def judged(env: str, entry: dict) -> dict:
    """One env's seeds, amounts, H(SPP, vanilla) of each seed, its controls at the last amount (both directions),
    whether all its files share one grid, and claims.buffer_tests' verdicts and p's."""
    if not entry["pairs"]:
        raise ValueError(f"{env}: controls but no pair of an SPP run and its vanilla run")
    spp, vanilla = entry["algos"]
    seeds = sorted(entry["pairs"])
    amounts = entry["pairs"][seeds[0]][0]
    for seed in seeds:
        if not np.array_equal(entry["pairs"][seed][0], amounts):
            raise ValueError(f"{env}: seed {seed}'s amounts of experience differ from seed {seeds[0]}'s")
    entropy = np.array([entry["pairs"][seed][1] for seed in seeds])
    last = amounts[-1]
    controls = {algo: [] for algo in (vanilla, spp)}
    shown = []
    for algo in (vanilla, spp):
        for a, b, n, ab, ba in entry["controls"].get(algo, []):
            if not n[0] <= last <= n[-1]:
                raise ValueError(
                    f"{env}: control {a} vs {b} has no amount {last:,.0f} (it reads {n[0]:,.0f}-{n[-1]:,.0f})"
                )
            values = (float(np.interp(last, n, ab)), float(np.interp(last, n, ba)))
            controls[algo] += values
            shown.append(f"{a.split('__', 1)[1]}/{b.split('__', 1)[1]} {values[0]:.2f}, {values[1]:.2f}")
    one_grid = len(entry["grids"]) == 1 and None not in entry["grids"]
    tests = claims.buffer_tests(amounts, entropy, controls[vanilla], controls[spp], one_grid)
    return {
        "spp": spp,
        "vanilla": vanilla,
        "seeds": seeds,
        "amounts": amounts,
        "entropy": entropy,
        "shown": shown,
        "one_grid": one_grid,
        "tests": tests,
    }


def outcomes(study: dict) -> dict[str, dict]:
    """env -> claims.buffer_tests' {"increasing": (verdict, p), "differ": (verdict, p)}."""
    return {env: judged(env, entry)["tests"] for env, entry in sorted(study.items())}


def rows(study: dict) -> list[str]:
    lines = [
        "| env | SPP vs vanilla | seeds | H(SPP, vanilla) first -> last amount, each seed | slope per 10k, each seed "
        "| controls H(a, b), H(b, a) at the last amount | clearly increasing | differ considerably |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for env, entry in sorted(study.items()):
        j = judged(env, entry)
        amounts, entropy, tests = j["amounts"], j["entropy"], j["tests"]
        slopes = [np.polyfit(amounts, row, 1)[0] * 10_000 for row in entropy]
        shown = "; ".join(j["shown"])
        cells = []
        for name in ("increasing", "differ"):
            result, p = tests[name]
            cells.append(result if p is None else f"{result} (p {p:.2g})")
        lines.append(
            f"| {env} | {j['spp']} vs {j['vanilla']} | {', '.join(map(str, j['seeds']))} | "
            + ", ".join(f"{row[0]:.2f} -> {row[-1]:.2f}" for row in entropy)
            + f" ({amounts[0]:,.0f} -> {amounts[-1]:,.0f}) | {', '.join(f'{s:+.3f}' for s in slopes)} | "
            f"{shown or 'none'} | {cells[0]} | {cells[1]} |"
        )
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("directories", nargs="+", help="directories holding buffer_distribution.py's CSVs")
    options = parser.parse_args()
    try:
        print("\n".join(rows(read_study(options.directories))))
    except (OSError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
