"""The Phase 1 learner contract (lanegame.learning.learners): every registered learner is
``learn(model, demonstrations, config, rng) -> LearnerResult`` with a policy of distributions,
its documented value and a trace of the documented shapes; the stepped MWAL is ``mwal`` bit
for bit; MWAL reaches the known value of a small game; the learning layer imports only the
grid, the road and the bottom modules."""

from __future__ import annotations

import ast
import json
import math
from pathlib import Path

import numpy as np
import pytest

import lanegame.learning as learning
from lanegame.errors import SettingError
from lanegame.grid import RoadModel, expert_policy, simulate_road
from lanegame.learning import (
    Demonstrations,
    ExactResponder,
    Iterate,
    Learner,
    LearnerConfig,
    LearnerResult,
    MWALSolver,
    StateActions,
    game_value,
    get_learner,
    learner_names,
    lpal,
    mwal,
    mwal_regret_bound,
)
from lanegame.learning.montecarlo import MCConfig, Samples
from lanegame.scenarios import road_from_toml_text

LEARNERS = learner_names()

TINY = ('name = "tiny"\nlanes = 3\nregion_length = 3\nspawn_probability = 0.5\n'
        'terrain = """\n#..\n.#.\n..#\n"""\n')


@pytest.fixture(scope="module")
def tiny():
    road = road_from_toml_text(TINY, "<tiny>")
    model = RoadModel.from_road(road)
    expert = expert_policy(road.terrain, road.region_length)
    drive = simulate_road(road, expert, 20, 200, np.random.default_rng(4), record=True)
    demos = Demonstrations.from_features(drive.features, drive.records)
    return road, model, demos


@pytest.fixture(scope="module")
def results(tiny):
    _, model, demos = tiny
    cfg = LearnerConfig(iterations=12, label="tiny")
    return {name: get_learner(name)(model, demos, cfg, np.random.default_rng(0))
            for name in LEARNERS}


def test_the_registry_names_the_four_learners_and_their_capabilities():
    assert LEARNERS == ("mwal", "lpal", "projection", "bc")
    caps = {name: (get_learner(name).needs_records, get_learner(name).solves_lp,
                   get_learner(name).hedge_step, get_learner(name).solver) for name in LEARNERS}
    assert caps == {"mwal": (False, False, True, None), "lpal": (False, True, False, "lp"),
                    "projection": (False, False, False, None),
                    "bc": (True, False, False, "counts")}
    for name in LEARNERS:
        learner = get_learner(name)
        assert isinstance(learner, Learner) and learner.name == name


@pytest.mark.parametrize("name", ["", "MWAL", "random", None])
def test_an_unknown_learner_is_a_setting_error(name):
    with pytest.raises(SettingError) as err:
        get_learner(name)  # type: ignore[arg-type]
    assert err.value.setting == "learner"
    assert "mwal, lpal, projection, bc" in err.value.problem


@pytest.mark.parametrize("name", LEARNERS)
def test_every_learner_keeps_the_contract(tiny, results, name):
    _, model, demos = tiny
    res = results[name]
    assert isinstance(res, LearnerResult) and res.learner == name
    # the policy: one action distribution per state of the basis road
    table = res.policy.table
    assert table.shape == model.shape + (3,)
    assert (table >= 0).all()
    np.testing.assert_allclose(table.sum(axis=-1), 1.0, atol=1e-12)
    assert 0.0 <= res.policy.meta["filled_share"] <= 1.0
    # the value: finite for the game learners, NaN for behaviour cloning
    assert math.isnan(res.value) if name == "bc" else math.isfinite(res.value)
    # the trace: T entries, (T,), (T, k), (T,); empty for LPAL and BC
    T, k = res.iterations, model.n_features
    assert len(res.trace) == T
    assert res.trace.game_values.shape == (T,)
    assert res.trace.weights.shape == (T, k)
    assert res.trace.mixture_weights.shape == (T,)
    if T:
        assert res.trace.mixture_weights.sum() == pytest.approx(1.0)
        assert (res.trace.mixture_weights >= 0).all()
        assert np.isfinite(res.trace.game_values).all()
        assert res.value == res.trace.game_values[-1]
    low, high = {"mwal": (12, 12), "projection": (1, 12), "lpal": (0, 0), "bc": (0, 0)}[name]
    assert low <= T <= high
    # what a run records beside the policy is JSON
    rec = res.record()
    assert json.loads(json.dumps(rec)) == rec
    assert ("game_values" in rec) == (T > 0)


def test_the_values_are_the_learners_guarantees(tiny, results):
    """With exact best responses MWAL's and projection's value is the game value of their
    stationary policy's exact mu; LPAL's is v*, which its policy attains and nobody beats."""
    _, model, demos = tiny
    v_star = results["lpal"].value
    assert v_star == pytest.approx(lpal(model, demos.mu_E).value, abs=1e-12)
    for name in ("mwal", "projection", "lpal"):
        res = results[name]
        exact = game_value(model.feature_expectations(res.policy), demos.mu_E)
        assert exact == pytest.approx(res.value, abs=2e-6)
        assert res.value <= v_star + 1e-6
    mwal_gap = v_star - results["mwal"].value
    assert mwal_gap <= mwal_regret_bound(model.n_features, 12, model.gamma)


def test_the_game_learners_weights(tiny, results):
    _, model, demos = tiny
    w = results["mwal"].trace.weights  # nature's Hedge weights: on the simplex, uniform first
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(w[0], 1.0 / model.n_features)
    np.testing.assert_allclose(results["mwal"].trace.mixture_weights, 1.0 / 12)
    p = results["projection"].trace  # projection answers mu_E - mubar after the first
    assert len(p) >= 2
    first_mu = ExactResponder(model)(p.weights[0]).mu
    np.testing.assert_allclose(p.weights[1], demos.mu_E - first_mu, atol=1e-9)


def test_the_learners_are_the_functions_they_wrap(tiny, results):
    _, model, demos = tiny
    direct = mwal(model, demos.mu_E, 12)
    np.testing.assert_array_equal(direct.policy.table, results["mwal"].policy.table)
    np.testing.assert_array_equal(direct.game_values, results["mwal"].trace.game_values)
    assert results["mwal"].policy.name == "mwal:tiny"
    assert results["mwal"].record() == {"game_values": direct.game_values.tolist(),
                                        "step_size": "tuned"}


def test_behaviour_cloning_needs_state_actions(tiny):
    _, model, demos = tiny
    bare = Demonstrations(demos.mu_E)
    with pytest.raises(SettingError) as err:
        get_learner("bc")(model, bare, LearnerConfig(), np.random.default_rng(0))
    assert err.value.setting == "learner"
    # the game learners read mu_E only
    a = get_learner("projection")(model, bare, LearnerConfig(iterations=3),
                                  np.random.default_rng(0))
    assert a.iterations >= 1


def test_demonstrations_check_their_arrays():
    with pytest.raises(ValueError):
        Demonstrations(np.zeros((2, 4)))
    with pytest.raises(ValueError):
        Demonstrations(np.array([0.0, np.nan]))
    with pytest.raises(ValueError):
        StateActions(np.zeros(3), np.zeros(3), np.zeros(2), np.zeros(3))
    assert StateActions.of(None) is None
    d = Demonstrations.from_features(np.array([[1.0, 2.0], [3.0, 4.0]]))
    np.testing.assert_array_equal(d.mu_E, [2.0, 3.0])
    assert d.state_actions is None


@pytest.mark.parametrize("field, value", [
    ("iterations", 0), ("iterations", 2.5), ("step_size", "fast"), ("eta", 0.0),
    ("solver", "lp"), ("solver", "mc"),
])
def test_config_errors_name_the_setting(field, value):
    with pytest.raises(SettingError) as err:
        LearnerConfig(**{field: value})
    assert err.value.setting == field


def test_mwal_with_monte_carlo_best_responses_draws_from_rng(tiny):
    """The rng of the contract feeds the Monte Carlo best responses: the same seed gives the
    same result, and the sampler is the only way to the road."""
    road, model, demos = tiny

    def sampler(table, episodes, steps, rng):
        from lanegame.grid.space import Policy, collision_value

        rec = simulate_road(road, Policy(table, "mc"), episodes, steps, rng, model.gamma,
                            record=True).records
        feats = np.zeros(rec.lane.shape + (road.lanes + 1,))
        np.put_along_axis(feats, rec.lane[..., None].astype(np.int64),
                          rec.terrain[..., None].astype(np.float64), axis=-1)
        feats[..., road.lanes] = collision_value(rec.collision)
        return Samples(rec.config, rec.prev_lane, rec.row, rec.action, feats)

    cfg = LearnerConfig(iterations=2, solver="mc", sampler=sampler,
                        mc=MCConfig(episodes=3, steps=20, mu_episodes=4, mu_steps=50))
    a, b = (get_learner("mwal")(model, demos, cfg, np.random.default_rng(9)) for _ in "ab")
    np.testing.assert_array_equal(a.policy.table, b.policy.table)
    np.testing.assert_array_equal(a.trace.game_values, b.trace.game_values)
    assert a.iterations == 2 and a.detail is not None and a.detail.info["solver"] == "mc"


# -- MWAL stepped ---------------------------------------------------------------------------
@pytest.mark.parametrize("step_size, eta", [("tuned", None), ("thesis", None),
                                            ("optimistic", None), ("tuned", 0.3)])
def test_stepped_mwal_is_mwal_bit_for_bit(tiny, step_size, eta):
    _, model, demos = tiny
    T = 9
    ref = mwal(model, demos.mu_E, T, step_size=step_size, eta=eta)
    solver = MWALSolver(model, demos.mu_E, T, step_size=step_size, eta=eta)
    seen = []
    while not solver.done:
        seen.append(solver.weights.copy())
        solver.step()
    assert solver.iteration == T
    res = solver.result()
    np.testing.assert_array_equal(res.policy.table, ref.policy.table)
    for name in ("mu", "iterate_mu", "game_values", "weights"):
        np.testing.assert_array_equal(getattr(res, name), getattr(ref, name))
    np.testing.assert_array_equal(res.mixture.actions, ref.mixture.actions)
    np.testing.assert_array_equal(res.mixture.weights, ref.mixture.weights)
    assert res.info == ref.info and res.evaluations == ref.evaluations
    if step_size != "optimistic":  # plain Hedge answers nature's current weights
        np.testing.assert_array_equal(np.stack(seen), ref.weights)
    with pytest.raises(RuntimeError):
        solver.step()


def test_mwal_result_midway_is_the_mixture_so_far(tiny):
    _, model, demos = tiny
    solver = MWALSolver(model, demos.mu_E, 10)
    with pytest.raises(RuntimeError):
        solver.result()
    for _ in range(4):
        solver.step()
    part = solver.result()
    assert len(part.mixture) == 4 and part.game_values.shape == (4,)
    np.testing.assert_allclose(part.mu, part.iterate_mu.mean(axis=0), atol=1e-8)


class _OneShotGame:
    """A one-state, one-step decision (gamma = 0) as a model: action 0 earns the features
    ``mu[0]``, action 2 ``mu[1]`` (action 1 is never a best response). MWAL against it is
    Hedge against the matrix game ``max_p min_i (p mu[0] + (1 - p) mu[1])_i``."""

    name, gamma, n_features, shape = "one-shot", 0.0, 2, (1, 1, 1)

    def __init__(self, mu: np.ndarray):
        self.mu = mu

    def occupancy(self, table):
        return np.ones(self.shape)

    def feature_expectations(self, policy):
        t = policy.table[0, 0, 0]
        return t[0] * self.mu[0] + t[1] * self.mu.mean(axis=0) + t[2] * self.mu[1]


class _OneShotResponder:
    name = "exact"

    def __init__(self, mu: np.ndarray):
        self.mu = mu

    def __call__(self, weights):
        a = int(np.argmax(self.mu @ weights))  # the best pure strategy, ties to the first
        return Iterate(np.full((1, 1, 1), 2 * a, dtype=np.int8), 0.0, self.mu[a], 0)


@pytest.mark.parametrize("step_size, T, tol", [("thesis", 2000, None), ("tuned", 1000, 0.01)])
def test_mwal_reaches_the_known_value_of_a_small_game(step_size, T, tol):
    """Features (2, -1) for one action and (-1, 1) for the other, mu_E = 0: the max-min value
    is 1/5 at p = 2/5 (2p - (1-p) = -p + (1-p)). Nobody beats it; the thesis step is within
    Hedge's regret bound of it, the tuned step within 0.01 (0.006 measured), and the gap
    shrinks with T."""
    mu = np.array([[2.0, -1.0], [-1.0, 1.0]])
    model = _OneShotGame(mu)
    gaps = []
    for horizon in (T // 10, T):
        res = mwal(model, np.zeros(2), horizon, _OneShotResponder(mu),  # type: ignore[arg-type]
                   step_size)
        gaps.append(0.2 - res.game_values[-1])
    assert gaps[1] >= -1e-12
    assert gaps[1] <= (mwal_regret_bound(2, T, 0.0) if tol is None else tol)
    assert gaps[1] < gaps[0] / 2
    # the stationary policy is the mixture: action 0 with probability near 2/5
    assert game_value(res.mu, np.zeros(2)) == pytest.approx(res.game_values[-1], abs=1e-12)
    assert res.policy.table[0, 0, 0, 0] == pytest.approx(0.4, abs=0.01)


# -- layering ---------------------------------------------------------------------------------
def test_the_learning_layer_imports_only_grid_road_and_the_bottom():
    """Lazy imports inside functions included: learning sees the model, never a simulator
    adapter, a pipeline or a demonstration store."""
    allowed = {"learning", "grid", "road", "errors", "seeds", "stats"}
    root = Path(learning.__file__).resolve().parent
    for path in sorted(root.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                if node.level == 1:
                    continue  # within learning
                mod = ("lanegame." + (node.module or "") if node.level == 2
                       else node.module or "")
            elif isinstance(node, ast.Import):
                mods = [a.name for a in node.names if a.name.startswith("lanegame")]
                mod = mods[0] if mods else ""
            else:
                continue
            if mod.startswith("lanegame"):
                layer = (mod.split(".") + [""])[1]
                assert layer in allowed, f"{path.name} imports {mod}"


def test_registration_refuses_a_taken_name_and_a_non_learner():
    from lanegame.learning import FunctionLearner, register, unregister

    with pytest.raises(ValueError, match="'mwal' is registered already"):
        register(FunctionLearner("mwal", get_learner("lpal").learn))
    with pytest.raises(TypeError, match="learner contract"):
        register(get_learner("mwal").learn)  # type: ignore[arg-type]  # a bare function
    assert learner_names() == ("mwal", "lpal", "projection", "bc")
    toy = register(FunctionLearner("toy", get_learner("lpal").learn, solver="lp"))
    try:
        assert learner_names()[-1] == "toy" and get_learner("toy") is toy
    finally:
        unregister("toy")
    assert "toy" not in learner_names()
