"""Read the authors' published learning curves off their images, at given x values.

The authors' repository (github MIMUW-RL/spp-rl at 939f56b) ships its figures as images under `plots/`, not as
numbers. This reads a curve's value at an x by pixels: the white gridlines of the plot area calibrate both axes
(x gridlines every 0.5M steps from 0; y gridlines every `step` from `top`, the tick labels of each image, given
below), and a curve is the pixels within a colour distance of its line colour (seaborn's deep palette: blue,
orange, green). At each x it prints the median value of the line's pixels in a window of +-`window` columns
(+-0.024M steps at the default 4 px, where 0.1M is 17 px), and their range, which is the reading's precision:
the line is jagged (one point per 10k steps) and 1.5 px wide, one pixel is 16 (Ant DDPG), 24 (Ant TD3) or 0.26
(DoggoGoal) return units. Where two curves overlap, the one drawn later hides the other: widen --tolerance. The
legend's swatches lie inside the plot area: at 0.1M-0.3M a curve's range can reach up to its swatch (the SAC curves'
maxima near 90 on DoggoGoal and DoggoButton, 60 on DoggoColumns, 18 on CarPush); the median is the line's. An x past
an image's axis (Humanoid's TD3 image ends at 2M, its SAC image at 1M) reads "n/a".

    git clone https://github.com/MIMUW-RL/spp-rl && git -C spp-rl checkout 939f56b
    python benchmarks/read_published_curves.py --plots spp-rl/plots --at 0.1 0.2 0.3 1.0 2.0 2.9
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

import numpy as np
import tyro

# each image: its y axis's top gridline value and the step between gridlines (its tick labels), its curves (their
# legends' names: "vanilla TD3", "SPP with Lagrangian opt" is SPP-TD3 on Humanoid), and its x gridlines' step in M
# steps (0.5 but where the axis is shorter)
FIGURES = {
    "Ant-v3_DDPG": (3000, 1000, {"blue": "SPP-DDPG", "orange": "DDPG"}, 0.5),
    "Ant-v3_TD3": (5000, 1000, {"blue": "SPP-TD3", "orange": "TD3", "green": "D3G"}, 0.5),
    "Ant-v3_SAC": (6000, 2000, {"blue": "SPP-SAC", "orange": "SAC"}, 0.5),
    "Humanoid-v3_DDPG": (3000, 500, {"blue": "SPP-DDPG", "orange": "DDPG"}, 0.5),
    "Humanoid-v3_TD3": (6000, 1000, {"blue": "SPP-TD3", "orange": "TD3", "green": "D3G"}, 0.25),
    "Humanoid-v3_SAC": (5000, 1000, {"blue": "SPP-SAC", "orange": "SAC"}, 0.2),
    "DoggoGoal": (80, 20, {"blue": "SPP-TD3", "orange": "TD3", "green": "SAC"}, 0.5),
    "DoggoButton": (100, 20, {"blue": "SPP-TD3", "orange": "TD3", "green": "SAC"}, 0.5),
    "DoggoColumns": (60, 10, {"blue": "SPP-TD3", "orange": "TD3", "green": "SAC"}, 0.5),
    "CarPush": (10, 10, {"blue": "SPP-TD3", "orange": "TD3", "green": "SAC"}, 0.5),
}
# plots/spprl.jpg is the method's diagram, no curve. Of the paper's figures the images hold Figs. 3 and 4 only: none
# of AntPush (Fig. 5a), the shadow agent (6), the ablations (7) or the buffer study (8), nor of SPP-SAC on the
# safety tasks or D3G there (results/README.md's map writes "n/a" for them)
COLOURS = {"blue": (76, 114, 176), "orange": (221, 132, 82), "green": (85, 168, 104)}
BACKGROUND = (234, 234, 242)  # seaborn's darkgrid


@dataclass
class Args:
    """Read the authors' published curves at given x values (millions of steps, as their x axes)."""

    plots: str
    """the plots/ folder of a checkout of github MIMUW-RL/spp-rl at 939f56b"""
    at: tuple[float, ...] = (0.1, 0.2, 0.3, 2.0, 2.9)
    """x values, in millions of steps"""
    figures: tuple[str, ...] = tuple(FIGURES)
    """which images (file names without .jpg)"""
    tolerance: int = 90
    """colour distance (sum of |RGB differences|) within which a pixel belongs to a line"""
    window: int = 4
    """columns on each side of an x that are read"""


def lines(mask: np.ndarray, axis: int) -> np.ndarray:
    """Centres of the runs of rows (axis=1) or columns (axis=0) that are mostly white: the gridlines."""
    index = np.where(mask.mean(axis=axis) > 0.25)[0]
    runs = np.split(index, np.where(np.diff(index) > 1)[0] + 1)
    return np.array([r.mean() for r in runs if len(r)])


def calibrate(image: np.ndarray, top_value: float, step: float, x_step: float = 0.5):
    """(x of a column, y of a row) maps of the plot area, and the area's bounds."""
    background = np.abs(image - np.array(BACKGROUND)).sum(2) < 12
    rows, cols = np.where(background.mean(1) > 0.3)[0], np.where(background.mean(0) > 0.3)[0]
    top, bottom, left, right = rows.min(), rows.max(), cols.min(), cols.max()
    white = image[top:bottom, left:right].min(2) > 248
    xs, ys = lines(white, 0) + left, lines(white, 1) + top
    # the smallest gap: a gridline hidden under a curve's band doubles a gap (Ant-v3_SAC hides two of its four)
    spacing_x, spacing_y = np.min(np.diff(xs)), np.min(np.diff(ys))
    kx = (xs - xs[0]) / spacing_x
    ky = (ys - ys[0]) / spacing_y
    on_x, on_y = np.abs(kx - kx.round()) < 0.1, np.abs(ky - ky.round()) < 0.1  # a hidden gridline leaves a gap
    if on_x.sum() < 3 or on_y.sum() < 3:
        raise ValueError("fewer than three gridlines found on an axis")
    fit_x = np.polyfit(xs[on_x], kx[on_x].round() * x_step, 1)
    fit_y = np.polyfit(ys[on_y], top_value - ky[on_y].round() * step, 1)
    return fit_x, fit_y, (top, bottom, left, right)


def read(
    path: str, top_value: float, step: float, colours: dict, at, tolerance: int, window: int, x_step: float = 0.5
) -> dict:
    from PIL import Image

    image = np.asarray(Image.open(path).convert("RGB")).astype(int)
    fit_x, fit_y, (top, bottom, left, right) = calibrate(image, top_value, step, x_step)
    values = {}
    for colour, label in colours.items():
        line = np.abs(image - np.array(COLOURS[colour])).sum(2) < tolerance
        for x in at:
            column = int(round((x - fit_x[1]) / fit_x[0]))
            if not left <= column <= right:
                values[label, x] = False
                continue
            rows = np.where(line[top:bottom, column - window : column + window + 1])[0] + top
            values[label, x] = np.polyval(fit_y, rows) if len(rows) >= 3 else None
    return values


def main(argv: list[str]) -> None:
    args = tyro.cli(Args, args=argv)
    for name in args.figures:
        if name not in FIGURES:
            sys.exit(f"error: no calibration for {name!r}; choose from {', '.join(FIGURES)}")
        path = os.path.join(args.plots, f"{name}.jpg")
        if not os.path.exists(path):
            sys.exit(f"error: {path} does not exist (--plots: the plots/ folder of MIMUW-RL/spp-rl at 939f56b)")
        top_value, step, colours, x_step = FIGURES[name]
        values = read(path, top_value, step, colours, args.at, args.tolerance, args.window, x_step)
        print(f"\n{name}: median [min, max] of the line's pixels at each x (M steps)")
        print("| curve | " + " | ".join(f"{x}M" for x in args.at) + " |")
        print("|---|" + "---|" * len(args.at))
        for label in colours.values():
            cells = []
            for x in args.at:
                v = values[label, x]
                if v is False:  # past the image's x axis
                    cells.append("n/a")
                    continue
                cells.append("hidden" if v is None else f"{np.median(v):.0f} [{v.min():.0f}, {v.max():.0f}]")
            print(f"| {label} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1:])
