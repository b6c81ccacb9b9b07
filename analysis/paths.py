"""Figure 5c/5d: the planned path (the targets z_t) against the actual path of evaluation episodes, in (x, y).

    python spp_td3.py --env AntPush-v0 --save-eval-trajectories --run-dir runs/ap1
    python analysis/paths.py runs/ap1                       # the last evaluation, every episode
    python analysis/paths.py runs/ap1 --step 500000 --episodes 0 3 --out ap1.png

A run with --save-eval-trajectories writes, per evaluation at env step N, trajectories/step_{N:09d}.npz: `obs`
(s_t of every step of every evaluation episode), `next_obs` (s_{t+1}), `targets` (the plan z_t made at s_t, for
s_{t+1}, raw state units, for the planned dims `target_dims`; NaN in a vanilla run) and `episode` (each row's
episode). The actual path is s_0, s_1, ..., s_T (blue dashed), the planned path z_0, ..., z_{T-1} (orange),
each z_t drawn where it aims, beside s_{t+1}. The (x, y) dims are the env's `position_dims` (declared on its
unwrapped env; AntPush-v0: the torso's, obs 0 and 1) or --position-dims. For AntPush the maze walls, the
block where it starts (its position is not observed, so where it went is unknown) and the goal are drawn.
"""

from __future__ import annotations

import glob
import json
import os
import re
import sys
import warnings
from dataclasses import dataclass
from typing import Annotated, Optional

import numpy as np
import tyro

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:  # run as `python analysis/paths.py`: envs/ is one level up
    sys.path.insert(0, ROOT)

from analysis import fail, parse_cli  # noqa: E402

FIELDS = ("obs", "next_obs", "targets", "target_dims", "episode")
STEP_FILE = re.compile(r"step_(\d+)\.npz$")


@dataclass
class Args:
    """Planned (z_t) and actual (s_t) paths in the plane of evaluation episodes saved with --save-eval-trajectories."""

    run: tyro.conf.Positional[Annotated[str, tyro.conf.arg(metavar="RUN")]]
    """a run directory (its trajectories/ and config.json), or one trajectories/step_*.npz file"""
    step: Optional[int] = None
    """the evaluation's env step; default: the last one saved"""
    episodes: tuple[int, ...] = ()
    """episodes of that evaluation to draw, one panel each; default: all"""
    position_dims: Optional[tuple[int, int]] = None
    """observation dims of x and y; default: the env's position_dims"""
    out: Optional[str] = None
    """the PNG; default: RUN/paths_step_{N:09d}.png (next to the .npz when one is given)"""
    maze: bool = True
    """draw AntPush's walls, block and goal; --no-maze fits the view to the paths (an ant that hardly moves)"""


# ----------------------------------------------------------------------------- input
def trajectory_file(run: str, step: Optional[int]) -> tuple[str, Optional[str]]:
    """The .npz to draw and the run directory (None for a file outside one)."""
    if os.path.isfile(run):
        if step is not None:
            fail(f"--step {step} with a file {run}: give the run directory instead")
        run_dir = os.path.dirname(os.path.dirname(os.path.abspath(run)))
        return run, run_dir if os.path.isfile(os.path.join(run_dir, "config.json")) else None
    if not os.path.isdir(run):
        fail(f"{run}: no such run directory or file")
    saved = {
        int(STEP_FILE.search(p).group(1)): p
        for p in glob.glob(os.path.join(run, "trajectories", "step_*.npz"))
        if STEP_FILE.search(p)
    }
    if not saved:
        fail(f"{run} has no trajectories/step_*.npz (train with --save-eval-trajectories)")
    if step is None:
        return saved[max(saved)], run
    if step not in saved:
        steps = sorted(saved)
        shown = " ".join(map(str, steps[:8])) + (" ..." if len(steps) > 8 else "")
        fail(f"--step {step}: no evaluation saved at that step in {run} (saved: {shown})")
    return saved[step], run


def read_trajectory(path: str) -> dict[str, np.ndarray]:
    try:
        with np.load(path) as data:
            missing = [name for name in FIELDS if name not in data]
            if missing:
                fail(f"{path} lacks {', '.join(missing)} (not a --save-eval-trajectories file)")
            t = {name: data[name] for name in FIELDS}
    except (OSError, ValueError, EOFError) as error:
        fail(f"{path} is unreadable ({type(error).__name__}: {error})")
    rows = len(t["obs"])
    shapes_ok = (
        t["obs"].ndim == 2
        and t["next_obs"].shape == t["obs"].shape
        and t["episode"].shape == (rows,)
        and t["target_dims"].ndim == 1
        and t["targets"].shape == (rows, len(t["target_dims"]))
    )
    if not shapes_ok or rows == 0:
        shapes = ", ".join(f"{name} {t[name].shape}" for name in FIELDS)
        fail(f"{path}: arrays do not fit together or are empty ({shapes})")
    return t


def read_env_id(run_dir: Optional[str]) -> Optional[str]:
    if run_dir is None:
        return None
    try:
        with open(os.path.join(run_dir, "config.json")) as f:
            return json.load(f)["args"]["env"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def make_env(env_id: Optional[str]):
    """The run's env, unwrapped, for its position_dims and its maze; None where it cannot be made."""
    if env_id is None:
        return None
    import gymnasium as gym

    import envs  # noqa: F401  (registers AntPush-v0 and the safety tasks)

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            env = gym.make(env_id).unwrapped
            env.reset(seed=0)  # places the bodies where an episode starts
        return env
    except Exception as error:  # an id or its module gone since the run: the plot can do without the env
        first_line = (str(error).splitlines() or [""])[0]
        print(f"cannot make env {env_id!r} ({type(error).__name__}: {first_line}): drawn without it")
        return None


def position_dims(given: Optional[tuple[int, int]], env, env_id: Optional[str], obs_dim: int) -> tuple[int, int]:
    dims = given if given is not None else getattr(env, "position_dims", None)
    if dims is None:
        where = f"env {env_id}" if env is not None else "the run's env (unknown or not makeable here)"
        fail(f"{where} declares no position_dims on its unwrapped env; give --position-dims I J")
    dims = tuple(int(d) for d in dims)
    if len(dims) != 2 or not all(0 <= d < obs_dim for d in dims):
        fail(f"position dims {dims}: need two observation dims in 0..{obs_dim - 1}")
    return dims


def planned_columns(t: dict[str, np.ndarray], dims: tuple[int, int]) -> Optional[list[int]]:
    """Columns of `targets` holding the position dims, or None (with the reason printed) where there is no plan."""
    planned = [int(d) for d in t["target_dims"]]
    missing = [d for d in dims if d not in planned]
    if missing:
        print(
            f"obs dim {' and '.join(map(str, missing))} not among the planned dims (target_dims {planned}): "
            f"the planned path cannot be drawn"
        )
        return None
    columns = [planned.index(d) for d in dims]
    if np.isnan(t["targets"][:, columns]).all():
        print("the run plans nothing (a vanilla run: its targets are NaN): only the actual path is drawn")
        return None
    return columns


# ----------------------------------------------------------------------------- drawing
@dataclass
class Episode:
    index: int
    actual: np.ndarray  # (T + 1, 2): s_0 .. s_T
    planned: Optional[np.ndarray]  # (T, 2): z_0 .. z_{T-1}, z_t the plan for s_{t+1}

    def plan_error(self) -> Optional[float]:
        """Mean distance in the plane between each plan and the state it aimed at."""
        if self.planned is None:
            return None
        return float(np.nanmean(np.linalg.norm(self.planned - self.actual[1:], axis=1)))


def episodes(
    t: dict[str, np.ndarray], dims: tuple[int, int], columns: Optional[list[int]], chosen: tuple[int, ...]
) -> list[Episode]:
    present = sorted(set(t["episode"].tolist()))
    missing = [e for e in chosen if e not in present]
    if missing:
        fail(f"--episodes {' '.join(map(str, missing))}: not in this evaluation (episodes {present[0]}..{present[-1]})")
    result = []
    for e in chosen or present:
        rows = t["episode"] == e
        actual = np.vstack([t["obs"][rows][:, dims], t["next_obs"][rows][-1:, dims]])
        planned = None if columns is None else t["targets"][rows][:, columns].astype(np.float64)
        result.append(Episode(e, actual, planned))
    return result


def draw_antpush(axis, env) -> None:
    """Walls (grey), the block where it starts (red outline) and the goal's success disc (green)."""
    from matplotlib.patches import Circle, Rectangle

    model, data = env.model, env.data
    for g in range(model.ngeom):
        name = model.geom(g).name
        if name.startswith("wall") or name == "block_geom":
            (x, y), (hx, hy) = data.geom_xpos[g][:2], model.geom_size[g][:2]
            block = name == "block_geom"
            axis.add_patch(
                Rectangle(
                    (x - hx, y - hy),
                    2 * hx,
                    2 * hy,
                    facecolor="none" if block else "0.6",
                    edgecolor="tab:red" if block else "0.6",
                    linestyle="--" if block else "-",
                    label="block at the start" if block else None,
                    zorder=0,
                )
            )
    goal = model.site("goal")
    axis.add_patch(Circle(goal.pos[:2], goal.size[0], color="tab:green", alpha=0.25, label="goal", zorder=0))


def is_antpush(env) -> bool:
    from envs.antpush import AntPushEnv

    return isinstance(env, AntPushEnv)


def plot(path: str, title: str, eps: list[Episode], maze, dims: tuple[int, int]) -> None:
    """One panel per episode; `maze` the AntPush env whose walls to draw, or None."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = min(len(eps), 5)
    rows = -(-len(eps) // columns)
    figure, axes = plt.subplots(
        rows, columns, figsize=(4 * columns, 4 * rows + 0.4), squeeze=False, layout="constrained"
    )
    for axis, ep in zip(axes.flat, eps):
        if maze is not None:
            draw_antpush(axis, maze)
        axis.plot(*ep.actual.T, "--", color="tab:blue", lw=1.2, label="actual s_t")
        if ep.planned is not None:
            axis.plot(*ep.planned.T, "-", color="tab:orange", lw=1.0, label="planned z_t")
        axis.plot(*ep.actual[0], "o", color="black", ms=4, label="start")
        axis.plot(*ep.actual[-1], "x", color="black", ms=6, label="end")
        error = ep.plan_error()
        detail = f", mean |z_t - s_t+1| {error:.2f}" if error is not None else ""
        axis.set_title(f"episode {ep.index}: {len(ep.actual) - 1} steps{detail}", fontsize=9)
        axis.set_xlabel(f"obs[{dims[0]}] (x)")
        axis.set_ylabel(f"obs[{dims[1]}] (y)")
        axis.set_aspect("equal", adjustable="datalim")
        axis.autoscale_view()
    for axis in axes.flat[len(eps) :]:
        axis.set_axis_off()
    handles, labels = axes.flat[0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=8)
    figure.suptitle(title, fontsize=11)
    figure.savefig(path, dpi=110)
    plt.close(figure)


# ----------------------------------------------------------------------------- main
def main(argv: Optional[list[str]] = None) -> str:
    args = parse_cli(Args, sys.argv[1:] if argv is None else argv, __doc__)
    path, run_dir = trajectory_file(args.run, args.step)
    t = read_trajectory(path)
    match = STEP_FILE.search(path)
    step = int(match.group(1)) if match else None
    env_id = read_env_id(run_dir)
    env = make_env(env_id)
    dims = position_dims(args.position_dims, env, env_id, t["obs"].shape[1])
    columns = planned_columns(t, dims)
    eps = episodes(t, dims, columns, args.episodes)
    default_dir = run_dir if run_dir is not None and not os.path.isfile(args.run) else os.path.dirname(path)
    out = args.out or os.path.join(
        default_dir,
        f"paths_step_{step:09d}.png"
        if step is not None
        else os.path.basename(path).removesuffix(".npz") + "_paths.png",
    )
    if not os.path.isdir(os.path.dirname(os.path.abspath(out))):
        fail(f"--out {out}: its directory does not exist")
    where = f" at env step {step}" if step is not None else ""
    maze = env if args.maze and env is not None and is_antpush(env) else None
    plot(out, f"{env_id or 'unknown env'}: evaluation{where}, planned vs actual path", eps, maze, dims)
    for ep in eps:
        error = ep.plan_error()
        print(
            f"episode {ep.index}: {len(ep.actual) - 1} steps, from ({ep.actual[0][0]:.2f}, {ep.actual[0][1]:.2f}) "
            f"to ({ep.actual[-1][0]:.2f}, {ep.actual[-1][1]:.2f})"
            + (f", mean distance of z_t to s_t+1 in the plane {error:.3f}" if error is not None else "")
        )
    print(f"wrote {out}")
    return out


if __name__ == "__main__":
    main()
