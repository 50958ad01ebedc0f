#!/usr/bin/python3
"""Dump a fitted scikit-learn GaussianMixture to an ilvs model file (docs/model_export.md).

The mixture must be over the 12-D joint vector (eps, rho), eps first, with full covariances,
fitted on the standardized training set that `ilvs-export training-set` writes; the scaling and
the metadata come from the sidecar JSON written beside it.

As a library (run with Debian's /usr/bin/python3, which has python3-sklearn):

    from sklearn.mixture import GaussianMixture
    import numpy as np, sklearn_to_ilvs
    data = np.loadtxt("train.csv", delimiter=",", skiprows=1)
    gmm = GaussianMixture(n_components=11, covariance_type="full").fit(data)
    sklearn_to_ilvs.dump(gmm, "train.csv.scaling.json", "model.json")

As a command, on a pickled mixture:

    sklearn_to_ilvs.py --gmm gmm.pkl --scaling train.csv.scaling.json -o model.json

Then `ilvs-export check model.json` and `ilvs-export compile model.json -o tables.hpp`.
"""

import argparse
import json
import pickle
import sys

JOINT_DIM = 12


def model_document(gmm, scaling_sidecar, model_version=1):
    """The ilvs model file (a dict) for a fitted GaussianMixture and the training-set sidecar."""
    if getattr(gmm, "covariance_type", None) != "full":
        raise ValueError("only covariance_type='full' mixtures can be exported")
    if not hasattr(gmm, "weights_"):
        raise ValueError("the mixture is not fitted")
    means = gmm.means_.tolist()
    if any(len(m) != JOINT_DIM for m in means):
        raise ValueError(f"the mixture must be {JOINT_DIM}-D (eps then rho), got {len(means[0])}-D")
    training = dict(scaling_sidecar.get("training", {}))
    training.update({"trained_with": "scikit-learn GaussianMixture",
                     "components": int(gmm.n_components),
                     "reg_covar": float(gmm.reg_covar),
                     "converged": bool(gmm.converged_),
                     "iterations": int(gmm.n_iter_)})
    return {
        "format": "ilvs-gmm",
        "format_version": 1,
        "model_version": int(model_version),
        "covariance_type": "full",
        "n_components": int(gmm.n_components),
        "weights": gmm.weights_.tolist(),
        "means": means,
        "covariances": gmm.covariances_.tolist(),
        "scaling": scaling_sidecar["scaling"],
        "metadata": scaling_sidecar["metadata"],
        "training": training,
    }


def dump(gmm, scaling_path, output_path, model_version=1):
    with open(scaling_path, encoding="utf-8") as f:
        sidecar = json.load(f)
    document = model_document(gmm, sidecar, model_version)
    with open(output_path, "w", encoding="utf-8") as f:
        json.dump(document, f, indent=1)
        f.write("\n")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--gmm", required=True, help="pickled, fitted sklearn.mixture.GaussianMixture")
    parser.add_argument("--scaling", required=True, help="sidecar JSON from `ilvs-export training-set`")
    parser.add_argument("-o", "--output", required=True, help="model file to write")
    parser.add_argument("--model-version", type=int, default=1)
    args = parser.parse_args()
    with open(args.gmm, "rb") as f:
        gmm = pickle.load(f)
    try:
        dump(gmm, args.scaling, args.output, args.model_version)
    except (ValueError, KeyError) as error:
        sys.exit(f"sklearn_to_ilvs: {error}")
    print(f"wrote {args.output} (K = {gmm.n_components})")


if __name__ == "__main__":
    main()
