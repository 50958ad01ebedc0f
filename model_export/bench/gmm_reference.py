#!/usr/bin/env python3
"""Reference side of the fitGmm() comparisons: test data and scikit-learn's GaussianMixture.

Imported by tests/model_export/compare_sklearn.py; run as `gmm_reference.py bench ...` by
bench-export, which writes the data to CSV, times sklearn's fit() here and prints JSON lines.
Needs numpy and scikit-learn (Debian's python3-numpy, python3-sklearn); fails if they are missing.
"""
import argparse
import json
import sys
import time

import numpy as np
from sklearn.mixture import GaussianMixture


def standardize(x):
    """Zero mean, unit (population) variance per column, as the training set is before fitting."""
    return (x - x.mean(axis=0)) / x.std(axis=0)


def trajectory_data(samples, dim=12, demos=8, seed=0):
    """Points along a few smooth curves with small noise, like the demonstrations.

    Each demonstration is a converging servo run: a feature error e(t) ∈ R^(dim/2) decaying from a
    random start, bent by a slow sinusoidal coupling, and a velocity v(t) ≈ −λ e(t) plus its own
    smooth term; samples are taken at random times along the demonstrations, then standardized.
    """
    rng = np.random.default_rng(seed)
    half = dim // 2
    per_demo = np.full(demos, samples // demos)
    per_demo[: samples % demos] += 1
    rows = []
    for count in per_demo:
        e0 = rng.normal(size=half)
        gain = rng.uniform(1.5, 4.0)
        bend = rng.normal(scale=0.4, size=(3, half))
        phase = rng.uniform(0, 2 * np.pi, size=(3, 1))
        t = np.sort(rng.uniform(0.0, 1.5, size=count))[:, None]
        decay = np.exp(-gain * t)
        wiggle = sum(np.sin((m + 1) * np.pi * t / 1.5 + phase[m]) * bend[m] for m in range(3))
        error = decay * (e0 + 0.5 * wiggle)
        velocity = -gain * error + 0.3 * decay * np.cos(np.pi * t) * bend[0]
        x = np.hstack([error, velocity] + ([t] if dim % 2 else []))  # odd dim: time as the last column
        rows.append(x + rng.normal(scale=0.01, size=x.shape))
    return standardize(np.vstack(rows)[rng.permutation(samples)])


def mixture_data(samples, dim, components, seed=0):
    """A plain Gaussian mixture with well-separated means and random full covariances, standardized."""
    rng = np.random.default_rng(seed)
    weights = rng.dirichlet(np.full(components, 5.0))
    labels = rng.choice(components, size=samples, p=weights)
    means = rng.normal(scale=3.0, size=(components, dim))
    x = np.empty((samples, dim))
    for k in range(components):
        a = rng.normal(size=(dim, dim)) / np.sqrt(dim)
        cov = a @ a.T + 0.1 * np.eye(dim)
        idx = labels == k
        x[idx] = rng.multivariate_normal(means[k], cov, size=idx.sum())
    return standardize(x)


def fit_sklearn(x, components, n_init, seed, tol, reg_covar, max_iter):
    """Times GaussianMixture.fit() only; reg_covar is scaled like fitGmm's relative floor."""
    absolute_reg = reg_covar * float(x.var(axis=0).mean())
    gm = GaussianMixture(n_components=components, covariance_type="full", reg_covar=absolute_reg, tol=tol,
                         n_init=n_init, max_iter=max_iter, random_state=seed)
    start = time.perf_counter()
    gm.fit(x)
    seconds = time.perf_counter() - start
    return {"mean_log_likelihood": float(gm.score(x)), "seconds": seconds, "iterations": int(gm.n_iter_),
            "converged": bool(gm.converged_)}


def blas_description():
    """Which BLAS numpy runs on: the libraries mapped into this process, and threadpoolctl's view."""
    loaded = set()
    try:
        with open("/proc/self/maps") as maps:
            for line in maps:
                path = line.split()[-1]
                name = path.rsplit("/", 1)[-1]
                if name.startswith("lib") and ("blas" in name or "lapack" in name or "mkl" in name):
                    loaded.add(path)
    except OSError:
        pass
    parts = ["libraries: " + (", ".join(sorted(loaded)) or "none found")]
    try:
        from threadpoolctl import threadpool_info
        for pool in threadpool_info():
            parts.append(f"{pool.get('internal_api')} {pool.get('version')} ({pool.get('user_api')}, "
                         f"{pool.get('num_threads')} threads)")
    except ImportError:
        parts.append("threadpoolctl not available")
    return "; ".join(parts)


def write_csv(path, x):
    np.savetxt(path, x, delimiter=",", fmt="%.17g")


def bench(argv):
    p = argparse.ArgumentParser(prog="gmm_reference.py bench")
    p.add_argument("--csv", required=True, help="where to write the data for our side")
    p.add_argument("--samples", type=int, default=5000)
    p.add_argument("--dim", type=int, default=12)
    p.add_argument("--components", type=int, default=11)
    p.add_argument("--n-init", type=int, nargs="+", default=[1, 3])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--data-seed", type=int, default=2024)
    p.add_argument("--tol", type=float, default=1e-3)
    p.add_argument("--reg-covar", type=float, default=1e-6)
    p.add_argument("--max-iter", type=int, default=100)
    a = p.parse_args(argv)
    x = trajectory_data(a.samples, a.dim, seed=a.data_seed)
    write_csv(a.csv, x)
    print(json.dumps({"blas": blas_description(), "sklearn": __import__("sklearn").__version__,
                      "numpy": np.__version__}), flush=True)
    for n_init in a.n_init:
        r = fit_sklearn(x, a.components, n_init, a.seed, a.tol, a.reg_covar, a.max_iter)
        r["n_init"] = n_init
        print(json.dumps(r), flush=True)


if __name__ == "__main__":
    if len(sys.argv) < 2 or sys.argv[1] != "bench":
        sys.exit("usage: gmm_reference.py bench --csv FILE [options]")
    bench(sys.argv[2:])
