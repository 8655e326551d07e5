"""The Python package against Gymnasium's own tools and the engine (run by scripts/test.sh).

    DEADSTICK_ENGINE=target/release/engine pytest python/tests
"""

from __future__ import annotations

import os
import subprocess
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env, data_equivalence
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import deadstick

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"


def random_actions(rng: np.random.Generator, n: int, lim: float) -> np.ndarray:
    return rng.uniform(-lim, lim, size=(n, 1)).astype(np.float32)


# --- the single environment ---------------------------------------------------------------


def test_check_env_passes_without_warnings():
    env = gymnasium.make(deadstick.ENV_ID)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert [str(w.message) for w in caught] == []


def test_check_env_with_camera_and_shaped_reward():
    env = gymnasium.make(deadstick.ENV_ID, group="camera", camera=True, reward="shaped",
                         render_mode="rgb_array")
    assert isinstance(env.observation_space, gymnasium.spaces.Dict)
    assert env.observation_space["image"].shape == (64, 64, 3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []
    obs, _ = env.reset(seed=3)
    frame = env.render()
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 0, "the camera sees terrain, not a blank frame"
    assert data_equivalence(frame, obs["image"])


def test_seeded_reset_gives_the_same_first_observation_twice():
    env = gymnasium.make(deadstick.ENV_ID)
    a, _ = env.reset(seed=42)
    b, _ = env.reset(seed=42)
    c, _ = env.reset(seed=43)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert env.observation_space.contains(a)
    # Never seeded: the first start comes from OS entropy, as in Gymnasium's environments.
    u = [gymnasium.make(deadstick.ENV_ID).reset()[0] for _ in range(2)]
    assert not np.array_equal(u[0], u[1])


def test_episode_ends_with_an_outcome_and_the_sparse_reward():
    env = gymnasium.make(deadstick.ENV_ID)
    env.reset(seed=0)
    total, info, steps = 0.0, {}, 0
    terminated = truncated = False
    while not (terminated or truncated):
        # Turn steadily: the aircraft circles down inside the map and lands somewhere.
        obs, r, terminated, truncated, info = env.step(np.array([0.2], np.float32))
        total += r
        steps += 1
        assert env.observation_space.contains(obs), obs
    assert info["outcome"] in ("landed", "crash:tree", "crash:water", "crash:damage")
    assert info["episode_steps"] == steps
    assert total == (1.0 if info["outcome"] == "landed" else 0.0)


def fly(env, seed):
    """One episode at a steady 0.2 rad bank; returns (steps, last terminated, last truncated)."""
    env.reset(seed=seed)
    steps, term, trunc = 0, False, False
    while not (term or trunc):
        _, _, term, trunc, _ = env.step(np.array([0.2], np.float32))
        steps += 1
    return steps, term, trunc


def test_the_engines_step_limit_truncates():
    # The engine's own limit (not Gymnasium's TimeLimit wrapper, which `make` would add).
    env = deadstick.ForcedLandingEnv(max_episode_steps=5)
    assert fly(env, 0) == (5, False, True)
    # An episode that ends in the very step of the limit is truncated too, as TimeLimit does.
    steps, term, trunc = fly(deadstick.ForcedLandingEnv(), 0)
    assert term and not trunc
    assert fly(deadstick.ForcedLandingEnv(max_episode_steps=steps), 0) == (steps, True, True)


def test_shaped_reward_telescopes_to_distance_gained():
    env = gymnasium.make(deadstick.ENV_ID, reward="shaped")
    obs, _ = env.reset(seed=5)
    d0 = np.hypot(obs[4], obs[5])
    total, done = 0.0, False
    while not done:
        obs, r, term, trunc, info = env.step(np.array([0.2], np.float32))
        total += r
        done = term or trunc
    sparse = 1.0 if info["outcome"] == "landed" else 0.0
    assert total == pytest.approx(sparse + (d0 - info["distance_to_goal"]) / 1000.0, abs=1e-3)


def test_bad_input_is_refused_with_a_message():
    with pytest.raises(ValueError, match="no group `nope`.*agent, camera"):
        deadstick.VectorEnv(group="nope")
    with pytest.raises(ValueError, match="missing.ron"):
        deadstick.VectorEnv(SCENARIOS / "missing.ron")
    with pytest.raises(ValueError, match="has no `camera`"):
        deadstick.VectorEnv(camera=True)
    env = deadstick.VectorEnv(num_envs=3)
    with pytest.raises(ValueError, match="got 2 actions"):
        env.step(np.zeros(2, np.float32))
    bad = np.zeros(3, np.float32)
    bad[1] = np.nan
    with pytest.raises(ValueError, match=r"actions\[1\] is NaN"):
        env.step(bad)
    with pytest.raises(ValueError, match=r"starts\[0\]"):
        env.reset(options={"starts": np.array([[-5.0, 10.0, 500.0, 0.0]] * 3)})
    # Lists and float64 arrays are converted.
    env.step([0.1, 0.0, -0.1])
    env.step(np.zeros((3, 1)))


def test_an_unknown_matrix_kernel_choice_is_refused(monkeypatch):
    monkeypatch.setenv("DEADSTICK_MATMUL", "avx9000")
    with pytest.raises(ValueError, match='DEADSTICK_MATMUL="avx9000"'):
        deadstick.VectorEnv()
    monkeypatch.setenv("DEADSTICK_MATMUL", "native")
    deadstick.VectorEnv()


def test_engine_buffers_passed_back_as_actions_do_not_alias():
    # With copy=False the caller holds the engine's own buffers; feeding a view of them back
    # as actions must behave as a copy would.
    env = deadstick.VectorEnv(num_envs=2, copy=False)
    obs, _ = env.reset(seed=0)
    obs[0, 0], obs[0, 1] = 0.1, -0.1
    out, *_ = env.step(obs.reshape(-1)[:2])
    ref = deadstick.VectorEnv(num_envs=2)
    ref.reset(seed=0)
    want, *_ = ref.step(np.array([0.1, -0.1], np.float32))
    assert np.array_equal(out, want)
    assert np.allclose(out[:, 8], [0.1, -0.1])


def test_actions_of_environments_being_reset_are_ignored():
    env = deadstick.VectorEnv(num_envs=2, max_episode_steps=2)
    env.reset(seed=0)
    for _ in range(2):
        env.step(np.zeros(2, np.float32))
    # Both are reset in this step (next-step mode): their NaN actions are not used.
    obs, rew, term, trunc, _ = env.step(np.full(2, np.nan, np.float32))
    assert not (term | trunc).any() and np.isfinite(obs).all()


# --- the vector environment -----------------------------------------------------------------


def run_pair(mode: AutoresetMode, n: int, steps: int, max_steps: int | None, seed: int):
    """Steps our VectorEnv and Gymnasium's SyncVectorEnv of single environments side by side
    and checks that every result is identical."""
    kw = {} if max_steps is None else {"max_episode_steps": max_steps}
    ours = deadstick.VectorEnv(num_envs=n, autoreset_mode=mode, **kw)
    ref = SyncVectorEnv([lambda: deadstick.ForcedLandingEnv(**kw) for _ in range(n)],
                        autoreset_mode=mode)
    assert ours.single_observation_space == ref.single_observation_space
    assert ours.single_action_space == ref.single_action_space
    assert ours.observation_space == ref.observation_space
    a, ai = ours.reset(seed=seed)
    b, bi = ref.reset(seed=seed)
    assert data_equivalence((a, ai), (b, bi))
    rng = np.random.default_rng(seed)
    lim = float(ours.single_action_space.high[0])
    ends = 0
    for t in range(steps):
        act = random_actions(rng, n, lim) * 0.3
        x = ours.step(act)
        y = ref.step(act)
        assert data_equivalence(x, y), f"step {t}: {x} != {y}"
        assert ours.observation_space.contains(x[0])
        ends += int(np.sum(x[2] | x[3]))
    return ends


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_env_equals_gymnasiums_sync_vector_env(mode):
    ends = run_pair(mode, n=6, steps=260, max_steps=None, seed=11)
    assert ends >= 6, "the run covers auto-resets"
    ends = run_pair(mode, n=4, steps=60, max_steps=17, seed=3)
    assert ends >= 8, "truncations covered"


def test_vector_env_metadata_and_spaces():
    env = gymnasium.make_vec(deadstick.ENV_ID, num_envs=8, vectorization_mode="vector_entry_point")
    assert isinstance(env.unwrapped, deadstick.VectorEnv)
    assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert env.observation_space.shape == (8, deadstick.OBS_DIM)
    assert env.action_space.shape == (8, 1)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert info == {}
    acts = env.action_space.sample()
    obs2, rew, term, trunc, info = env.step(acts)
    assert rew.shape == (8,) and term.dtype == np.bool_ and trunc.dtype == np.bool_
    # Returned arrays are copies: the next step does not change them.
    kept = obs2.copy()
    env.step(acts)
    assert np.array_equal(kept, obs2)


def test_vector_seeded_reset_is_deterministic_and_per_env():
    env = deadstick.VectorEnv(num_envs=5)
    a, _ = env.reset(seed=7)
    b, _ = env.reset(seed=7)
    assert np.array_equal(a, b)
    single = deadstick.ForcedLandingEnv()
    for i in range(5):
        s, _ = single.reset(seed=7 + i)
        assert np.array_equal(s, a[i])
    c, _ = env.reset(seed=[7, 8, 9, 10, 11])
    assert np.array_equal(a, c)
    # None keeps an environment's stream going; one start row goes to every environment.
    d, _ = env.reset(seed=[7, None, 9, None, 11])
    assert np.array_equal(d[[0, 2, 4]], a[[0, 2, 4]]) and not np.array_equal(d[1], a[1])
    e, _ = env.reset(options={"start": [2000.0, 2000.0, 800.0, 0.5]})
    assert np.allclose(e[:, :3], [2000.0, 2000.0, 800.0]) and np.allclose(e[:, 3], 0.5)
    with pytest.raises(ValueError, match="selects no environment"):
        env.reset(options={"reset_mask": np.zeros(5, bool)})


ANYWHERE = """Scenario(
    name: "anywhere_env",
    seed: 1,
    maps: [MapSpec(name: "main", seed: 7)],
    goal: BestReachable(rank: Weighted(200.0)),
    groups: [
        GroupSpec(
            name: "agent",
            count: 1,
            controller: Constant(0.0),
            start: StartSpec(
                centre_tiles: (128.0, 128.0, 20.0),
                half_xy_tiles: (110.0, 110.0),
                depth_tiles: 10.0,
                heading_deg: Uniform(0.0, 360.0),
            ),
        ),
    ],
    limits: Limits(dt_s: 1.0, max_steps: 400, z_max_m: 1024.0),
)
"""


def test_best_reachable_goals_are_chosen_per_environment(tmp_path):
    path = tmp_path / "anywhere.ron"
    path.write_text(ANYWHERE)
    env = deadstick.VectorEnv(path, num_envs=6, max_episode_steps=5, observation=3)
    env.reset(seed=11)
    goals, sites = env.goals.copy(), env.sites
    assert goals.shape == (6, 2) and len(sites) == 6
    for goal, site in zip(goals, sites):
        # The goal is the middle of the chosen strip, on the map.
        mid = np.add(site["touchdown"], np.multiply(site["course"], 0.5 * site["length_m"]))
        assert np.allclose(goal, mid, atol=1e-2)
        assert 0 < goal[0] < 4096 and 0 < goal[1] < 4096
        assert site["kind"] == "Grass" and isinstance(site["reachable"], bool)
    assert len({tuple(g) for g in goals}) > 2, "starts anywhere choose different sites"
    # Every episode chooses again at its start: after the 5-step limit all are new.
    for _ in range(6):
        env.step(np.zeros((6, 1), np.float32))
    assert not np.array_equal(env.goals, goals)
    # One environment reports its own site.
    single = deadstick.ForcedLandingEnv(path, observation=3)
    single.reset(seed=11)
    assert single.site == sites[0] and np.allclose(single.goal, goals[0])


def test_disabled_autoreset_waits_for_a_masked_reset():
    env = deadstick.VectorEnv(num_envs=3, autoreset_mode="disabled", max_episode_steps=4)
    env.reset(seed=0)
    for _ in range(4):
        obs, rew, term, trunc, _ = env.step(np.zeros(3, np.float32))
    assert trunc.all()
    obs5, rew, term, trunc, _ = env.step(np.zeros(3, np.float32))
    assert np.array_equal(obs5, obs) and not (term | trunc).any()
    new, _ = env.reset(options={"reset_mask": np.array([True, False, False])})
    assert not np.array_equal(new[0], obs[0])
    assert np.array_equal(new[1:], obs[1:])


def test_thread_count_does_not_change_results():
    runs = []
    for threads in (1, 2):
        env = deadstick.VectorEnv(num_envs=64, threads=threads)
        env.reset(seed=1)
        rng = np.random.default_rng(1)
        out = [env.step(random_actions(rng, 64, 0.5))[:4] for _ in range(120)]
        runs.append(out)
    assert data_equivalence(runs[0], runs[1])


# --- a dataset of the engine, read with minari and replayed here ---------------------------


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    engine = os.environ.get("DEADSTICK_ENGINE")
    if not engine:
        pytest.fail("set DEADSTICK_ENGINE to the engine binary (scripts/test.sh does)")
    out = tmp_path_factory.mktemp("data")
    subprocess.run(
        [engine, "dataset", str(SCENARIOS / "default.ron"), "--out", str(out), "--episodes", "6",
         "--quiet"],
        check=True, cwd=ROOT,
    )
    return out


def test_minari_dataset_replays_to_the_same_outcomes(dataset):
    minari = pytest.importorskip("minari")
    path = dataset / "deadstick" / "default-v0" / "data"
    ds = minari.MinariDataset(path)
    assert ds.total_episodes == 6
    # The dataset carries the scenario it was made from.
    env = deadstick.VectorEnv(path.parent / "scenario.ron", num_envs=1, group="mcts",
                              autoreset_mode="disabled")
    for ep in ds.iterate_episodes():
        obs = ep.observations
        start = np.array([obs[0][:4]], np.float32)
        first, _ = env.reset(options={"starts": start})
        assert np.allclose(first[0], obs[0], atol=1e-3)
        total, info = 0.0, {}
        for t, a in enumerate(ep.actions):
            o, r, term, trunc, info = env.step(np.array([a], np.float32).reshape(1))
            total += float(r[0])
            if t < len(ep.actions) - 2:
                # In flight the replay follows the recorded trajectory (the action of the
                # touchdown step is recorded as 0, so the last steps may differ by a few
                # metres).
                assert np.allclose(o[0, :3], obs[t + 1][:3], atol=0.05), (t, o[0], obs[t + 1])
            if term[0] or trunc[0]:
                break
        assert term[0] and not trunc[0]
        assert info["outcome"][0] == "landed" and info["success"][0]
        assert t == len(ep.actions) - 1
        assert total == float(np.sum(ep.rewards)) == 1.0


def test_minari_recovers_the_environment_from_the_datasets_env_spec(dataset, tmp_path):
    minari = pytest.importorskip("minari")
    path = dataset / "deadstick" / "default-v0" / "data"
    ds = minari.MinariDataset(path)
    spec = ds.env_spec
    assert spec is not None, "the dataset carries an env_spec"
    assert spec.id == deadstick.ENV_ID
    assert spec.max_episode_steps == 1000
    assert spec.kwargs["group"] == "mcts"
    # From another working directory: the spec names the dataset's scenario by absolute path.
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        env = ds.recover_environment()
    finally:
        os.chdir(cwd)
    obs, _ = env.reset(seed=3)
    assert obs.shape == (deadstick.OBS_DIM,)
    assert env.spec.max_episode_steps == 1000
    # The recovered environment replays the first episode to its recorded end.
    ep = next(iter(ds.iterate_episodes()))
    obs, _ = env.reset(options={"start": tuple(float(v) for v in ep.observations[0][:4])})
    assert np.allclose(obs, ep.observations[0], atol=1e-3)
    for a in ep.actions:
        obs, r, term, trunc, info = env.step(np.asarray(a, np.float32))
        if term or trunc:
            break
    assert term and not trunc and r == 1.0


# One world, the scenario's own (map seed 7 as the template, its PoI, the group's starts, no
# wind), so that the environment recovered from the dataset is the world of its episodes.
V2_ONE_WORLD = """
Scenario(
    name: "v2-one",
    seed: 5,
    maps: [MapSpec(name: "template", seed: 7, terrain: TerrainParams(size: 128))],
    goal: Poi,
    dataset: Some(Worlds(observation: 2, first_seed: 7, maps: 1, goals: [Poi], start: Group,
        wind_mps: (0.0, 0.0), keep_failures: true, perturbed: 0)),
    groups: [GroupSpec(name: "mcts", count: 1, controller: Mcts(MctsConfig(steps: 300)),
        start: StartSpec(centre_tiles: (64.0, 64.0, 20.0), half_xy_tiles: (8.0, 8.0),
                         depth_tiles: 4.0))],
    limits: Limits(dt_s: 1.0, max_steps: 800, z_max_m: 1024.0),
)
"""


@pytest.mark.parametrize("version,dim", [(2, 80), (3, 88)])
def test_an_egocentric_dataset_recovers_an_environment_that_observes_its_version(
    tmp_path, version, dim
):
    minari = pytest.importorskip("minari")
    engine = os.environ.get("DEADSTICK_ENGINE")
    if not engine:
        pytest.fail("set DEADSTICK_ENGINE to the engine binary (scripts/test.sh does)")
    scen = tmp_path / "v2.ron"
    text = V2_ONE_WORLD
    if version == 3:
        # v3, taught by the scripted controller flown closed loop (on the goal's strip, which
        # the v3 observation describes).
        text = text.replace("observation: 2,", "observation: 3,").replace(
            "Mcts(MctsConfig(steps: 300))", "Scripted(ScriptedConfig())")
    scen.write_text(text)
    subprocess.run([engine, "dataset", str(scen), "--out", str(tmp_path / "d"), "--episodes",
                    "3", "--quiet"], check=True, cwd=ROOT)
    ds = minari.MinariDataset(tmp_path / "d" / "deadstick" / "v2-one-v0" / "data")
    assert ds.env_spec.kwargs["observation"] == version
    env = ds.recover_environment()
    assert env.observation_space.shape == (dim,) == ds.observation_space.shape
    # Gymnasium's checker finds nothing to warn about in the egocentric spaces either.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(deadstick.ForcedLandingEnv(scen, observation=version), skip_render_check=True)
    assert [str(w.message) for w in caught] == []
    assert len(env.unwrapped.obs_layout) == dim
    for ep in ds.iterate_episodes():
        state = np.asarray(ep.infos["state"])
        obs, _ = env.reset(options={"start": tuple(float(v) for v in state[0])})
        assert np.allclose(obs, ep.observations[0], atol=1e-3), (obs, ep.observations[0])
        assert env.observation_space.contains(obs)
        for t, a in enumerate(ep.actions):
            obs, r, term, trunc, info = env.step(np.asarray(a, np.float32))
            if t < len(ep.actions) - 2:
                # In flight the replay observes what the dataset recorded.
                assert np.allclose(obs, ep.observations[t + 1], atol=0.05), t
            if term or trunc:
                break
        assert t == len(ep.actions) - 1
        assert bool(info["success"]) == (float(np.sum(ep.rewards)) == 1.0)
    with pytest.raises(ValueError, match="observation versions 1, 2 and 3"):
        deadstick.VectorEnv(observation=4)


def test_the_registration_carries_the_step_limit():
    assert gymnasium.spec(deadstick.ENV_ID).max_episode_steps == 1000
