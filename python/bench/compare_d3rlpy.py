"""The engine's behaviour cloning against d3rlpy's BC and IQL, on one dataset, flown side by side.

All three policies are trained on the same `engine dataset` folder and flown from the same
fresh starts in deadstick's own VectorEnv (the dataset's scenario and group, environment
seeds SEED..SEED+N-1: starts that no demonstration used). The engine's policy is read from its
safetensors file and run in numpy (its 2 x 256 ReLU MLP with the stored standardisation); the
d3rlpy models are trained here with its standard recipe (batch 256, a standard observation
scaler, a min-max action scaler, its default 2 x 256 encoder), the way
`d3rlpy.algos.BCConfig` / `IQLConfig` documents it.

Setup (README "Offline learning"): a venv with torch, `pip install ./python "minari[arrow]==0.5.4"`,
then `pip install --no-deps d3rlpy==2.8.1` plus its light dependencies (d3rlpy pins gymnasium
1.0.0; --no-deps keeps gymnasium 1.x). scripts/compare-d3rlpy.sh does all of it.

    python python/bench/compare_d3rlpy.py --datasets datasets --name default \
        --models models/default --out runs/d3rlpy
"""
from __future__ import annotations

import argparse
import json
import os
import struct
import time
import warnings

import numpy as np


def log(*a):
    print(*a, flush=True)


# ----------------------------------------------------------------------------- the engine's BC
def load_safetensors(path: str) -> dict[str, np.ndarray]:
    """The f32 tensors of a safetensors file (header: u64 length, JSON; then raw data)."""
    with open(path, "rb") as f:
        raw = f.read()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    out = {}
    for name, info in header.items():
        if name == "__metadata__":
            continue
        assert info["dtype"] == "F32", (name, info["dtype"])
        a, b = info["data_offsets"]
        out[name] = np.frombuffer(raw[8 + n + a : 8 + n + b], np.float32).reshape(info["shape"])
    return out


class EnginePolicy:
    """`models/<dir>/policy.*` in numpy: standardise, ReLU MLP (members averaged), de-standardise,
    times the bank limit, clipped: what `plugins/learned` computes for BC."""

    def __init__(self, model_dir: str):
        meta = json.load(open(os.path.join(model_dir, "policy.json")))
        t = load_safetensors(os.path.join(model_dir, "policy.safetensors"))
        self.layers = []
        for m in range(meta["net"]["ensemble"]):
            ls, l = [], 0
            while f"m{m}.l{l}.weight" in t:
                ls.append((t[f"m{m}.l{l}.weight"].astype(np.float64), t[f"m{m}.l{l}.bias"].astype(np.float64)))
                l += 1
            self.layers.append(ls)
        self.in_mean = np.array(meta["input"]["mean"])
        self.in_std = np.array(meta["input"]["std"])
        self.out_mean = np.array(meta["output"]["mean"])
        self.out_std = np.array(meta["output"]["std"])
        self.scale = meta["action_scale"]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = (obs.astype(np.float64) - self.in_mean) / self.in_std
        ys = []
        for ls in self.layers:
            h = x
            for i, (w, b) in enumerate(ls):
                h = h @ w.T + b
                if i + 1 < len(ls):
                    h = np.maximum(h, 0.0)
            ys.append(h)
        y = np.mean(ys, axis=0) * self.out_std + self.out_mean
        return np.clip(y * self.scale, -self.scale, self.scale).astype(np.float32)


# ----------------------------------------------------------------------------- evaluation
def evaluate(scenario: str, group: str, policy, n: int, seed: int):
    """First episode of each of `n` vector envs (seeds seed..seed+n-1): success rate, outcomes."""
    import deadstick

    env = deadstick.VectorEnv(scenario, group=group, num_envs=n, seed=seed)
    obs, _ = env.reset(seed=seed)
    done = np.zeros(n, bool)
    success = np.zeros(n, bool)
    outcomes: dict[str, int] = {}
    while not done.all():
        a = np.asarray(policy(obs), dtype=np.float32).reshape(n, 1)
        obs, _, term, trunc, info = env.step(a)
        ended = (term | trunc) & ~done
        for i in np.flatnonzero(ended):
            success[i] = bool(info["success"][i])
            o = str(info["outcome"][i])
            outcomes[o] = outcomes.get(o, 0) + 1
        done |= term | trunc
    return success, dict(sorted(outcomes.items()))


def wilson(k: int, n: int, z: float = 1.96):
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return c - h, c + h


# ----------------------------------------------------------------------------- d3rlpy
def mdp_dataset(data_dir: str):
    """d3rlpy's MDPDataset from minari, trimmed by hand: Minari holds T + 1 observations for T
    actions, and d3rlpy's own `get_minari` joins them untrimmed (shifting every episode)."""
    import d3rlpy
    import minari

    ds = minari.MinariDataset(data_dir)
    obs, act, rew, term, tout = [], [], [], [], []
    for ep in ds.iterate_episodes():
        obs.append(ep.observations[:-1])
        act.append(ep.actions)
        rew.append(ep.rewards.astype(np.float32))
        term.append(ep.terminations.astype(np.float32))
        tout.append(ep.truncations.astype(np.float32))
    return d3rlpy.dataset.MDPDataset(
        observations=np.concatenate(obs).astype(np.float32),
        actions=np.concatenate(act).astype(np.float32),
        rewards=np.concatenate(rew),
        terminals=np.concatenate(term),
        timeouts=np.concatenate(tout),
        action_space=d3rlpy.ActionSpace.CONTINUOUS,
    )


def train_d3rlpy(name: str, mdp, steps: int, out: str, seed: int):
    import d3rlpy

    d3rlpy.seed(seed)
    scalers = dict(
        observation_scaler=d3rlpy.preprocessing.StandardObservationScaler(),
        action_scaler=d3rlpy.preprocessing.MinMaxActionScaler(),
    )
    cfg = (d3rlpy.algos.BCConfig(batch_size=256, **scalers) if name == "BC"
           else d3rlpy.algos.IQLConfig(**scalers))
    algo = cfg.create(device="cpu:0")
    t = time.perf_counter()
    algo.fit(mdp, n_steps=steps, n_steps_per_epoch=min(1000, steps), experiment_name=name,
             with_timestamp=False, show_progress=False, save_interval=10**9,
             logger_adapter=d3rlpy.logging.FileAdapterFactory(root_dir=f"{out}/d3rlpy_logs"))
    return algo, time.perf_counter() - t


def main():
    warnings.filterwarnings("ignore", message=".*Gym has been unmaintained.*")
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--datasets", required=True, help="the --out folder of engine dataset")
    ap.add_argument("--name", default="default", help="dataset name (deadstick/<name>-v0)")
    ap.add_argument("--models", required=True, help="the engine's model folder (policy.*)")
    ap.add_argument("--group", default="mcts", help="the scenario group the dataset was made from")
    ap.add_argument("--out", required=True, help="folder for logs and results.json")
    ap.add_argument("--steps", type=int, default=20_000, help="d3rlpy training steps per algorithm")
    ap.add_argument("--eval-n", type=int, default=500)
    ap.add_argument("--eval-seed", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip-iql", action="store_true")
    args = ap.parse_args()
    import logging

    import structlog
    import torch

    # d3rlpy logs every step of its set-up and every epoch at info level; keep the
    # comparison's output readable.
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))

    torch.set_num_threads(2)
    ds_dir = os.path.join(os.path.abspath(args.datasets), "deadstick", f"{args.name}-v0")
    data, scenario = os.path.join(ds_dir, "data"), os.path.join(ds_dir, "scenario.ron")
    os.makedirs(args.out, exist_ok=True)
    results = {"dataset": ds_dir, "starts": args.eval_n, "eval_seed": args.eval_seed}

    def report(name, success, outcomes, **extra):
        k, n = int(success.sum()), len(success)
        lo, hi = wilson(k, n)
        log(f"{name:<12} {k:>4}/{n} = {100 * k / n:5.1f}%  (Wilson 95%: {100 * lo:.1f}–{100 * hi:.1f}%)  {outcomes}")
        results[name] = dict(success=k / n, k=k, n=n, wilson=[lo, hi], outcomes=outcomes, **extra)
        return success

    s_engine, o = evaluate(scenario, args.group, EnginePolicy(args.models), args.eval_n, args.eval_seed)
    report("engine BC", s_engine, o, models=os.path.abspath(args.models))
    mdp = mdp_dataset(data)
    for name in ["BC"] + ([] if args.skip_iql else ["IQL"]):
        algo, secs = train_d3rlpy(name, mdp, args.steps, args.out, args.seed)
        s, o = evaluate(scenario, args.group, algo.predict, args.eval_n, args.eval_seed)
        report(f"d3rlpy {name}", s, o, train_s=secs, steps=args.steps)
        # Paired on the same starts: the engine's BC minus this one, with a normal interval.
        d = s_engine.astype(float) - s.astype(float)
        half = 1.96 * d.std(ddof=1) / np.sqrt(len(d))
        log(f"{'':<12} engine BC − d3rlpy {name}: {100 * d.mean():+.1f} points (95%: ±{100 * half:.1f})")
        results[f"engine_minus_d3rlpy_{name}"] = dict(mean=d.mean(), half_width=half)
    path = os.path.join(args.out, "results.json")
    with open(path + ".tmp", "w") as f:
        json.dump(results, f, indent=1)
    os.replace(path + ".tmp", path)
    log(f"results in {path}")


if __name__ == "__main__":
    main()
