"""Compare runs of SPP-TD3 and TD3 under the paper and the authors' protocol, and single switches, on one axis.

    python benchmarks/protocol_check.py runs/protocol-ant-100k/paper runs/protocol-ant-100k/authors \\
        runs/protocol-ant-100k/alone --out results/protocol-ant-100k

Every run directory below the given roots (one holding config.json and eval.csv) is one curve's seed. Runs are
grouped by (protocol, SPP or vanilla, the switches that differ from that protocol's own values): "paper
SPP-TD3", "authors TD3", "paper SPP-TD3 + cm_arch=authors", ... The x axis is eval.csv's env_step column: env
steps under the paper protocol, frames after the CM pre-training under the authors'. Writes <out>/check.md (the
return at the --at frames, mean +- std over seeds, and the mean of each run's last three evaluations), check.png,
and copies each run's config.json and eval.csv to <out>/runs/<run>/ so that the numbers stay with the results.
"""

import argparse
import csv
import hashlib
import importlib
import json
import os
import shutil
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def run_dirs(roots: list[str]) -> list[str]:
    found = []
    for root in roots:
        for here, _, files in os.walk(root):
            if "config.json" in files and "eval.csv" in files:
                found.append(here)
    return sorted(found)


def label(config: dict) -> str:
    """protocol, algorithm and the switches set away from that protocol's value (one switch alone, or none)."""
    args = config["args"]
    script = importlib.import_module("spp_td3")
    protocol = args.get("protocol", "paper")
    base = script.PROTOCOLS[protocol]["all"]
    changed = [f"{k}={args[k]}" for k in base if k in args and args[k] != base[k]]
    default_env = {"paper": "Ant-v4", "authors": "AntZeroContacts-v0"}[protocol]
    if args["env"] != default_env:
        changed.append(f"env={args['env']}")
    algo = "TD3" if args["vanilla"] else "SPP-TD3"
    return " + ".join([f"{protocol} {algo}", *changed])


def read_eval(path: str) -> tuple[np.ndarray, np.ndarray]:
    with open(os.path.join(path, "eval.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    return np.array([int(r["env_step"]) for r in rows]), np.array([float(r["return_mean"]) for r in rows])


def at(steps: np.ndarray, returns: np.ndarray, frame: int) -> float:
    """The evaluation at `frame`, or the first after it within 10k (the authors' epochs end at episode ends, so
    their evaluations drift past the multiples of 5000); NaN if the run has none there yet."""
    later = np.nonzero(steps >= frame)[0]
    return float(returns[later[0]]) if len(later) and steps[later[0]] < frame + 10_000 else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("roots", nargs="+")
    parser.add_argument("--out", required=True)
    parser.add_argument("--at", type=int, nargs="+", default=[50_000, 100_000])
    args = parser.parse_args()
    groups: dict[str, list[tuple[str, np.ndarray, np.ndarray]]] = {}
    for path in run_dirs(args.roots):
        with open(os.path.join(path, "config.json")) as f:
            config = json.load(f)
        groups.setdefault(label(config), []).append((path, *read_eval(path)))
    if not groups:
        sys.exit(f"error: no run (config.json and eval.csv) under {' '.join(args.roots)}")
    os.makedirs(args.out, exist_ok=True)
    for runs in groups.values():
        for path, _, _ in runs:
            target = os.path.join(args.out, "runs", os.path.basename(path))
            os.makedirs(target, exist_ok=True)
            for name in ["config.json", "eval.csv"]:
                shutil.copyfile(os.path.join(path, name), os.path.join(target, name))
            if os.path.exists(os.path.join(path, "model.pt")):  # finished: the marker a later session reads
                with open(os.path.join(target, "eval.csv"), "rb") as f:  # and checks (plot.verify_marker)
                    marker = {"sha256": {"eval.csv": hashlib.sha256(f.read()).hexdigest()}}
                with open(os.path.join(target, "FINISHED"), "w") as f:
                    json.dump(marker, f, indent=2)
    head = "| runs | seeds | " + " | ".join(f"at {a // 1000}k" for a in args.at) + " | last 3 evaluations |"
    lines = [head, "|" + "---|" * (3 + len(args.at))]
    for name in sorted(groups):
        runs = groups[name]
        cells = []
        for frame in args.at:
            values = np.array([at(s, r, frame) for _, s, r in runs])
            values = values[np.isfinite(values)]
            cells.append(f"{values.mean():.0f} ± {values.std():.0f} (n={len(values)})" if len(values) else "-")
        tails = np.array([r[-3:].mean() for _, _, r in runs])
        lines.append(f"| {name} | {len(runs)} | " + " | ".join(cells) + f" | {tails.mean():.0f} ± {tails.std():.0f} |")
    with open(os.path.join(args.out, "check.md"), "w") as f:
        f.write(
            "\n".join(lines) + "\n\nmean ± std over seeds (population std); each evaluation: 10 episodes of the "
            "deterministic policy. Under the authors' protocol an evaluation sits at the first epoch end at or "
            "after the frame (episode ends).\n"
        )
    print("\n".join(lines))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    # SPP-TD3 blue, TD3 orange (the paper's colours); single switches each their own; authors solid, paper dashed
    others = iter(f"C{i}" for i in range(2, 10))
    colours = {
        name: "C1" if name.endswith(" TD3") else "C0" if name.endswith("SPP-TD3") else next(others, "k")
        for name in sorted(groups)
    }
    for name in sorted(groups):
        runs = groups[name]
        grid = np.unique(np.concatenate([s for _, s, _ in runs]))
        grid = grid[grid <= min(s[-1] for _, s, _ in runs)]  # where every seed has a curve
        curves = np.array([np.interp(grid, s, r, right=np.nan) for _, s, r in runs])
        mean, std = np.nanmean(curves, 0), np.nanstd(curves, 0)
        style = "-" if name.startswith("authors") else "--"
        ax.plot(grid, mean, style, color=colours[name], label=f"{name} ({len(runs)})")
        if len(runs) > 1:
            ax.fill_between(grid, mean - std, mean + std, color=colours[name], alpha=0.15)
    ax.set_xlabel("env steps (paper) / frames after pre-training (authors)")
    ax.set_ylabel("evaluation return")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=2)
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "check.png"), dpi=120)


if __name__ == "__main__":
    main()
