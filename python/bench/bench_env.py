"""Steps per second through Python against the engine's native step of the same world.

    python python/bench/bench_env.py [--sizes 1,64,1024] [--steps N] [--repeats R]

For each size, the same VectorEnv is stepped with the same fixed actions, alternately through
Python (``env.step``, the Gymnasium API, observations copied as Gymnasium does) and natively
(``env.native_seconds``: the same step loop driven from Rust, no Python in between). Prints the
medians of ``--repeats`` runs and their ratio.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import deadstick


def python_seconds(env: deadstick.VectorEnv, actions: np.ndarray, steps: int) -> float:
    step = env.step
    t = time.perf_counter()
    for _ in range(steps):
        step(actions)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1,64,1024")
    ap.add_argument("--steps", type=int, default=0, help="steps per run (default: by size)")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--scenario", default=None)
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    print(f"{'envs':>6} {'python steps/s':>16} {'native steps/s':>16} {'python/native':>14}"
          f" {'python env-steps/s':>19} {'native env-steps/s':>19}")
    for n in sizes:
        steps = args.steps or max(200, 400_000 // n)
        env = deadstick.VectorEnv(args.scenario, num_envs=n, seed=0)
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        lim = env.single_action_space.high[0]
        actions = rng.uniform(-lim, lim, size=(n, 1)).astype(np.float32)
        python_seconds(env, actions, steps // 4)  # warm-up
        py, nat = [], []
        for _ in range(args.repeats):
            py.append(python_seconds(env, actions, steps))
            nat.append(env.native_seconds(actions, steps))
        p, q = statistics.median(py), statistics.median(nat)
        print(f"{n:>6} {steps / p:>16,.0f} {steps / q:>16,.0f} {q / p:>14.2f}"
              f" {n * steps / p:>19,.0f} {n * steps / q:>19,.0f}")


if __name__ == "__main__":
    main()
