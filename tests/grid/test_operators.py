"""The batched operators of the exact model (docs/model.md sections 1.6, 4.4, 5.3) against
known answers: the batched passes equal the per-policy ones, forward is the transpose of back,
the lap solve against a dense linear solve (with and without GMRES), the long-run
distribution of a hand-built periodic chain, hand-computed rates, and long-run rates against
the simulator's Monte Carlo within its confidence interval."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from lanegame.grid import operators as ops
from lanegame.grid.model import RoadModel
from lanegame.grid.simulator import expert_policy, simulate_road
from lanegame.grid.space import car_space, step_reward, uniform_policy
from lanegame.road import off_paved
from lanegame.scenarios import Road, load_road

VAL = {".": 0.5, "#": -1.0}


def road_of(rows: list[str], D: int, p: float = 0.5, name: str = "tiny") -> Road:
    return Road(name, np.array([[VAL[c] for c in r] for r in rows]), D, p)


def bare_model(rows: list[str], D: int, p: float) -> RoadModel:
    """A model straight from a terrain grid (the road type asks for D >= 2; the model does
    not, and a one-row road makes the hand calculations short)."""
    return RoadModel(np.array([[VAL[c] for c in r] for r in rows]), D, p, None)


def random_tables(model: RoadModel, m: int, seed: int) -> np.ndarray:
    """``m`` random stochastic policy tables (m, C, L, N, 3)."""
    t = np.random.default_rng(seed).random((m,) + model.shape + (3,))
    return t / t.sum(axis=-1, keepdims=True)


@pytest.fixture(scope="module")
def small() -> RoadModel:
    # three lanes, two regions of two rows, skewed traffic: every operator path is exercised
    road = road_of([".#.", "#..", "..#", ".#."], D=2, p=0.6)
    return RoadModel.from_road(road, lane_weights=np.array([0.5, 0.3, 0.2]))


def test_action_blocks_layout(small):
    t = random_tables(small, 1, 0)[0]
    b = ops.action_blocks(t, 2)
    assert b.shape == (small.rows, 3) + small.shape[:2] and b.flags.c_contiguous
    np.testing.assert_array_equal(b[3, 2], t[:, :, 3, 2])


def test_batched_back_and_forward_equal_the_per_policy_ones(small):
    m = 4
    tables = random_tables(small, m, 1)
    rng = np.random.default_rng(2)
    X = rng.normal(size=small.shape[:2] + (m,))
    blocks = ops.action_blocks(np.moveaxis(tables, 0, -2), 2)  # (N, 3, C, L, m)
    for n in range(small.rows):
        batched_back = ops.back(small, X, blocks[n])
        batched_fwd = ops.forward(small, X, blocks[n])
        for i in range(m):
            pi_n = tables[i][:, :, n]
            p_n = np.moveaxis(pi_n, -1, 0)  # one policy's blocks (3, C, L)
            np.testing.assert_allclose(batched_back[..., i], ops.back(small, X[..., i], p_n),
                                       rtol=1e-14, atol=1e-15)
            np.testing.assert_allclose(batched_fwd[..., i], ops.forward(small, X[..., i], p_n),
                                       rtol=1e-14, atol=1e-15)


def test_forward_is_the_transpose_of_back(small):
    """<forward(x), V> = <x, back(V)> for every row: the two are one operator's two sides."""
    pi = random_tables(small, 1, 3)[0]
    blocks = ops.action_blocks(pi, 2)
    rng = np.random.default_rng(4)
    x, V = rng.random(small.shape[:2]), rng.normal(size=small.shape[:2])
    for n in range(small.rows):
        lhs = float((ops.forward(small, x, blocks[n]) * V).sum())
        rhs = float((x * ops.back(small, V, blocks[n])).sum())
        assert lhs == pytest.approx(rhs, rel=1e-13)


def test_move_by_hand():
    """One config, three lanes: 'left' everywhere sends lane 0 to itself (clamped) and lane l
    to l - 1; the measure is conserved."""
    m = bare_model(["..."], D=1, p=0.0)
    C, L, _N = m.shape
    x = np.zeros((C, L))
    x[0] = [0.2, 0.3, 0.5]
    p = np.zeros((3, C, L))
    p[0] = 1.0
    np.testing.assert_allclose(ops.move(x, p)[0], [0.5, 0.5, 0.0])
    p = np.zeros((3, C, L))
    p[2] = 1.0
    np.testing.assert_allclose(ops.move(x, p)[0], [0.0, 0.2, 0.8])
    assert ops.move(x, np.full((3, C, L), 1 / 3)).sum() == pytest.approx(1.0)


def test_back_pass_is_the_bellman_recursion_and_evaluate_its_fixed_point(small):
    pi = random_tables(small, 1, 5)[0]
    blocks = ops.action_blocks(pi, 2)
    rng = np.random.default_rng(6)
    r = rng.normal(size=small.shape)
    rows = np.moveaxis(r, 2, 0)
    exit_values = rng.normal(size=small.shape[:2])
    out = np.empty((small.rows,) + small.shape[:2])
    first = ops.back_pass(small, blocks, rows, exit_values, out=out)
    X = exit_values
    for n in range(small.rows - 1, -1, -1):
        X = rows[n] + small.gamma * ops.back(small, X, blocks[n])
        np.testing.assert_allclose(out[n], X, rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(first, out[0])
    # the exact values satisfy V_n = r_n + gamma B_n V_{n+1} on the cycle
    V = ops.evaluate(small, blocks, r, tol=1e-13)
    for n in range(small.rows):
        nxt = V[:, :, (n + 1) % small.rows]
        np.testing.assert_allclose(V[:, :, n], r[:, :, n] + small.gamma * ops.back(
            small, nxt, blocks[n]), atol=1e-9)
    # several reward columns at once give each column's values
    r2 = np.stack([r, -2.0 * r + 1.0], axis=-1)
    V2 = ops.evaluate(small, blocks, r2, tol=1e-13)
    np.testing.assert_allclose(V2[..., 0], V, atol=1e-9)
    np.testing.assert_allclose(V2[..., 1], ops.evaluate(small, blocks, r2[..., 1], 1e-13),
                               atol=1e-9)


@pytest.mark.parametrize("solver", ["gmres", "fallback only"])
def test_solve_lap_against_a_dense_solve(solver, monkeypatch):
    """``x - d A x = b`` for a random stochastic A (a lap of some chain), d = 0.99 ** 4:
    GMRES, and the fixed-point fallback alone when GMRES returns nothing."""
    if solver != "gmres":
        import scipy.sparse.linalg

        monkeypatch.setattr(scipy.sparse.linalg, "gmres", lambda op, b, **kw: (0.0 * b, 1))
    rng = np.random.default_rng(7)
    A = rng.random((12, 12))
    A /= A.sum(axis=1, keepdims=True)
    b = rng.normal(size=(4, 3))
    d = 0.99 ** 4
    x = ops.solve_lap(lambda v: (A @ v.ravel()).reshape(v.shape), b, d, tol=1e-13)
    exact = np.linalg.solve(np.eye(12) - d * A, b.ravel()).reshape(4, 3)
    np.testing.assert_allclose(x, exact, rtol=1e-10, atol=1e-10)


def test_occupancy_sums_to_the_discounted_horizon_and_matches_the_values(small):
    """sum d = 1 / (1 - gamma), and sum_s d(s) r(s) = E_start V (the adjoint identity)."""
    pi = random_tables(small, 1, 8)[0]
    blocks = ops.action_blocks(pi, 2)
    rho = small.start[:, :, 0]
    d = ops.occupancy(small, blocks, rho, tol=1e-13)
    assert d.sum() == pytest.approx(1.0 / (1.0 - small.gamma), rel=1e-10)
    r = np.random.default_rng(9).normal(size=small.shape)
    V = ops.evaluate(small, blocks, r, tol=1e-13)
    assert float((d * r).sum()) == pytest.approx(float((rho * V[:, :, 0]).sum()), rel=1e-9)
    # a start on another row: the occupancy of that row's layer starts with rho
    d1 = ops.occupancy(small, blocks, rho, tol=1e-13, start_row=1)
    assert d1.sum() == pytest.approx(1.0 / (1.0 - small.gamma), rel=1e-10)
    assert np.all(d1[:, :, 1] >= rho - 1e-15)


def _lane_swap_table(model: RoadModel) -> np.ndarray:
    """Row 0: lane 0 -> right, lanes 1 and 2 -> left; other rows stay. Per lap the lanes map
    0 -> 1, 1 -> 0, 2 -> 1: a periodic lap chain (period 2) with the class {0, 1}."""
    C, L, N = model.shape
    actions = np.ones((C, L, N), dtype=np.int64)
    actions[:, 0, 0], actions[:, 1, 0], actions[:, 2, 0] = 2, 0, 0
    table = np.zeros((C, L, N, 3))
    np.put_along_axis(table, actions[..., None], 1.0, axis=-1)
    return table


@pytest.mark.parametrize("solver", ["gmres", "fallback only"])
def test_stationary_distribution_of_a_hand_built_periodic_chain(solver, monkeypatch):
    """No traffic (p = 0: the empty configuration forever), one row: the lap chain is the lane
    map 0 -> 1 -> 0, 2 -> 1. From the uniform start the lane distribution alternates between
    (1/3, 2/3, 0) and (2/3, 1/3, 0); the long-run (Cesaro) distribution is (1/2, 1/2, 0), a
    fixed point of the lap. With "fallback only" GMRES returns nothing and the lazy chain
    alone must find it (plain laps would stop at one phase)."""
    if solver != "gmres":
        import scipy.sparse.linalg

        monkeypatch.setattr(scipy.sparse.linalg, "gmres", lambda op, b, **kw: (0.0 * b, 1))
    m = bare_model([".#."], D=1, p=0.0)
    table = _lane_swap_table(m)
    blocks = ops.action_blocks(table, 2)[..., None]
    x = ops.stationary_layer0(m, blocks, tol=1e-13, max_laps=100_000)[..., 0]
    np.testing.assert_allclose(x.sum(axis=0), [0.5, 0.5, 0.0], atol=1e-10)
    assert x[1:].sum() == 0.0  # no car ever appears
    np.testing.assert_allclose(ops.lap_forward(m, blocks, x[..., None])[..., 0], x, atol=1e-10)
    # the rates: half the steps end in the unpaved lane 1, none collides
    r = ops.long_run_rates(m, blocks, tol=1e-13, max_laps=100_000)
    assert r["off_paved"][0] == pytest.approx(0.5, abs=1e-10)
    assert r["collisions"][0] == 0.0
    assert r["reward"][0] == pytest.approx(0.5 * (0.5 + 0.5) + 0.5 * (-1.0 + 0.5), abs=1e-10)


def test_stationary_distribution_against_the_dense_lap_matrix(small):
    """An aperiodic chain with traffic: the row-0 long-run distribution is the left Perron
    vector of the lap's dense transition matrix (built column by column from the operator)."""
    table = random_tables(small, 1, 10)[0]
    blocks = ops.action_blocks(table, 2)
    C, L, _N = small.shape
    n = C * L
    cols = [ops.lap_forward(small, blocks, e.reshape(C, L)).ravel() for e in np.eye(n)]
    lap = np.column_stack(cols)  # lap @ x pushes a distribution once round the road
    w, v = np.linalg.eig(lap)
    k = int(np.argmin(np.abs(w - 1.0)))
    pi = np.real(v[:, k])
    pi /= pi.sum()
    x = ops.stationary_layer0(small, blocks[..., None], tol=1e-14, max_laps=100_000)[..., 0]
    np.testing.assert_allclose(x.ravel(), pi, atol=1e-10)


def test_rates_by_hand_without_traffic():
    """No traffic, 'stay' everywhere, lanes '.#.' on one row: each lane a third of the steps."""
    m = bare_model([".#."], D=1, p=0.0)
    C, L, N = m.shape
    table = np.zeros((C, L, N, 3))
    table[..., 1] = 1.0
    r = ops.long_run_rates(m, ops.action_blocks(table, 2)[..., None])
    np.testing.assert_allclose(r["lane_share"][:, 0], [1 / 3] * 3, atol=1e-12)
    np.testing.assert_allclose(r["features"][:, 0], [0.5 / 3, -1 / 3, 0.5 / 3, 0.5],
                               atol=1e-12)
    assert r["off_paved"][0] == pytest.approx(1 / 3, abs=1e-12)
    assert r["reward"][0] == pytest.approx(0.5, abs=1e-12)
    np.testing.assert_allclose(r["lane_off_paved"][:, 0], [0, 1 / 3, 0], atol=1e-12)


def test_rates_weights_and_one_reward_definition(small):
    """reward = the features summed = the tally weighted by step_reward; weighted rates scale
    each entry (here: the discounted finite drive's features, built from the same tally)."""
    tables = random_tables(small, 3, 11)
    blocks = ops.action_blocks(np.moveaxis(tables, 0, -2), 2)
    t = ops.long_run_tally(small, blocks)
    r = ops.rates(small, t)
    np.testing.assert_allclose(r["reward"], r["features"].sum(axis=0), atol=1e-13)
    np.testing.assert_allclose(t.mass.sum(axis=(0, 1)), 1.0, atol=1e-12)
    doubled = ops.rates(small, t, np.full(len(t.rows), 2.0))
    for key in r:
        np.testing.assert_allclose(doubled[key], 2.0 * r[key], atol=1e-13)
    assert step_reward(0.5, False) == 1.0 and step_reward(-1.0, True) == -2.0


def test_batched_long_run_rates_equal_the_model_per_policy(small):
    tables = random_tables(small, 3, 12)
    r = ops.long_run_rates(small, ops.action_blocks(np.moveaxis(tables, 0, -2), 2), tol=1e-12)
    for i, t in enumerate(tables):
        ref = small.long_run_rates(t)
        for key in ("off_paved", "collisions", "reward"):
            assert r[key][i] == pytest.approx(ref[key], abs=1e-9), key
        np.testing.assert_allclose(r["lane_share"][:, i], ref["lane_share"], atol=1e-9)
        np.testing.assert_allclose(r["features"][:, i], ref["features"], atol=1e-9)


def test_long_run_rates_inside_the_simulators_confidence_interval():
    """Expert and random policy on R3 at once: exact long-run off-paved, collision and reward
    rates against 300 simulated drives of 1,200 steps (the first 300 dropped: the start is
    forgotten within a few laps), each rate inside its 99% interval (Bonferroni over the 6)."""
    road = load_road("R3")
    model = RoadModel.from_road(road)
    C = car_space(road.lanes, road.region_length).size
    pols = [expert_policy(road.terrain, road.region_length),
            uniform_policy(road.lanes, road.region_length, C)]
    blocks = ops.action_blocks(np.stack([model.table(p) for p in pols], axis=3), 2)
    exact = ops.long_run_rates(model, blocks)
    for i, pol in enumerate(pols):
        rec = simulate_road(road, pol, 300, 1200, np.random.default_rng(20 + i),
                            record=True).records
        tail = slice(300, None)
        samples = {"off_paved": off_paved(rec.terrain[tail]).mean(axis=0),
                   "collisions": rec.collision[tail].mean(axis=0),
                   "reward": step_reward(rec.terrain[tail], rec.collision[tail]).mean(axis=0)}
        for key, s in samples.items():
            se = s.std(ddof=1) / np.sqrt(s.size)
            z = stats.norm.ppf(1 - 0.01 / (2 * 6))
            assert abs(s.mean() - exact[key][i]) <= z * se + 1e-9, (pol.name, key, s.mean(),
                                                                    exact[key][i], se)
