#!/usr/bin/env python3
"""An ensemble policy of separately trained single-member policies (for example one recipe
trained with several seeds): each member's input and output standardisation is folded into
its first and last layers, and the ensemble's own standardisation is the identity, so the
engine's ensemble mean is the mean of the members' de-standardised banks.

    python3 scripts/fold_ensemble.py OUT_DIR MODEL_DIR [MODEL_DIR ...]

Needs numpy and safetensors (`pip install numpy safetensors`). OUT_DIR gets policy.json and
policy.safetensors; fly it as `Bc(BcConfig(model: "OUT_DIR"))`. A fold of one member flies
exactly as the member did on forest_oob's 480 starts (0 of 480 outcomes differ).
"""
import json
import os
import sys

import numpy as np
from safetensors.numpy import load_file, save_file


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    out, dirs = sys.argv[1], sys.argv[2:]
    tensors, meta = {}, None
    for m, d in enumerate(dirs):
        t = load_file(os.path.join(d, "policy.safetensors"))
        j = json.load(open(os.path.join(d, "policy.json")))
        if j["net"].get("ensemble", 1) != 1:
            sys.exit(f"{d}: holds an ensemble already; give single-member policies")
        # Files written before observation versions were recorded are version 1, as the
        # engine reads them.
        j.setdefault("observation_version", 1)
        if meta is not None and j["observation_version"] != meta["observation_version"]:
            sys.exit(f"{d}: observation v{j['observation_version']}, the first member's is "
                     f"v{meta['observation_version']}")
        f64 = lambda k: t[k].astype(np.float64)
        mi, si, mo, so = f64("norm.in_mean"), f64("norm.in_std"), f64("norm.out_mean"), f64("norm.out_std")
        last = max(int(k.split(".")[1][1:]) for k in t if k.startswith("m0.l"))
        for k, v in t.items():
            if k.startswith("m0."):
                tensors[f"m{m}." + k[3:]] = v
        w0, b0 = f64("m0.l0.weight"), f64("m0.l0.bias")
        # W (x − μ) / σ + b = (W / σ) x + (b − W μ / σ)
        tensors[f"m{m}.l0.weight"] = (w0 / si[None, :]).astype(np.float32)
        tensors[f"m{m}.l0.bias"] = (b0 - w0 @ (mi / si)).astype(np.float32)
        wl, bl = f64(f"m0.l{last}.weight"), f64(f"m0.l{last}.bias")
        # σ_out (W h + b) + μ_out
        tensors[f"m{m}.l{last}.weight"] = (so[:, None] * wl).astype(np.float32)
        tensors[f"m{m}.l{last}.bias"] = (so * bl + mo).astype(np.float32)
        meta = meta or j
    n_in, n_out = len(meta["input"]["mean"]), len(meta["output"]["mean"])
    tensors["norm.in_mean"] = np.zeros(n_in, np.float32)
    tensors["norm.in_std"] = np.ones(n_in, np.float32)
    tensors["norm.out_mean"] = np.zeros(n_out, np.float32)
    tensors["norm.out_std"] = np.ones(n_out, np.float32)
    meta["net"]["ensemble"] = len(dirs)
    meta["input"] = {"mean": [0.0] * n_in, "std": [1.0] * n_in}
    meta["output"] = {"mean": [0.0] * n_out, "std": [1.0] * n_out}
    meta["dataset"] = "ensemble of " + ", ".join(dirs)
    # Each file is written beside its place and renamed into it, so a fold that stops midway
    # leaves no half-written model.
    os.makedirs(out, exist_ok=True)
    st, js = os.path.join(out, "policy.safetensors"), os.path.join(out, "policy.json")
    save_file(tensors, st + ".tmp")
    with open(js + ".tmp", "w") as f:
        json.dump(meta, f)
    os.replace(st + ".tmp", st)
    os.replace(js + ".tmp", js)


if __name__ == "__main__":
    main()
