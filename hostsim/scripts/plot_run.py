#!/usr/bin/python3
"""Figures like the paper's from an ilvs-sim run log (and optionally the demonstrations).

  plot_run.py RUN.csv [--demos DEMOS.csv] -o PREFIX

writes PREFIX_features.png (feature trajectories in the image plane: demonstrations dotted black,
execution solid blue, demonstration starts as red dots and ends as red crosses, desired features
green) and PREFIX_error.png (each corner's image error and their mean against time).
Run with Debian's /usr/bin/python3 (python3-matplotlib, python3-numpy).
"""

import argparse
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def read_commented_csv(path):
    """Metadata from '# key: values' lines, then a header row and numeric rows."""
    meta, header, rows = {}, None, []
    with open(path, encoding="utf-8") as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            if line.startswith("#"):
                if ":" in line:
                    key, value = line[1:].split(":", 1)
                    meta[key.strip()] = value.strip()
                continue
            if header is None:
                header = line.split(",")
                continue
            rows.append([float(x) for x in line.split(",")])
    if header is None or not rows:
        sys.exit(f"plot_run: {path}: no data")
    data = np.array(rows)
    return meta, {name: data[:, i] for i, name in enumerate(header)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("log")
    parser.add_argument("--demos")
    parser.add_argument("-o", "--output", required=True, help="prefix of the PNG files")
    parser.add_argument("--title", default="")
    args = parser.parse_args()

    meta, run = read_commented_csv(args.log)
    desired = np.array([float(x) for x in meta["desired_px"].split()])
    width, height = (int(float(x)) for x in meta["image_px"].split())

    fig, ax = plt.subplots(figsize=(7, 4.2))
    if args.demos:
        demo_meta, demos = read_commented_csv(args.demos)
        demo_desired = np.array([float(x) for x in demo_meta["desired_px"].split()])
        for d in np.unique(demos["demo"]):
            rows = demos["demo"] == d
            for c in range(4):
                u = demos[f"e{2 * c}_px"][rows] + demo_desired[2 * c]
                v = demos[f"e{2 * c + 1}_px"][rows] + demo_desired[2 * c + 1]
                ax.plot(u, v, ":", color="black", linewidth=1)
                ax.plot(u[0], v[0], "o", color="red", markersize=4)
                ax.plot(u[-1], v[-1], "x", color="red", markersize=6)
    seen = run["visible"] > 0.5
    for c in range(4):
        ax.plot(run[f"u{c}_px"][seen], run[f"v{c}_px"][seen], "-", color="tab:blue", linewidth=1.2,
                label="execution" if c == 0 else None)
        ax.plot(desired[2 * c], desired[2 * c + 1], "s", color="green", markersize=6,
                label="desired" if c == 0 else None)
    ax.set_xlim(0, width)
    ax.set_ylim(height, 0)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.set_title(args.title or "feature trajectories in the image plane")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(f"{args.output}_features.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 3.2))
    t = run["time_s"]
    corner_errors = np.array([np.hypot(run[f"e{2 * c}_px"], run[f"e{2 * c + 1}_px"]) for c in range(4)])
    corner_errors[:, ~seen] = np.nan  # out of view: nothing measured
    for c in range(4):
        ax.plot(t, corner_errors[c], color="tab:blue", linewidth=0.8, label="corners" if c == 0 else None)
    ax.plot(t, corner_errors.mean(axis=0), color="black", linewidth=1.4, label="mean")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("image error [px]")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(args.title or "image error")
    fig.tight_layout()
    fig.savefig(f"{args.output}_error.png", dpi=110)
    plt.close(fig)
    print(f"wrote {args.output}_features.png and {args.output}_error.png")


if __name__ == "__main__":
    main()
