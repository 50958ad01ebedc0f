#!/usr/bin/python3
"""A sensor sweep's figure (ilvs-experiments, experiment 7): error against a level, per belt speed.

  plot_sweep.py SWEEP.csv -o FIGURE.png [--xlabel TEXT] [--title TEXT] [--logx]

SWEEP.csv has the columns controller, speed_mps, level, median_px (inf: failed), failed, starts.
One panel per belt speed, the steady-state error on a log scale, every controller a line; a failed
point (the median start lost the tag) is a cross in the shaded band at the top of its panel, a
row per controller.
Run with Debian's /usr/bin/python3 (python3-matplotlib).
"""

import argparse
import csv
import math
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.ticker import NullLocator  # noqa: E402


def read_sweep(path):
    """{controller: {speed: [(level, median_px)]}} in the file's order, and the speeds."""
    data, speeds = {}, []
    with open(path, encoding="utf-8", newline="") as f:
        for row in csv.DictReader(f):
            speed = float(row["speed_mps"])
            if speed not in speeds:
                speeds.append(speed)
            data.setdefault(row["controller"], {}).setdefault(speed, []).append(
                (float(row["level"]), float(row["median_px"])))
    if not data:
        sys.exit(f"plot_sweep: {path}: no data")
    return data, speeds


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("csv")
    parser.add_argument("-o", "--output", required=True, help="the PNG to write")
    parser.add_argument("--xlabel", default="level")
    parser.add_argument("--title", default="")
    parser.add_argument("--logx", action="store_true", help="a log-scale level axis")
    args = parser.parse_args()

    data, speeds = read_sweep(args.csv)
    finite = [e for per_speed in data.values() for points in per_speed.values() for _, e in points if math.isfinite(e)]
    low, high = (min(finite), max(finite)) if finite else (0.1, 10.0)
    # Shared limits, so that the panels compare. Above the data a shaded band holds the failed
    # points, one row of crosses per controller, so that no controller's crosses hide another's.
    bottom, band_low, top = low / 1.6, high * 1.8, high * 60.0
    rows = len(data)
    row_top, row_bottom = top / 1.35, band_low * 1.35
    band_row = [row_top / (row_top / row_bottom) ** (i / max(rows - 1, 1)) for i in range(rows)]
    fig, axes = plt.subplots(1, len(speeds), figsize=(4.2 * len(speeds), 4.8), sharey=True, squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    handles = []
    for index, (controller, per_speed) in enumerate(data.items()):
        colour = colours[index % len(colours)]
        handles.append(Line2D([], [], color=colour, marker="o", label=controller))
        for ax, speed in zip(axes[0], speeds):
            points = per_speed.get(speed, [])
            levels = [x for x, _ in points]
            errors = [e if math.isfinite(e) else math.nan for _, e in points]  # a failed point breaks the line
            ax.plot(levels, errors, color=colour, marker="o", markersize=4)
            failed = [x for x, e in points if not math.isfinite(e)]
            if failed:
                ax.plot(failed, [band_row[index]] * len(failed), color=colour, marker="x", markersize=7,
                        markeredgewidth=2, linestyle="none")
    for ax, speed in zip(axes[0], speeds):
        ax.set_yscale("log")
        if args.logx:
            ax.set_xscale("log")
        ax.set_ylim(bottom, top)
        ax.axhspan(band_low, top, color="0.92", zorder=0)
        ax.text(0.01, 0.985, "failed", transform=ax.transAxes, va="top", ha="left", fontsize=8, color="0.4")
        ax.set_title(f"belt {speed:.2f} m/s")
        ax.set_xlabel(args.xlabel)
        ax.grid(True, which="both", alpha=0.3)
        levels = sorted({x for per_speed in data.values() for x, _ in per_speed.get(speed, [])})
        ax.set_xticks(levels)
        ax.set_xticklabels([f"{x:g}" for x in levels])
        ax.xaxis.set_minor_locator(NullLocator())  # the levels alone: a log axis labels its minor ticks too
    axes[0][0].set_ylabel("steady-state error, median over starts [px]")
    handles.append(Line2D([], [], color="black", marker="x", markersize=7, markeredgewidth=2, linestyle="none",
                          label="failed (the median start lost the tag)"))
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 4), frameon=False)
    if args.title:
        fig.suptitle(args.title)
    rows = math.ceil(len(handles) / 4)
    fig.tight_layout(rect=(0, 0.07 * rows, 1, 1))
    fig.savefig(args.output, dpi=110)


if __name__ == "__main__":
    main()
