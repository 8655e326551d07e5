"""Trains a PPO policy (Stable-Baselines3) on the engine's vector environment and reports its
success rate on fresh starts.

    pip install ./python stable-baselines3
    python python/examples/train_ppo.py --timesteps 2000000 --envs 64

Stable-Baselines3 has its own vector-environment interface; ``SB3VectorEnv`` below adapts
``deadstick.VectorEnv`` (in Gymnasium's same-step auto-reset mode, whose ``final_obs`` is what
SB3 calls ``terminal_observation``) without copying the simulation into Python.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

import deadstick


class SB3VectorEnv(VecEnv):
    """``deadstick.VectorEnv`` as a Stable-Baselines3 ``VecEnv``."""

    def __init__(self, env: deadstick.VectorEnv, seed: int = 0):
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self.env = env
        self._seed = seed
        self._actions = None

    def reset(self):
        obs, _ = self.env.reset(seed=self._seed)
        return obs

    def step_async(self, actions):
        self._actions = np.ascontiguousarray(actions, dtype=np.float32)

    def step_wait(self):
        obs, rew, term, trunc, info = self.env.step(self._actions)
        dones = term | trunc
        infos = [{} for _ in range(self.num_envs)]
        if "final_obs" in info:
            final = info["final_info"]
            for i in np.flatnonzero(info["_final_obs"]):
                infos[i]["terminal_observation"] = info["final_obs"][i]
                infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
                infos[i]["success"] = bool(final["success"][i])
                infos[i]["outcome"] = final["outcome"][i]
        return obs, rew.astype(np.float32), dones, infos

    def close(self):
        pass

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.env, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name, value, indices=None):
        setattr(self.env, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        raise NotImplementedError("the environments share one engine world")

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._get_indices(indices))


def success_rate(model, norm: VecNormalize, episodes: int, seed: int) -> tuple[float, dict]:
    """Flies `episodes` fresh starts with the deterministic policy; returns the success rate
    and the outcome counts."""
    env = deadstick.VectorEnv(num_envs=episodes, seed=seed, autoreset_mode="disabled")
    obs, _ = env.reset(seed=seed)
    done = np.zeros(episodes, bool)
    outcomes: dict[str, int] = {}
    success = 0
    while not done.all():
        act, _ = model.predict(norm.normalize_obs(obs), deterministic=True)
        obs, _, term, trunc, info = env.step(act.astype(np.float32))
        for i in np.flatnonzero(info.get("_outcome", np.zeros(episodes, bool)) & ~done):
            outcomes[info["outcome"][i]] = outcomes.get(info["outcome"][i], 0) + 1
            success += bool(info["success"][i])
        done |= term | trunc
    return success / episodes, outcomes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=None, help="scenario RON (default: built-in gym.ron)")
    ap.add_argument("--timesteps", type=int, default=2_000_000)
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--reward", default="shaped", choices=["sparse", "success", "shaped"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eval-episodes", type=int, default=500)
    ap.add_argument("--out", default="ppo_deadstick")
    args = ap.parse_args()

    env = deadstick.VectorEnv(args.scenario, num_envs=args.envs, seed=args.seed,
                              autoreset_mode="same_step", reward=args.reward)
    venv = VecNormalize(VecMonitor(SB3VectorEnv(env, seed=args.seed)), gamma=0.999)
    model = PPO("MlpPolicy", venv, n_steps=256, batch_size=4096, gamma=0.999,
                learning_rate=3e-4, ent_coef=0.0, seed=args.seed, verbose=1)
    t = time.perf_counter()
    model.learn(total_timesteps=args.timesteps)
    print(f"trained {args.timesteps} steps in {time.perf_counter() - t:.0f} s")
    model.save(args.out)
    venv.save(args.out + ".vecnormalize.pkl")
    rate, outcomes = success_rate(model, venv, args.eval_episodes, seed=10_000 + args.seed)
    print(f"success rate on {args.eval_episodes} fresh starts: {rate:.1%}; outcomes {outcomes}")


if __name__ == "__main__":
    main()
