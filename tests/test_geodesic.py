"""The obstacle-aware distance (es_impedance/envs/geodesic.py) and the block task's
geodesic reward: values against hand-computed paths and an independent grid search, the
properties of a path length (>= |p - g|, 1-Lipschitz), and the reward in the env and the
batched rollouts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import es_impedance as es
from es_impedance.envs.block2d import BLOCK_STARTS, Block2DConfig, Block2DInsertion
from es_impedance.envs.block_scene import wall_boxes
from es_impedance.envs.geodesic import GeodesicDistance
from es_impedance.exceptions import InvalidInputError

UNIT_BOX = np.array([[[0.0, 0.0], [1.0, 1.0]]])


def test_paths_around_one_box_by_hand():
    g = GeodesicDistance((0.5, 0.0), UNIT_BOX)  # goal in the middle of the bottom face
    p = np.array([[0.5, 1.0], [0.5, -0.3], [2.0, 0.0], [1.0, 1.0], [0.0, 2.0]])
    expected = [0.5 + 1.0 + 0.5, 0.3, 1.5, 1.0 + 0.5, 1.0 + 1.0 + 0.5]
    assert np.allclose(g(p), expected, atol=1e-12)
    assert g(np.array([0.5, 1.0])).shape == ()
    # a segment that passes a corner outside the box, inside the box's x- and y-extent, is free
    beside = GeodesicDistance((-0.6, 0.4), UNIT_BOX)
    assert beside(np.array([0.4, 1.8])) == pytest.approx(math.hypot(1.0, 1.4), abs=1e-12)
    assert beside(np.array([1.0, 0.5])) == pytest.approx(0.5 + 1.0 + math.hypot(0.6, 0.4), abs=1e-12)  # via (1, 0), (0, 0)
    # a point inside the box (a contact pressed in) is first moved out through the nearest face
    assert g(np.array([0.5, 0.9])) == pytest.approx(0.1 + 2.0, abs=1e-12)
    assert g(np.array([0.95, 0.5])) == pytest.approx(0.05 + 0.5 + 0.5, abs=1e-12)


def _grid_geodesic(goal, boxes, point, h=0.005, lo=(-0.2, -0.2), hi=(1.2, 1.2)):
    """Shortest path on a 16-neighbour grid of spacing h (an independent upper bound)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    xs = np.arange(lo[0], hi[0] + h / 2, h)
    ys = np.arange(lo[1], hi[1] + h / 2, h)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    P = np.stack([X.ravel(), Y.ravel()], axis=1)
    free = ~((P[:, None] > boxes[:, 0] + 1e-9) & (P[:, None] < boxes[:, 1] - 1e-9)).all(axis=2).any(axis=1)
    nx, ny = len(xs), len(ys)
    idx = np.arange(nx * ny).reshape(nx, ny)
    rows, cols, w = [], [], []
    for dx, dy in [(1, 0), (0, 1), (1, 1), (1, -1), (2, 1), (1, 2), (2, -1), (1, -2)]:
        a = idx[max(0, -dx):nx - max(0, dx), max(0, -dy):ny - max(0, dy)]
        b = idx[max(0, dx):nx - max(0, -dx) if dx < 0 else nx, max(0, dy):ny if dy >= 0 else ny + dy]
        a, b = a.ravel(), b.ravel()
        mid = 0.5 * (P[a] + P[b])
        mid_free = ~((mid[:, None] > boxes[:, 0] + 1e-9) & (mid[:, None] < boxes[:, 1] - 1e-9)).all(axis=2).any(axis=1)
        ok = free[a] & free[b] & mid_free
        rows += [a[ok]]
        cols += [b[ok]]
        w += [np.full(ok.sum(), h * math.hypot(dx, dy))]
    n = nx * ny
    graph = coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    start = int(np.argmin(np.linalg.norm(P - goal, axis=1)))
    dist = dijkstra(graph, directed=False, indices=start)
    return float(dist[int(np.argmin(np.linalg.norm(P - point, axis=1)))])


@pytest.mark.parametrize("point", [(0.5, 0.7), (1.0, 0.9), (0.7, 1.1), (0.5, 0.3)])
def test_two_boxes_agree_with_a_grid_search(point):
    boxes = np.array([[[0.2, 0.0], [0.4, 0.8]], [[0.6, 0.2], [0.8, 1.0]]])
    goal = np.array([0.0, 0.0])
    exact = float(GeodesicDistance(goal, boxes)(np.array(point)))
    grid = _grid_geodesic(goal, boxes, np.array(point))
    assert exact > np.linalg.norm(np.subtract(point, goal)) + 0.05  # behind a box
    # a grid path is a real path (>= the shortest), longer by the 16-neighbour metric's < 3 %
    assert exact - 0.01 <= grid <= 1.03 * exact + 0.01


BLOCK = Block2DConfig()
BLOCK_GEODESIC = GeodesicDistance(BLOCK.goal, wall_boxes(BLOCK, 0.001))
free_points = st.tuples(st.floats(0.0, 1.0), st.floats(-1.0, 0.5)).filter(
    lambda p: not ((np.array(p) > wall_boxes(BLOCK, 0.001)[:, 0]) & (np.array(p) < wall_boxes(BLOCK, 0.001)[:, 1])).all(axis=1).any())


@given(free_points, free_points)
def test_block_geodesic_is_a_path_length(p, q):
    d = BLOCK_GEODESIC(np.array([p, q]))
    straight = np.linalg.norm(np.array([p, q]) - BLOCK.goal, axis=1)
    assert (d >= straight - 1e-12).all()
    assert abs(d[0] - d[1]) <= np.linalg.norm(np.subtract(p, q)) + 1e-9 or not _segment_free(p, q)


def _segment_free(p, q, n=200):
    t = np.linspace(0, 1, n)[:, None]
    s = (1 - t) * np.array(p) + t * np.array(q)
    boxes = wall_boxes(BLOCK, 0.001)
    return not ((s[:, None] > boxes[:, 0]) & (s[:, None] < boxes[:, 1])).all(axis=2).any()


def test_block_geodesic_rewards_the_way_round_from_the_right_start():
    g = BLOCK_GEODESIC
    right = np.array(BLOCK_STARTS["right"])
    assert g(right) > np.linalg.norm(right - BLOCK.goal) + 0.4          # the walls are in the way
    face = np.array([[0.6, y] for y in (-0.15, -0.2, -0.25, -0.3, -0.35)])  # back wall's right face
    assert (np.diff(g(face)) < -0.04).all()                                # down the face is nearer
    assert g(np.array([0.2, -0.1])) == pytest.approx(0.2)                 # in front of the slot: straight
    assert g(np.array(BLOCK.goal)) == 0.0


def test_geodesic_refuses_bad_input():
    with pytest.raises(InvalidInputError, match="goal"):
        GeodesicDistance((0.5, 0.5), UNIT_BOX)
    with pytest.raises(InvalidInputError, match="boxes"):
        GeodesicDistance((0.0, 0.0), np.zeros((1, 2)))
    with pytest.raises(InvalidInputError, match="low corner"):
        GeodesicDistance((0.0, 0.0), UNIT_BOX[:, ::-1])
    with pytest.raises(InvalidInputError, match="points"):
        GeodesicDistance((0.5, 0.0), UNIT_BOX)(np.zeros(3))
    with pytest.raises(InvalidInputError, match="reward_distance"):
        Block2DConfig(reward_distance="manhattan")


# ---------------------------------------------------------------------- the block task
@pytest.fixture(scope="module")
def population():
    pi = es.ESPolicy(2, (16, 16), (8, 8), seed=0)
    thetas = pi.get_params() + 0.25 * np.random.default_rng(1).standard_normal((3, pi.num_params))
    return pi, thetas


def test_geodesic_reward_in_steps_and_batched_rollouts(population):
    pi, thetas = population
    env = Block2DInsertion(reward_distance="geodesic", start="right")
    plain = Block2DInsertion(start="right")
    res = env.rollout_population(pi, thetas, record=True)
    ref = plain.rollout_population(pi, thetas, record=True)
    assert np.array_equal(res.trajectories.obs, ref.trajectories.obs)      # the physics is the same
    assert np.array_equal(res.success, ref.success) and np.array_equal(res.min_distance, ref.min_distance)
    assert (res.returns < ref.returns).all()                                # the walls are in the way
    pos = res.trajectories.obs[:, 1:, :2]
    final = np.zeros(env.horizon, dtype=bool)
    final[-1] = True
    d2 = BLOCK_GEODESIC(pos + env.goal) ** 2
    expected = env.reward_fn.step_reward(d2, (res.trajectories.obs[:, 1:, 2:] ** 2).sum(-1),
                                         (res.trajectories.actions ** 2).sum(-1), final)
    assert np.allclose(res.trajectories.rewards, expected, rtol=1e-12, atol=1e-12)
    pi.set_params(thetas[1])
    obs, _ = env.reset()
    total = 0.0
    for _ in range(env.horizon):
        obs, r, _, _, _ = env.step(pi.action(obs[:2], obs[2:]))
        total += r
    assert total == pytest.approx(res.returns[1], rel=1e-12)


SMALL = ["--iterations", "1", "--num-samples", "3", "--num-elites", "2", "--quiet", "--validation", "0"]


def test_cli_trains_with_the_geodesic_reward_and_refuses_it_elsewhere(tmp_path, capsys):
    import json

    from es_impedance.cli import main
    from es_impedance.learn import read_log

    out = tmp_path / "geo"
    assert main(["train", "block2d", "--start", "right", "--start-noise", "0", "--reward-distance", "geodesic",
                 "--out", str(out), *SMALL]) == 0
    cfg = json.loads((out / "run.json").read_text())["config"]
    assert cfg["task_kwargs"] == {"start": "right", "reward_distance": "geodesic"}
    logged = read_log(out)[-1]["mean_return"]
    plain = tmp_path / "plain"
    assert main(["train", "block2d", "--start", "right", "--start-noise", "0", "--out", str(plain), *SMALL]) == 0
    assert read_log(plain)[-1]["mean_return"] > logged  # the same samples, scored around the walls
    for extra, message in ((["peg"], "--reward-distance: only the block2d task"),
                           (["block2d", "--paper"], "--paper: the paper's reward")):
        bad = tmp_path / "bad"
        assert main(["train", *extra, "--reward-distance", "geodesic", "--out", str(bad), *SMALL]) == 2
        assert message in capsys.readouterr().err
        assert not (bad / "run.json").exists()


def test_threaded_geodesic_rollouts_equal_serial_exactly(population):
    from es_impedance.envs.rollout import prepare_population, run_episodes

    pi, thetas = population
    env = Block2DInsertion(reward_distance="geodesic", start="default,upper_left,right")
    pop = prepare_population(pi, thetas, 2, "block2d")
    starts = env.nominal_starts()
    serial = run_episodes(env, pop, starts)
    threaded = run_episodes(env, pop, starts, threads=2)
    assert np.array_equal(serial.returns, threaded.returns)
