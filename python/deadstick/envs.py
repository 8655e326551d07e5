"""The Gymnasium classes over the engine's vector environment (``deadstick._core.Core``).

Observation: a float32 ``Box``. With ``observation=1`` (the default, the paper's) 9 entries
(``OBS_LAYOUT``): the state (x, y, z, theta) and the goal-relative features of the paper (dx,
dy to the goal, sin and cos of theta, previous bank). With ``observation=2`` the 80 egocentric
entries the general models read (``env.obs_layout``): range and bearing to the goal, height and
height margin, wind, previous bank, the target field's geometry, the map edges and an 8 x 8
terrain patch; a dataset of version 2 records it in its ``env_spec``. With ``camera=True`` (a scenario group with a ``camera``), a ``Dict`` of that ``state``
and the downward camera ``image`` (uint8, height x width x 3).

Action: a float32 ``Box`` of shape (1,), the bank angle in radians within the aircraft's bank
limit.

Reward: ``"sparse"`` (the paper's: 1 when the aircraft stops safely on the ground),
``"success"`` (1 only for a safe stop inside the target field) or ``"shaped"`` (sparse plus
the decrease of the distance to the goal per kilometre, a potential-based shaping).

Landing and crashing terminate an episode, and so does leaving the map or climbing above the
ceiling; the step limit (``max_episode_steps``, by default the scenario's ``limits.max_steps``)
truncates it. When an episode ends, ``info`` holds ``outcome`` (``"landed"``,
``"crash:tree"``, ``"crash:water"``, ``"crash:damage"``, ``"out_of_bounds"``,
``"timed_out"``), ``success``, ``distance_to_goal`` (m) and ``episode_steps``.
"""

from __future__ import annotations

from os import PathLike
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from deadstick import _core

ENV_ID = "deadstick/ForcedLanding-v0"

# The observation entries, in order (the engine's `dataset::OBS_LAYOUT`).
OBS_LAYOUT: tuple[str, ...] = tuple(_core.OBS_LAYOUT)

def _spaces(core: _core.Core) -> tuple[spaces.Space, spaces.Box]:
    lo, hi = core.obs_bounds
    state = spaces.Box(np.array(lo, np.float32), np.array(hi, np.float32), dtype=np.float32)
    if core.image_shape is not None:
        image = spaces.Box(0, 255, core.image_shape, dtype=np.uint8)
        obs: spaces.Space = spaces.Dict({"state": state, "image": image})
    else:
        obs = state
    lim = np.float32(core.bank_limit)
    action = spaces.Box(-lim, lim, shape=(1,), dtype=np.float32)
    return obs, action


def _path(scenario: str | PathLike | None) -> str | None:
    return None if scenario is None else str(scenario)


def _options(options: dict[str, Any] | None) -> tuple[Any, Any]:
    options = options or {}
    unknown = set(options) - {"starts", "start", "reset_mask"}
    if unknown:
        raise ValueError(
            f"unknown reset options {sorted(unknown)}: expected 'start' / 'starts' "
            "(x, y, z, theta rows) or 'reset_mask'"
        )
    starts = options.get("starts", options.get("start"))
    if starts is not None:
        starts = np.ascontiguousarray(starts, dtype=np.float32).reshape(-1, 4)
    mask = options.get("reset_mask")
    if mask is not None:
        mask = [bool(v) for v in np.asarray(mask).reshape(-1)]
        if not any(mask):
            raise ValueError("reset_mask selects no environment")
    return starts, mask


class VectorEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` forced-landing environments in one engine world.

    Args:
        scenario: a scenario RON file (``None``: the built-in ``scenarios/gym.ron``).
        num_envs: number of environments (aircraft).
        seed: environment ``i`` draws its starts from the stream of ``seed + i``, as
            Gymnasium seeds the copies of a vector environment.
        group: the scenario group whose map, goal, starts, aircraft and health to use
            (default: the first).
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (default), ``SAME_STEP`` (final
            observations in ``info["final_obs"]``) or ``DISABLED`` (reset with
            ``options={"reset_mask": mask}``).
        reward: ``"sparse"``, ``"success"`` or ``"shaped"``.
        max_episode_steps: step limit per episode (truncation).
        camera: add the group's camera frame to the observation (a ``Dict``).
        threads: engine worker threads.
        copy: return copies of the observation arrays (else the engine's own buffers, which
            the next step overwrites).
        observation: the observation version, 1 (the paper's 9 entries) or 2 (80 egocentric
            entries, ``obs_layout``).

    ``reset(options={"starts": rows})`` starts the environments at given (x, y, z, theta).
    """

    def __init__(
        self,
        scenario: str | PathLike | None = None,
        num_envs: int = 1,
        seed: int = 0,
        *,
        group: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        reward: str = "sparse",
        max_episode_steps: int | None = None,
        camera: bool = False,
        threads: int = 1,
        copy: bool = True,
        render_mode: str | None = None,
        observation: int = 1,
    ):
        if isinstance(autoreset_mode, AutoresetMode):
            autoreset_mode = autoreset_mode.value
        self._core = _core.Core(
            _path(scenario),
            num_envs,
            seed,
            group,
            str(autoreset_mode),
            reward,
            max_episode_steps,
            camera,
            threads,
            copy,
            observation,
        )
        self.num_envs = num_envs
        self.obs_layout: tuple[str, ...] = tuple(self._core.obs_layout)
        # The engine parsed the mode; its name is Gymnasium's enum value.
        self.metadata = {"autoreset_mode": AutoresetMode(self._core.autoreset_mode),
                         "render_modes": []}
        self.render_mode = render_mode
        self.single_observation_space, self.single_action_space = _spaces(self._core)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.max_episode_steps = self._core.max_episode_steps
        self.copy = copy

    @property
    def goal(self) -> tuple[float, float]:
        """The first environment's goal (x, y), m (every environment's with a fixed goal)."""
        return self._core.goal

    @property
    def goals(self) -> np.ndarray:
        """Every environment's current goal (x, y), m, shape ``(num_envs, 2)``: with a
        ``BestReachable`` goal, the aim point of the site each episode chose at its start."""
        return self._core.goals

    @property
    def sites(self) -> list[dict[str, Any] | None]:
        """Every environment's landing site (``touchdown``, ``course``, ``length_m``,
        ``field``, ``kind``, ``quality``; with ``BestReachable`` also ``reachable`` and
        ``margin_m`` from its start), or None where the goal has no strip."""
        return self._core.sites

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        """Resets the environments (those of ``options["reset_mask"]``); returns (obs, info)."""
        super().reset(seed=seed if isinstance(seed, int) or seed is None else None)
        starts, mask = _options(options)
        if starts is not None and len(starts) == 1 and self.num_envs > 1:
            # One start for every environment, as SyncVectorEnv passes options to each.
            starts = np.repeat(starts, self.num_envs, axis=0)
        return self._core.reset(seed, starts, mask)

    def step(self, actions):
        """Steps every environment; returns (obs, rewards, terminations, truncations, info)."""
        try:
            return self._core.step(actions)
        except TypeError:
            return self._core.step(np.ascontiguousarray(actions, dtype=np.float32))

    def native_seconds(self, actions, steps: int) -> float:
        """Seconds for ``steps`` steps with fixed ``actions`` driven from Rust (benchmarks)."""
        return self._core.run_native(np.ascontiguousarray(actions, dtype=np.float32), steps)


class ForcedLandingEnv(gymnasium.Env):
    """One forced-landing environment (``gymnasium.make("deadstick/ForcedLanding-v0")``).

    Takes the arguments of :class:`VectorEnv` but ``num_envs``, ``autoreset_mode`` and
    ``copy``. ``reset(seed=s)`` draws starts from the stream of ``s``, so
    ``SyncVectorEnv`` of these and a :class:`VectorEnv` with the same seed fly the same
    episodes. ``reset(options={"start": (x, y, z, theta)})`` starts at a given state; an
    environment never seeded draws its first seed from OS entropy.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(
        self,
        scenario: str | PathLike | None = None,
        *,
        group: str | None = None,
        reward: str = "sparse",
        max_episode_steps: int | None = None,
        camera: bool = False,
        render_mode: str | None = None,
        observation: int = 1,
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}: only 'rgb_array' is supported")
        if render_mode == "rgb_array" and not camera:
            raise ValueError("render_mode 'rgb_array' shows the camera frame: pass camera=True")
        self._core = _core.Core(
            _path(scenario), 1, 0, group, "disabled", reward, max_episode_steps, camera, 1, True,
            observation,
        )
        self.obs_layout: tuple[str, ...] = tuple(self._core.obs_layout)
        self.observation_space, self.action_space = _spaces(self._core)
        self.render_mode = render_mode
        self.max_episode_steps = self._core.max_episode_steps
        self._last_obs: Any = None
        self._seeded = False

    @property
    def goal(self) -> tuple[float, float]:
        """The goal (x, y), m: with a ``BestReachable`` goal, the aim point of the site the
        episode chose at its start."""
        return self._core.goal

    @property
    def site(self) -> dict[str, Any] | None:
        """The episode's landing site (see :attr:`VectorEnv.sites`), or None."""
        return self._core.sites[0]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Starts a new episode; returns (obs, info). The first reset without a seed seeds
        the start stream from ``self.np_random`` (OS entropy), as Gymnasium environments do;
        later ones continue the stream."""
        super().reset(seed=seed)
        if seed is None and not self._seeded:
            seed = int(self.np_random.integers(0, 2**63 - 1))
        self._seeded = True
        starts, mask = _options(options)
        if mask is not None:
            raise ValueError("reset_mask is for vector environments")
        obs, info = self._core.reset(seed, starts, None)
        if isinstance(obs, dict):
            obs = {k: v[0] for k, v in obs.items()}
        else:
            obs = obs[0]
        self._last_obs = obs
        return obs, info

    def step(self, action):
        """One step; returns (obs, reward, terminated, truncated, info)."""
        try:
            out = self._core.step_single(action)
        except TypeError:
            out = self._core.step_single(np.ascontiguousarray(action, dtype=np.float32))
        self._last_obs = out[0]
        return out

    def render(self):
        """The camera frame of the current state (``render_mode="rgb_array"``)."""
        if self.render_mode != "rgb_array":
            return None
        return None if self._last_obs is None else self._last_obs["image"]


def register_envs() -> None:
    """Registers ``deadstick/ForcedLanding-v0`` with Gymnasium (done on import)."""
    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="deadstick.envs:ForcedLandingEnv",
        vector_entry_point="deadstick.envs:VectorEnv",
        # The built-in scenario's step limit (the environment also truncates there itself);
        # a dataset's env_spec carries its own scenario's limit.
        max_episode_steps=1000,
        disable_env_checker=False,
    )
