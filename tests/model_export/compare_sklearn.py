#!/usr/bin/env python3
"""fitGmm() (through ilvs-gmm-fit) against scikit-learn's GaussianMixture on the same data.

For each case both fit with the same K, tol, reg_covar, n_init, max_iter and seed
(random_state); the test FAILS unless ours reaches sklearn's final mean log-likelihood within
1 % of |sklearn|. Data: plain Gaussian mixtures and trajectory-like data (points along smooth
curves with small noise, 12-D, standardized — what the real training data looks like).
Run with Debian's Python (CMake: ILVS_DEBIAN_PYTHON); a missing numpy/sklearn is a failure.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

# (name, data kind, samples, dim, true components / data seed, K, n_init, seed)
CASES = [
    ("mixture 3000x6 K=5", "mixture", 3000, 6, 5, 5, 2, 0),
    ("mixture 4000x12 K=8", "mixture", 4000, 12, 8, 8, 1, 1),
    ("trajectory 5000x12 K=11", "trajectory", 5000, 12, 2024, 11, 3, 0),
    ("trajectory 3000x12 K=6", "trajectory", 3000, 12, 7, 6, 3, 1),
    ("trajectory 2500x12 K=9", "trajectory", 2500, 12, 11, 9, 2, 2),
]
TOL = 1e-3
REG_COVAR = 1e-6
MAX_ITER = 100
RELATIVE_MARGIN = 0.01


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--tool", required=True, help="path of ilvs-gmm-fit")
    p.add_argument("--reference", required=True, help="path of model_export/bench/gmm_reference.py")
    a = p.parse_args()

    sys.path.insert(0, os.path.dirname(os.path.abspath(a.reference)))
    try:
        import gmm_reference as ref
    except ImportError as e:
        print(f"FAIL: cannot import numpy / scikit-learn with {sys.executable}: {e}\n"
              "install python3-numpy and python3-sklearn (toolchain/install-deps.sh)", file=sys.stderr)
        return 1

    failures = []
    print(f"{'case':26} {'n_init':>6} {'ours mean_ll':>14} {'sklearn mean_ll':>16} {'diff':>10} "
          f"{'ours s':>8} {'sklearn s':>9}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, kind, n, dim, data_arg, k, n_init, seed in CASES:
            if kind == "mixture":
                x = ref.mixture_data(n, dim, data_arg, seed=100 + seed)
            else:
                x = ref.trajectory_data(n, dim, seed=data_arg)
            csv = os.path.join(tmp, "data.csv")
            ref.write_csv(csv, x)
            run = subprocess.run([a.tool, csv, "-k", str(k), "--seed", str(seed), "--restarts", str(n_init),
                                  "--tol", repr(TOL), "--reg-covar", repr(REG_COVAR), "--max-iter", str(MAX_ITER)],
                                 capture_output=True, text=True)
            if run.returncode != 0:
                failures.append(f"{name}: ilvs-gmm-fit failed: {run.stderr.strip()}")
                continue
            ours = json.loads(run.stdout)
            theirs = ref.fit_sklearn(x, k, n_init, seed, TOL, REG_COVAR, MAX_ITER)
            ll, ll_ref = ours["mean_log_likelihood"], theirs["mean_log_likelihood"]
            print(f"{name:26} {n_init:6d} {ll:14.6f} {ll_ref:16.6f} {ll - ll_ref:+10.6f} "
                  f"{ours['seconds']:8.3f} {theirs['seconds']:9.3f}", flush=True)
            if not ll >= ll_ref - RELATIVE_MARGIN * abs(ll_ref):
                failures.append(f"{name}: ours {ll:.6f} < sklearn {ll_ref:.6f} - {RELATIVE_MARGIN:.0%} of |sklearn|")
    for f in failures:
        print("FAIL:", f, file=sys.stderr)
    if not failures:
        print(f"OK: all {len(CASES)} cases within {RELATIVE_MARGIN:.0%} of sklearn or better")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
