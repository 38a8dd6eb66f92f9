"""The batched simulator (docs/model.md section 1.2, thesis Appendix A ``simulate``) and the
expert (thesis 4.3.1): hand-checked dynamics in deterministic settings, determinism, a
chi-square test of sampled transitions against the exact traffic matrix, and the exact model's
expectations inside the simulator's confidence intervals."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from lanegame.grid.model import RoadModel
from lanegame.grid.simulator import expert_policy, simulate, simulate_road
from lanegame.grid.space import LEFT, RIGHT, STAY, Policy, car_space, uniform_policy
from lanegame.road import off_paved
from lanegame.scenarios import Road, builtin_road_names, load_road

GAMMA = 0.99


def constant_policy(lanes: int, rows: int, action: int) -> Policy:
    table = np.zeros((car_space(lanes, rows).size, lanes, rows, 3))
    table[..., action] = 1.0
    return Policy(table, ["left", "stay", "right"][action])


def one_lane_traffic_road(lane: int, rows: int = 3, terrain=None) -> Road:
    """L = D = 3 (``rows`` a multiple of 3), a car spawns every step (p = 1) in ``lane``."""
    t = np.full((rows, 3), 0.5) if terrain is None else terrain
    return Road("one-lane", t, 3, 1.0, np.eye(3)[lane])


def cfg(*cars) -> int:
    return int(car_space(len(cars), 3).index(np.array(cars)))


def drive(road, policy, episodes=50, steps=12, seed=0):
    return simulate_road(road, policy, episodes, steps, np.random.default_rng(seed), record=True)


# -- dynamics, hand-checked ------------------------------------------------------------------

def test_spawn_shift_and_reveal_with_deterministic_traffic():
    """p = 1 in lane 2: the car spawned at step 0 is in row 1, moves to row 2, reaches row D;
    from then on each step's leaving car reveals the one behind it, so the nearest car of lane 2
    stays in row D (the cars behind are hidden until then)."""
    rec = drive(one_lane_traffic_road(1), constant_policy(3, 3, STAY)).records
    assert rec.config.shape == (12, 50)
    np.testing.assert_array_equal(rec.config[0], cfg(0, 1, 0))
    np.testing.assert_array_equal(rec.config[1], cfg(0, 2, 0))
    np.testing.assert_array_equal(rec.config[2:], cfg(0, 3, 0))


def test_no_traffic_at_p_zero():
    road = Road("empty", np.full((3, 3), 0.5), 3, 0.0)
    d = drive(road, uniform_policy(3, 3, car_space(3, 3).size))
    np.testing.assert_array_equal(d.records.config, 0)
    assert not d.records.collision.any()
    np.testing.assert_allclose(d.features[:, 3], 0.5 * (1 - GAMMA ** 12) / (1 - GAMMA))


def test_collision_every_step_once_the_lane_is_full():
    """Always "left" with p = 1 in lane 1: the agent is in lane 1 after step 1 at the latest
    (clamped there), and the first car reaches row D at step 2; from then on every step
    collides."""
    rec = drive(one_lane_traffic_road(0), constant_policy(3, 3, LEFT)).records
    t = np.arange(12)[:, None]
    np.testing.assert_array_equal(rec.lane, np.maximum(rec.prev_lane[:1] - t - 1, 0))
    np.testing.assert_array_equal(rec.collision, np.broadcast_to(t >= 2, rec.collision.shape))


def test_stay_collides_and_expert_dodges():
    road = one_lane_traffic_road(0)
    stay = drive(road, constant_policy(3, 3, STAY), episodes=60).records
    start = stay.prev_lane[0]
    assert {0, 1, 2} <= set(start.tolist())
    in_lane_1 = start == 0
    assert stay.collision[2:, in_lane_1].all()
    assert not stay.collision[:2].any() and not stay.collision[:, ~in_lane_1].any()

    exp = drive(road, expert_policy(road.terrain, 3), episodes=60).records
    assert not exp.collision.any()
    first = exp.prev_lane[0] == 0
    assert first.any()
    # all lanes paved: stays in lane 1 until the car reaches row D at step 2, then dodges right
    np.testing.assert_array_equal(exp.lane[:2, first], 0)
    np.testing.assert_array_equal(exp.action[2, first], RIGHT)
    np.testing.assert_array_equal(exp.lane[2:, first], 1)


def test_clamping_at_the_edge_lanes():
    road = Road("wide", np.full((3, 4), 0.5), 3, 0.5)
    for action, expect in ((LEFT, lambda p: np.maximum(p - 1, 0)),
                           (RIGHT, lambda p: np.minimum(p + 1, 3))):
        rec = drive(road, constant_policy(4, 3, action), steps=6).records
        np.testing.assert_array_equal(rec.lane, expect(rec.prev_lane))
        np.testing.assert_array_equal(rec.prev_lane[1:], rec.lane[:-1])
    left = drive(road, constant_policy(4, 3, LEFT), steps=6).records
    np.testing.assert_array_equal(left.lane[3:], 0)  # left in lane 1 stays in lane 1


def test_terrain_wraps_on_a_cyclic_road():
    terrain = (np.arange(18).reshape(6, 3) / 20.0) - 0.5  # distinct values, N = 6, D = 3
    road = Road("wrap", terrain, 3, 0.5)
    d = drive(road, constant_policy(3, 3, STAY), episodes=5, steps=20)
    rec = d.records
    t = np.arange(20)
    np.testing.assert_array_equal(rec.row, np.broadcast_to((t % 6)[:, None], rec.row.shape))
    np.testing.assert_array_equal(rec.region, rec.row // 3)
    np.testing.assert_allclose(rec.terrain, terrain[t % 6][:, rec.lane[0]], rtol=1e-6)
    np.testing.assert_array_equal(rec.terrain[6:], rec.terrain[:-6])  # period N


def test_features_are_the_discounted_sums_of_the_records():
    road = load_road("road6")
    d = drive(road, uniform_policy(5, 5, 1546), episodes=40, steps=50, seed=3)
    rec = d.records
    g = GAMMA ** np.arange(50)[:, None]
    for j in range(5):
        lane_j = np.where(rec.lane == j, road.terrain[rec.row, j], 0.0)
        np.testing.assert_allclose(d.features[:, j], (g * lane_j).sum(0), atol=1e-12)
    coll = np.where(rec.collision, -1.0, 0.5)
    np.testing.assert_allclose(d.features[:, 5], (g * coll).sum(0), atol=1e-12)
    # a collision is a car in row D of the lane the step ends in
    cars = car_space(5, 5).configs[rec.config]  # (T, E, L)
    np.testing.assert_array_equal(
        rec.collision, np.take_along_axis(cars, rec.lane[..., None].astype(int), -1)[..., 0] == 5)


def test_determinism():
    road = load_road("road1")
    pol = uniform_policy(5, 5, 1546)
    a = drive(road, pol, steps=30, seed=7)
    b = drive(road, pol, steps=30, seed=7)
    c = drive(road, pol, steps=30, seed=8)
    np.testing.assert_array_equal(a.features, b.features)
    for name in ("lane", "config", "action", "collision"):
        np.testing.assert_array_equal(getattr(a.records, name), getattr(b.records, name))
    assert not np.array_equal(a.features, c.features)
    assert not np.array_equal(a.records.config, c.records.config)


def test_policy_must_fit_the_road():
    with pytest.raises(ValueError, match="does not fit"):
        simulate(np.full((5, 5), 0.5), 5, 0.5, None, constant_policy(3, 3, STAY), 2, 2,
                 np.random.default_rng(0))


# -- chi-square: sampled transitions against the traffic matrix ------------------------------

def merged_chisquare(observed: np.ndarray, expected: np.ndarray) -> float:
    """Chi-square p-value after pooling the cells with expected count < 5."""
    order = np.argsort(expected)
    obs, exp = observed[order].astype(float), expected[order]
    small = exp < 5
    if small.any():
        obs = np.concatenate([[obs[small].sum()], obs[~small]])
        exp = np.concatenate([[exp[small].sum()], exp[~small]])
        if exp[0] < 5 and len(exp) > 2:  # pooled cell still small: join the next one
            obs = np.concatenate([[obs[0] + obs[1]], obs[2:]])
            exp = np.concatenate([[exp[0] + exp[1]], exp[2:]])
    if len(exp) < 2:
        return 1.0
    return float(stats.chisquare(obs, exp * obs.sum() / exp.sum()).pvalue)


@pytest.mark.parametrize("road", [
    load_road("R1"),
    Road("tiny", np.full((3, 3), 0.5), 3, 0.6, np.array([0.5, 0.3, 0.2])),
], ids=["R1", "L3D3-skewed"])
def test_chi_square_of_sampled_transitions(road):
    model = RoadModel.from_road(road)
    P = model.traffic
    d = drive(road, uniform_policy(road.lanes, road.region_length, model.n_configs),
              episodes=200, steps=1500, seed=11)
    cfg_now = d.records.config[:-1].ravel().astype(np.int64)
    cfg_next = d.records.config[1:].ravel().astype(np.int64)
    C = model.n_configs
    counts = np.bincount(cfg_now * C + cfg_next, minlength=C * C).reshape(C, C)
    # every sampled transition is possible in the model
    assert (P.toarray()[counts > 0] > 0).all()
    visits = counts.sum(axis=1)
    reveal = np.flatnonzero((model.space.configs == road.region_length).any(axis=1))
    top = list(np.argsort(visits)[::-1][:6])
    top += [c for c in reveal[np.argsort(visits[reveal])[::-1]] if c not in top][:4]
    assert any(c in reveal for c in top)  # rows with a possible hidden car are tested
    for c in top:
        row = P[c].toarray().ravel()
        support = row > 0
        p = merged_chisquare(counts[c, support], row[support] * visits[c])
        assert p > 1e-3, (c, model.space.configs[c], visits[c], p)


# -- the exact model inside the simulator's confidence intervals -----------------------------

def assert_inside_ci(samples: np.ndarray, exact: np.ndarray, span: np.ndarray, label: str,
                     level: float = 0.99, bias: float = 0.0):
    """Each column's mean within the two-sided ``level`` confidence interval of the exact value,
    Bonferroni-corrected over the columns (so ``level`` holds for the family); ``bias`` bounds
    a known difference between what the samples estimate and ``exact`` (truncation).

    A column with zero sample variance (up to rounding; e.g. no_collision of a driver that
    never collides) is compared directly: if every one of the E episodes gave v, an episode
    deviates with probability q <= -ln(1 - level) / E at that level, so
    |exact - v| <= q * span, where span is the largest possible deviation of one episode."""
    E, m = samples.shape
    mean = samples.mean(axis=0)
    se = samples.std(axis=0, ddof=1) / np.sqrt(E)
    z = stats.norm.ppf(1 - (1 - level) / (2 * m))
    for j in range(m):
        tol = bias + 1e-9 * max(1.0, abs(mean[j]))  # rounding of sums over 1e3 steps
        if se[j] <= 1e-12 * max(1.0, abs(mean[j])):
            bound = tol - np.log(1 - level) / E * span[j]
            assert abs(exact[j] - mean[j]) <= bound, (label, j, mean[j], exact[j])
        else:
            assert abs(exact[j] - mean[j]) <= z * se[j] + tol, (label, j, mean[j], exact[j],
                                                                 se[j])


def compare_exact_and_simulated(road, policy, episodes, steps, seed):
    model = RoadModel.from_road(road)
    fh = model.finite_horizon(policy, steps)
    d = simulate_road(road, policy, episodes, steps, np.random.default_rng(seed), record=True)
    off = off_paved(d.records.terrain).mean(axis=0)
    coll = d.records.collision.mean(axis=0)
    samples = np.column_stack([d.features, off, coll])
    exact = np.concatenate([fh["features"], [fh["off_paved"], fh["collisions"]]])
    horizon = (1 - GAMMA ** steps) / (1 - GAMMA)
    span = np.array([2 * horizon] * road.lanes + [1.5 * horizon, 1.0, 1.0])
    assert_inside_ci(samples, exact, span, f"{road.name}/{policy.name}")
    # per-lane time share, off-paved and collisions (split by the lane the step ends in)
    lanes = np.arange(road.lanes)[:, None, None]
    ends = d.records.lane[None] == lanes  # (L, T, E)
    per_lane = np.concatenate([
        ends.mean(axis=1),
        (ends & off_paved(d.records.terrain[None])).mean(axis=1),
        (ends & d.records.collision[None]).mean(axis=1)]).T
    exact_lane = np.concatenate([fh["lane_share"], fh["lane_off_paved"], fh["lane_collisions"]])
    assert_inside_ci(per_lane, exact_lane, np.ones(3 * road.lanes), f"{road.name}/lanes")
    return model, d


@pytest.mark.parametrize("name", ["R1", "R3", "R7", "road6"])
@pytest.mark.parametrize("kind", ["expert", "random"])
def test_exact_finite_horizon_inside_simulator_ci(name, kind):
    road = load_road(name)
    policy = (expert_policy(road.terrain, road.region_length) if kind == "expert"
              else uniform_policy(road.lanes, road.region_length, 1546))
    compare_exact_and_simulated(road, policy, episodes=3000, steps=200, seed=2024)


@pytest.mark.parametrize("name,kind", [("R3", "expert"), ("road6", "random")])
def test_exact_feature_expectations_inside_simulator_ci(name, kind):
    """T = 2000 steps: gamma^T ~ 2e-9, so the truncated sums estimate the infinite mu."""
    road = load_road(name)
    policy = (expert_policy(road.terrain, road.region_length) if kind == "expert"
              else uniform_policy(road.lanes, road.region_length, 1546))
    mu = RoadModel.from_road(road).feature_expectations(policy)
    d = simulate_road(road, policy, 800, 2000, np.random.default_rng(5))
    truncation = GAMMA ** 2000 / (1 - GAMMA)  # |phi| <= 1
    assert_inside_ci(d.features, mu, np.full(road.lanes + 1, 200.0), f"{name}/{kind}/mu",
                     bias=truncation)


# -- the expert (thesis 4.3.1) ---------------------------------------------------------------

def expert_row(name: str, lane: int, cars, row: int = 0) -> np.ndarray:
    road = load_road(name)
    table = expert_policy(road.terrain, road.region_length).table
    return table[int(car_space(5, 5).index(np.array(cars))), lane, row]


def test_expert_leaves_unpaved_lane_for_a_paved_neighbour():
    # R3 "#.#.#": lane 3 unpaved, lanes 2 and 4 paved; no impending collision
    np.testing.assert_allclose(expert_row("R3", 2, [0, 0, 0, 0, 0]), [0.5, 0, 0.5])
    np.testing.assert_allclose(expert_row("R3", 2, [0, 0, 3, 0, 1]), [0.5, 0, 0.5])
    # lane 2 has a car in row D: only lane 4 is safe
    np.testing.assert_allclose(expert_row("R3", 2, [0, 5, 0, 0, 0]), [0, 0, 1])
    # on paved lane 2 with unpaved neighbours it stays
    np.testing.assert_allclose(expert_row("R3", 1, [0, 0, 0, 0, 0]), [0, 1, 0])
    # equal terrain is no reason to move (R1, all paved)
    np.testing.assert_allclose(expert_row("R1", 2, [0, 0, 2, 0, 0]), [0, 1, 0])


def test_expert_dodges_toward_better_terrain():
    # R5 "#..##": in lane 3 with a car in row D, lane 2 (paved) beats lane 4 (unpaved)
    np.testing.assert_allclose(expert_row("R5", 2, [0, 0, 5, 0, 0]), [1, 0, 0])
    # R6 "##.##": both sides unpaved, the dodge still happens (ties split)
    np.testing.assert_allclose(expert_row("R6", 2, [0, 1, 5, 0, 0]), [0.5, 0, 0.5])
    # at the edge the only side is taken
    np.testing.assert_allclose(expert_row("R1", 0, [5, 0, 0, 0, 0]), [0, 0, 1])
    np.testing.assert_allclose(expert_row("R1", 4, [0, 0, 0, 0, 5]), [1, 0, 0])
    # R7 row 4 "..###": from lane 3 the dodge goes to paved lane 2, on the row being driven
    np.testing.assert_allclose(expert_row("R7", 2, [0, 0, 5, 0, 0], row=3), [1, 0, 0])


@pytest.mark.parametrize("name", builtin_road_names())
def test_expert_never_collides(name):
    road = load_road(name)
    model = RoadModel.from_road(road)
    expert = expert_policy(road.terrain, road.region_length)
    assert model.long_run_rates(expert)["collisions"] == 0.0
    # while the random policy does (p / L per step on every road with uniform traffic)
    rand = model.long_run_rates(uniform_policy(5, road.region_length, 1546))
    assert rand["collisions"] == pytest.approx(road.spawn_probability / road.lanes, abs=1e-9)


def test_long_run_rates_inside_simulator_ci():
    """Exact per-step rates on the cyclic road against long drives (the first 500 steps, which
    still remember the start, dropped; 0.99 ** 500 and the traffic's D-step memory make the
    remaining bias negligible)."""
    road = load_road("road6")
    model = RoadModel.from_road(road)
    expert = expert_policy(road.terrain, road.region_length)
    rates = model.long_run_rates(expert)
    rec = simulate_road(road, expert, 200, 3500, np.random.default_rng(9), record=True).records
    tail = slice(500, None)
    samples = np.column_stack([off_paved(rec.terrain[tail]).mean(0)]
                              + [(rec.lane[tail] == j).mean(0) for j in range(road.lanes)])
    exact = np.concatenate([[rates["off_paved"]], rates["lane_share"]])
    assert_inside_ci(samples, exact, np.ones(road.lanes + 1), "road6/expert/long-run")
