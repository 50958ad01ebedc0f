"""A model trained with scikit-learn goes through sklearn_to_ilvs.py, ilvs-export check and compile,
and ilvs reads exactly the mixture scikit-learn fitted: the mean log-likelihood ilvs computes on
the demonstrations equals GaussianMixture.score() on the same standardized training set.

usage: sklearn_export_roundtrip.py ILVS_DEMO ILVS_EXPORT SCRIPTS_DIR WORK_DIR
"""

import os
import re
import subprocess
import sys

try:
    import numpy as np
    from sklearn.mixture import GaussianMixture
except ImportError as error:  # a missing peer is a failure, not a skip
    sys.exit(f"FAIL: scikit-learn/numpy not importable by {sys.executable}: {error}")

ilvs_demo, ilvs_export, scripts_dir, work = sys.argv[1:5]
sys.path.insert(0, scripts_dir)
import sklearn_to_ilvs  # noqa: E402

os.makedirs(work, exist_ok=True)
demos = os.path.join(work, "demos.csv")
train = os.path.join(work, "train.csv")
model = os.path.join(work, "sklearn_model.json")
header = os.path.join(work, "sklearn_model.hpp")


def run(*command):
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        sys.exit(f"FAIL: {' '.join(command)}\n{result.stdout}{result.stderr}")
    return result.stdout


run(ilvs_demo, "record-demos", demos, "--duration", "6")
run(ilvs_export, "training-set", demos, "-o", train)
data = np.loadtxt(train, delimiter=",", skiprows=1)
gmm = GaussianMixture(n_components=3, covariance_type="full", random_state=0).fit(data)
sklearn_to_ilvs.dump(gmm, train + ".scaling.json", model)

checked = run(ilvs_export, "check", model, "--demos", demos)
match = re.search(r"mean log-likelihood (\S+)", checked)
if not match:
    sys.exit(f"FAIL: no log-likelihood in: {checked}")
ours = float(match.group(1))
theirs = float(gmm.score(data))
print(f"mean log-likelihood: ilvs {ours:.10g}, scikit-learn {theirs:.10g}")
if abs(ours - theirs) > 1e-6 * max(1.0, abs(theirs)):
    sys.exit("FAIL: ilvs does not read the mixture scikit-learn fitted")
run(ilvs_export, "compile", model, "-o", header, "--name", "sklearn_model")
if "kComponents = 3" not in open(header, encoding="utf-8").read():
    sys.exit("FAIL: the compiled header does not hold 3 components")

# A mixture ilvs cannot take is refused with a message, not exported.
diag = GaussianMixture(n_components=2, covariance_type="diag", random_state=0).fit(data)
try:
    sklearn_to_ilvs.model_document(diag, {"scaling": {}, "metadata": {}})
    sys.exit("FAIL: a diagonal-covariance mixture was exported")
except ValueError as error:
    print(f"refused as expected: {error}")
print("1 passed, 0 failed")
