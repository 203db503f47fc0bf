"""Properties of the Gymnasium environments over the Rust simulator.

They guard what training relies on: the API contract (check_env), bit-identical replays for
a seed, the paper's action table and rewards, and that the avoidance task is hard for a
policy that never turns (the paper's "straight" row is 0).
"""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import train  # noqa: F401  (registers the envs)
from train import envs
import quadsim


@pytest.mark.parametrize("env_id", ["QuadAvoid-v0", "QuadPlan-v0"])
def test_env_passes_gymnasium_check_env(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id,actions", [("QuadAvoid-v0", [0, 1, 3, 2, 4, 0]), ("QuadPlan-v0", [3, 4, 2, 3, 3, 5])])
def test_same_seed_gives_bit_identical_observations(env_id, actions):
    def run():
        env = gym.make(env_id)
        obs, _ = env.reset(seed=123)
        out = [obs.copy()]
        for a in actions:
            obs, r, term, trunc, _ = env.step(a)
            out.append(obs.copy())
            out.append(np.float32(r))
            if term or trunc:
                break
        return out

    a, b = run(), run()
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)


def test_avoid_action_table_is_table_4_in_frd():
    assert envs.AVOID_ACTIONS == [(2.0, 0.0), (2.0, 0.25), (2.0, -0.25), (2.0, 0.5), (2.0, -0.5)]
    assert gym.make("QuadAvoid-v0").action_space.n == 5


def test_avoid_reward_is_eq_9_of_the_reported_nearest_distance():
    env = gym.make("QuadAvoid-v0", family="dense")
    env.reset(seed=4)
    for _ in range(50):
        _, r, term, trunc, info = env.step(0)
        d = info["nearest_obstacle_m"]
        if term:
            assert info["collision"] and r == -1.0
            break
        assert r == pytest.approx(min(d, 10.0) if d > 0.5 else -1.0, abs=1e-5)
        if trunc:
            assert info["success"] and info["decisions"] == 50
            break


def test_flying_straight_fails_most_episodes():
    env = gym.make("QuadAvoid-v0")
    failures = 0
    for seed in range(12):
        env.reset(seed=envs.EVAL_SEED_START + seed)
        for _ in range(50):
            _, _, term, trunc, _ = env.step(0)
            if term or trunc:
                break
        failures += int(term)
    assert failures >= 9, f"straight flight survived {12 - failures}/12 episodes: worlds too sparse"


def test_plan_env_astar_actions_reach_the_goal_in_the_reported_optimum():
    env = gym.make("QuadPlan-v0")
    obs, info = env.reset(seed=7)
    assert obs.shape == (3, 120, 160) and obs.dtype == np.float32
    occ = env.unwrapped.occupancy()
    assert np.array_equal(occ.astype(np.float32), obs[0])
    path = quadsim.astar(occ, tuple(info["position_px"]), tuple(info["goal_px"]))
    assert path is not None and len(path) == info["astar_steps"]
    total = 0.0
    for a in path:
        obs, r, term, trunc, info = env.step(a)
        total += r
    assert term and info["success"]
    assert total <= 10.0  # eq. 7 is non-positive before the goal


def test_plan_env_leaving_the_map_is_a_collision_with_minus_10():
    env = gym.make("QuadPlan-v0", obstacles=0)
    _, info = env.reset(seed=1)
    for _ in range(40):
        _, r, term, trunc, info = env.step(0)  # north until the edge
        if term:
            break
    assert term and not info["success"] and r == -10.0


def test_rrt_paths_are_never_shorter_than_astar():
    env = gym.make("QuadPlan-v0")
    for seed in range(5):
        _, info = env.reset(seed=seed)
        occ = env.unwrapped.occupancy()
        s, g = tuple(info["position_px"]), tuple(info["goal_px"])
        a = quadsim.astar(occ, s, g)
        r = quadsim.rrt(occ, s, g, seed=seed)
        assert a is not None
        if r is not None:
            assert len(r) >= len(a)


def test_visible_only_expert_never_scores_an_action_below_the_privileged_expert():
    # It looks ahead over a subset of the obstacles, so no primitive can hit sooner or pass
    # closer; on some decision of a dense flight it must know less (and score higher).
    env = gym.make("QuadAvoid-v0", family="dense")
    env.reset(seed=5)
    higher = 0
    for _ in range(20):
        full = np.asarray(env.unwrapped.expert_values())
        seen = np.asarray(env.unwrapped.expert_values(seen_frames=1))
        assert (seen >= full).all(), (seen, full)
        higher += int((seen > full).any())
        _, _, term, trunc, _ = env.step(int(np.argmax(full)))
        if term or trunc:
            break
    assert higher > 0


def test_steady_motion_expert_matches_at_rest_and_differs_in_a_hard_turn():
    # The diagnostic expert drops only the yaw rate and sideslip: at the hovering spawn there
    # is nothing to drop; in a sustained 0.5 rad/s turn its lookahead starts from another state.
    env = gym.make("QuadAvoid-v0", family="forest")
    env.reset(seed=3)
    u = env.unwrapped
    assert np.allclose(u._env.expert_values(steady_motion=True), u._env.expert_values(), atol=1e-3)
    for _ in range(4):
        env.step(3)  # +0.5 rad/s
    assert not np.allclose(u._env.expert_values(steady_motion=True), u._env.expert_values(), atol=1e-3)


def test_blind_replay_and_expert_rollout_reproduce_the_flights_they_stand_for():
    # Outcome labels branch a recorded flight: replay_blind must end where the rendered flight
    # ended, and expert_rollout must end where the expert flying step by step ends.
    env = quadsim.AvoidEnv("dense")
    env.reset(11)
    rng = np.random.default_rng(0)
    actions = []
    for _ in range(50):
        a = int(rng.integers(5)) if rng.random() < 0.5 else int(np.argmax(env.expert_values()))
        actions.append(a)
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    state = np.asarray(env.info()["position_ned"])
    assert env.replay_blind(11, actions) == (term, trunc, len(actions))
    assert np.array_equal(np.asarray(env.info()["position_ned"]), state)
    env.replay_blind(11, actions[:5])
    success, decisions = env.expert_rollout()
    env.replay_blind(11, actions[:5])
    n = 5
    while True:
        _, _, term, trunc, _ = env.step(int(np.argmax(env.expert_values())))
        n += 1
        if term or trunc:
            break
    assert (success, decisions) == (trunc, n)
    with pytest.raises(RuntimeError, match="call reset"):
        env.expert_rollout()
