"""The exact model (docs/model.md section 1.6): the traffic matrix against hand calculations
and against brute-force marginalisation over the true (hidden) traffic, and the evaluation
operators against plain value iteration and against each other."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from lanegame.grid import operators as ops
from lanegame.grid.model import RoadModel, traffic_matrix
from lanegame.grid.simulator import expert_policy
from lanegame.grid.space import Policy, car_space, uniform_policy
from lanegame.scenarios import Road, load_road

W2 = np.array([0.7, 0.3])
W3 = np.array([0.5, 0.3, 0.2])


def row_of(P, space, c) -> dict[tuple, float]:
    """Row ``c`` of the traffic matrix as {next config: probability}."""
    i = int(space.index(np.array(c)))
    row = P[i].toarray().ravel()
    return {tuple(int(x) for x in space.configs[j]): row[j] for j in np.flatnonzero(row)}


def assert_row(P, space, c, expected: dict):
    got = row_of(P, space, c)
    assert set(got) == set(expected), (c, sorted(got), sorted(expected))
    for key, value in expected.items():
        assert got[key] == pytest.approx(value, abs=1e-14), (c, key)


# -- traffic matrix -------------------------------------------------------------------------

@pytest.mark.parametrize("lanes,depth", [(2, 2), (3, 3), (4, 3), (5, 5)])
@pytest.mark.parametrize("p", [0.0, 0.2, 0.5, 0.9, 1.0])
@pytest.mark.parametrize("weights", [None, "skewed", "one-hot"])
def test_rows_sum_to_one(lanes, depth, p, weights):
    w = {None: None, "skewed": np.arange(1, lanes + 1, dtype=float),
         "one-hot": np.eye(lanes)[lanes - 1]}[weights]
    P = traffic_matrix(car_space(lanes, depth), p, w)
    assert P.shape == (car_space(lanes, depth).size,) * 2
    assert P.data.min() > 0
    np.testing.assert_allclose(np.asarray(P.sum(axis=1)).ravel(), 1.0, atol=1e-13)


def test_thesis_traffic_nonzeros():
    P = traffic_matrix(car_space(5, 5), 0.5)
    assert P.nnz == 9276  # "about 9,300" (docs/model.md section 1.6)


def test_hand_checked_rows_two_lanes():
    """L = D = 2, p = 0.6, w = (0.7, 0.3): every row worked out by hand (see comments)."""
    space = car_space(2, 2)
    P = traffic_matrix(space, 0.6, W2)
    none, s1, s2 = 0.4, 0.42, 0.18  # spawn: nothing, lane 1, lane 2
    # empty road: only the spawn
    assert_row(P, space, (0, 0), {(0, 0): none, (1, 0): s1, (0, 1): s2})
    # the car moves from row 1 to row 2; a new car in its lane is hidden behind it
    assert_row(P, space, (1, 0), {(2, 0): none + s1, (2, 1): s2})
    # lane 1's car leaves row D; hidden row 1 can only hold a lane-1 car (lane 2 is seen to be
    # empty): q = p w_1 / ((1-p) + p w_1) = 0.42 / 0.82
    q = 0.42 / 0.82
    assert_row(P, space, (2, 0), {(2, 0): q * (none + s1), (2, 1): q * s2,
                                  (0, 0): (1 - q) * none, (1, 0): (1 - q) * s1,
                                  (0, 1): (1 - q) * s2})
    q2 = 0.18 / 0.58
    assert_row(P, space, (0, 2), {(0, 2): q2 * (none + s2), (1, 2): q2 * s1,
                                  (0, 0): (1 - q2) * none, (1, 0): (1 - q2) * s1,
                                  (0, 1): (1 - q2) * s2})
    # row 1 is seen (lane 1), so nothing is hidden behind the leaving lane-2 car
    assert_row(P, space, (1, 2), {(2, 0): none + s1, (2, 1): s2})
    assert_row(P, space, (2, 1), {(0, 2): none + s2, (1, 2): s1})
    assert_row(P, space, (0, 1), {(0, 2): none + s2, (1, 2): s1})


def test_hand_checked_rows_three_lanes():
    """L = D = 3, p = 0.6, w = (0.5, 0.3, 0.2): reveals with one and two hidden rows."""
    space = car_space(3, 3)
    P = traffic_matrix(space, 0.6, W3)
    none, s1, s2, s3 = 0.4, 0.3, 0.18, 0.12
    # (3,0,2): lane 1 leaves; hidden row 1 may hold a lane-1 or lane-3 car (both nearest cars
    # are nearer than row 1); revealed with q = p w_1 / ((1-p) + p (w_1 + w_3))
    q = 0.3 / (0.4 + 0.6 * 0.7)
    assert_row(P, space, (3, 0, 2), {(2, 0, 3): q * (none + s1 + s3), (2, 1, 3): q * s2,
                                     (1, 0, 3): (1 - q) * s1, (0, 1, 3): (1 - q) * s2,
                                     (0, 0, 3): (1 - q) * (none + s3)})
    # (3,0,0): two hidden rows, each a lane-1 car with q = 0.3 / 0.7; the nearer one first
    q = 0.3 / 0.7
    a, b, c = q, (1 - q) * q, (1 - q) ** 2  # revealed in row 3, in row 2, none
    assert_row(P, space, (3, 0, 0), {
        (3, 0, 0): a * (none + s1), (3, 1, 0): a * s2, (3, 0, 1): a * s3,
        (2, 0, 0): b * (none + s1), (2, 1, 0): b * s2, (2, 0, 1): b * s3,
        (0, 0, 0): c * none, (1, 0, 0): c * s1, (0, 1, 0): c * s2, (0, 0, 1): c * s3})
    # (3,1,0): hidden row 2 can hold only a lane-1 car (lane 2's nearest is row 1, farther)
    q = 0.3 / 0.7
    assert_row(P, space, (3, 1, 0), {(3, 2, 0): q * (none + s1 + s2), (3, 2, 1): q * s3,
                                     (1, 2, 0): (1 - q) * s1, (0, 2, 1): (1 - q) * s3,
                                     (0, 2, 0): (1 - q) * (none + s2)})


def brute_force_traffic(lanes: int, depth: int, p: float, w: np.ndarray) -> np.ndarray:
    """P(c' | c) by enumerating the true traffic window: rows i.i.d. (empty 1-p, lane j p w_j),
    as they are after the first D steps; observe the nearest car per lane, shift, spawn."""
    space = car_space(lanes, depth)
    outcomes = [(-1, 1.0 - p)] + [(j, p * w[j]) for j in range(lanes)]

    def observe(window):  # window[r] = lane of the car in row r + 1, or -1
        c = np.zeros(lanes, dtype=np.int64)
        for r, lane in enumerate(window):
            if lane >= 0:
                c[lane] = r + 1  # later rows are nearer
        return int(space.index(c))

    joint = np.zeros((space.size, space.size))
    for combo in itertools.product(outcomes, repeat=depth):
        window = [lane for lane, _ in combo]
        pw = float(np.prod([pr for _, pr in combo]))
        c = observe(window)
        for lane, pr in outcomes:
            joint[c, observe([lane] + window[:-1])] += pw * pr
    return joint / joint.sum(axis=1, keepdims=True)


@pytest.mark.parametrize("lanes,depth,p,w", [
    (2, 3, 0.5, None), (3, 3, 0.6, W3), (3, 4, 0.3, np.array([0.1, 0.6, 0.3])),
    (4, 3, 0.8, np.array([0.4, 0.1, 0.2, 0.3]))])
def test_traffic_matrix_equals_brute_force_marginalisation(lanes, depth, p, w):
    weights = np.full(lanes, 1 / lanes) if w is None else w
    P = traffic_matrix(car_space(lanes, depth), p, w).toarray()
    np.testing.assert_allclose(P, brute_force_traffic(lanes, depth, p, weights), atol=1e-12)


def test_bad_traffic_parameters():
    with pytest.raises(ValueError, match="spawn probability"):
        traffic_matrix(car_space(2, 2), 1.5)
    with pytest.raises(ValueError, match="lane_weights"):
        traffic_matrix(car_space(2, 2), 0.5, np.array([0.0, 0.0]))


def test_start_distribution():
    m = RoadModel.from_road(load_road("R1"))
    assert m.start.shape == m.shape
    assert m.start.sum() == pytest.approx(1.0)
    assert m.start[:, :, 1:].sum() == 0.0
    # after the first spawn: empty with 1 - p, one car in row 1 of lane j with p / L
    i = int(m.space.index(np.array([0, 0, 1, 0, 0])))
    np.testing.assert_allclose(m.start[0, :, 0], 0.5 / 5)
    np.testing.assert_allclose(m.start[i, :, 0], 0.5 / 5 / 5)


# -- evaluation -----------------------------------------------------------------------------

def tiny_road() -> Road:
    terrain = np.array([[0.5, -1.0, 0.2], [0.5, 0.5, -0.3], [-1.0, 0.5, 0.5],
                        [0.1, -0.5, 0.5], [0.5, 0.5, 0.5], [-1.0, -1.0, 0.5]])
    return Road("tiny", terrain, 3, 0.6, np.array([0.5, 0.3, 0.2]))


def random_policy_table(model: RoadModel, seed: int = 1) -> np.ndarray:
    x = np.random.default_rng(seed).random(model.shape + (3,)) + 0.05
    return x / x.sum(axis=-1, keepdims=True)


def test_evaluate_agrees_with_value_iteration():
    m = RoadModel.from_road(tiny_road())
    pi = random_policy_table(m)
    R = m.reward(np.array([0.3, -0.2, 0.5, 1.0]))
    r_pi = (pi * R).sum(axis=-1)
    V = m.evaluate(pi, r_pi)
    vi = np.zeros(m.shape)
    for _ in range(4000):  # 0.99^4000 ~ 4e-18: converged far below the tolerance
        vi = (pi * m.q_values(vi, R)).sum(axis=-1)
    np.testing.assert_allclose(V, vi, atol=1e-9)
    # V is the fixed point of the policy backup built from q_values
    np.testing.assert_allclose((pi * m.q_values(V, R)).sum(-1), V, atol=1e-9)


def test_occupancy_and_feature_expectations_agree_with_values():
    m = RoadModel.from_road(tiny_road())
    pi = random_policy_table(m, seed=2)
    d = m.occupancy(pi)
    assert d.shape == m.shape and d.min() >= -1e-12
    assert d.sum() == pytest.approx(1 / (1 - m.gamma), rel=1e-10)
    R = m.reward(np.array([1.0, 0.5, -0.7, 0.2]))
    r_pi = (pi * R).sum(axis=-1)
    V = m.evaluate(pi, r_pi)
    assert (d * r_pi).sum() == pytest.approx((m.start * V).sum(), rel=1e-9)
    # mu through the occupancy equals mu through the k-feature values
    mu = m.feature_expectations(pi)
    V_phi = m.evaluate(pi, m.policy_features(pi))
    np.testing.assert_allclose(mu, np.einsum("cln,clnk->k", m.start, V_phi), rtol=1e-9)
    # a start on another row: the occupancy of a start on row 3 sums to 1/(1-gamma) too
    rho = np.zeros(m.shape[:2])
    rho[0, 1] = 1.0
    d3 = m.occupancy(pi, start=rho, start_row=3)
    assert d3.sum() == pytest.approx(1 / (1 - m.gamma), rel=1e-10)
    assert (d3 * r_pi).sum() == pytest.approx(V[0, 1, 3], rel=1e-9)


def test_finite_horizon_converges_to_feature_expectations():
    road = load_road("R7")
    m = RoadModel.from_road(road)
    pol = expert_policy(road.terrain, road.region_length)
    mu = m.feature_expectations(pol)
    fh = m.finite_horizon(pol, 2000)
    np.testing.assert_allclose(fh["features"], mu, atol=1e-6)  # 0.99^2000 / 0.01 ~ 2e-7
    assert fh["lane_share"].sum() == pytest.approx(1.0)
    assert fh["collisions"] == 0.0
    # the truncation is visible at the thesis's T = 100
    short = m.finite_horizon(pol, 100)["features"]
    assert short[-1] == pytest.approx(0.5 * (1 - 0.99 ** 100) / 0.01)


def test_long_run_rates_random_policy_on_R1():
    """The random policy ignores the traffic, so its collision rate is the chance of a car in
    row D of a given lane: p w_l, i.e. p / L = 0.1 for the thesis traffic."""
    road = load_road("R1")
    m = RoadModel.from_road(road)
    pol = uniform_policy(5, 5, m.n_configs)
    rates = m.long_run_rates(pol)
    assert rates["collisions"] == pytest.approx(0.5 / 5, abs=1e-10)
    assert rates["off_paved"] == 0.0
    np.testing.assert_allclose(rates["lane_share"], 0.2, atol=1e-10)
    # per-step features: each lane's terrain 0.5 x its share; no_collision 0.5 - 1.5 x 0.1
    np.testing.assert_allclose(rates["features"], [0.1] * 5 + [0.35], atol=1e-10)
    # with skewed spawn weights the rate is sum_l share_l p w_l = p / L still (uniform lanes)
    w = np.array([0.4, 0.1, 0.1, 0.1, 0.3])
    m2 = RoadModel.from_road(road, spawn_probability=0.8, lane_weights=w)
    assert m2.long_run_rates(pol)["collisions"] == pytest.approx(0.8 / 5, abs=1e-10)
    # probability of a car in row D of lane l, from the stationary config distribution
    pi_c = m2.stationary_distribution(pol).sum(axis=(1, 2))
    np.testing.assert_allclose(pi_c @ m2.collide, 0.8 * w, atol=1e-10)


def test_region_model_and_table_checks():
    road = load_road("road6")
    m = RoadModel.from_road(road)
    assert m.shape == (1546, 5, 15) and m.n_regions == 3
    r2 = m.region(1)
    np.testing.assert_array_equal(r2.terrain, load_road("R4").terrain)
    with pytest.raises(ValueError, match="does not fit"):
        m.table(np.ones((10, 5, 15, 3)) / 3)
    Q = m.q_values(np.zeros(m.shape), m.reward(np.ones(6)))
    assert Q.shape == m.shape + (3,)
    # a policy over the region's rows repeats along the road
    basis = Policy(np.full((1546, 5, 5, 3), 1 / 3))
    assert m.table(basis).shape == m.shape + (3,)


def test_operators_agree_with_each_other():
    """One step of the whole distribution (every row at once, the rows as trailing columns of
    :func:`lanegame.grid.operators.forward`) = the layer step per row onto the next row;
    evaluate's values are a fixed point of the policy-evaluation backup ``V = r_pi + gamma
    B V(next row)`` (:func:`lanegame.grid.operators.back`; one reward and k features at once);
    step_features . w = reward(w)."""
    m = RoadModel.from_road(tiny_road())
    pi = random_policy_table(m, seed=3)
    blocks = ops.action_blocks(pi, 2)  # (N, 3, C, L)
    p_all = np.moveaxis(pi, -1, 0)  # (3, C, L, N): every row's blocks as trailing columns
    d = np.random.default_rng(4).random(m.shape)
    layers = np.stack([ops.forward(m, d[:, :, n], blocks[n]) for n in range(m.rows)], 2)
    whole = ops.forward(m, d, p_all)  # [:, :, n]: row n's mass, moved onto row n + 1
    np.testing.assert_allclose(whole, layers, atol=1e-15)
    np.testing.assert_allclose(whole.sum(), d.sum(), rtol=1e-13)  # mass is conserved
    w = np.array([0.3, -0.2, 0.5, 1.0])
    R = m.reward(w)
    np.testing.assert_allclose(m.step_features() @ w, R, atol=1e-15)
    r_pi = (pi * R).sum(-1)
    V = m.evaluate(pi, r_pi)
    backup = r_pi + m.gamma * ops.back(m, V[:, :, m.next_row], p_all)
    np.testing.assert_allclose(backup, V, atol=1e-10)
    phi = m.policy_features(pi)
    np.testing.assert_allclose(phi @ w, r_pi, atol=1e-14)
    Vk = m.evaluate(pi, phi)
    backup_k = phi + m.gamma * ops.back(m, Vk[:, :, m.next_row], p_all[..., None])
    np.testing.assert_allclose(backup_k, Vk, atol=1e-10)
    np.testing.assert_allclose(Vk @ w, V, atol=1e-9)
