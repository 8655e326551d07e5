"""deadstick: Gymnasium environments for engine-out forced landings.

The simulation is the deadstick engine itself (a Rust extension, ``deadstick._core``): one
engine world holds every environment of a :class:`VectorEnv`, each an aircraft trial.

>>> import deadstick, numpy as np
>>> envs = deadstick.VectorEnv(num_envs=1024, seed=0)      # scenarios/gym.ron built in
>>> obs, info = envs.reset(seed=0)
>>> obs, rew, term, trunc, info = envs.step(np.zeros((1024, 1), np.float32))

``gymnasium.make("deadstick/ForcedLanding-v0", scenario=...)`` gives the single environment
and ``gymnasium.make_vec("deadstick/ForcedLanding-v0", num_envs=N,
vectorization_mode="vector_entry_point")`` the engine's vector one.
"""

from deadstick._core import OBS_DIM
from deadstick.envs import ENV_ID, OBS_LAYOUT, ForcedLandingEnv, VectorEnv, register_envs

__all__ = ["ENV_ID", "OBS_DIM", "OBS_LAYOUT", "ForcedLandingEnv", "VectorEnv", "register_envs"]
__version__ = "0.1.0"

register_envs()
