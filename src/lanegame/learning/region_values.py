"""Region values of Phase 2 (thesis Algorithm 3, Appendix B; docs/model.md sections 4.2-4.4
and 4.7): what :func:`lanegame.learning.composition.compose` feeds its Hedge updates.

Region values are in the thesis's normalised unit ``V_r = (v_r + D) / (2 D)``, where ``v_r`` is
the expected sum of all features over one pass through region ``r`` with the discount restarted
at the region's entry, averaged over the policy's discounted distribution of entry states into
the region (docs/model.md section 4.2).

- :func:`region_values_alone`: the thesis's values, each primitive driven alone over the whole
  road (docs/model.md section 6, item 5).
- :func:`counterfactual_values`: the composite with region ``r`` switched to primitive ``i``,
  by one batched D-row backward pass per region from the composite's values at the region's
  exit (docs/model.md section 4.4); :func:`counterfactual_values_full` is the exact
  alternative (one full evaluation per pair) used in the tests.
- :class:`ExactComposite`: the composite's values and occupancy tracked across refreshes
  (warm-started sweeps with a checked error bound, exact solves as fallback).
- :func:`mc_region_values`: Monte Carlo values with the thesis's settings (docs/model.md
  section 4.7), from the grid simulator or any sampler.
- the pieces the composition's exact refresh assembles per round (docs/model.md section 4.4):
  :func:`summed_reward` (a policy's expected step reward), :func:`region_entries` (its entry
  distributions), :func:`composite_local_values` (the composite's own region values) and
  :func:`basis_blocks` with :func:`counterfactual_from_blocks` (the counterfactual advantages
  from blocks built once per composition). The mixture of the primitives under the weights
  is the composition's (:mod:`lanegame.learning.composition`).

Every exact quantity here is built from :mod:`lanegame.grid.operators`. Shapes: C car
configurations, L lanes, N road rows, D rows per region, R regions, n primitives.
"""

from __future__ import annotations

import numpy as np

from ..grid import operators as ops
from ..grid.model import RoadModel
from ..grid.operators import action_blocks
from ..grid.space import Policy, mix_policies, step_reward
from ..seeds import generator

# ---------------------------------------------------------------------------------------------
# Exact region values


def summed_reward(model: RoadModel, table: np.ndarray) -> np.ndarray:
    """Expected immediate reward with all features weighted one (the reward per step of
    :func:`lanegame.grid.space.step_reward`, in expectation over the policy), (C, L, N)."""
    return model.policy_features(table).sum(axis=-1)


def _normalise(v: np.ndarray, D: int) -> np.ndarray:
    """Thesis normalisation per pass (module docstring): ``(v + D) / (2 D)``."""
    return (np.asarray(v) + D) / (2.0 * D)


def region_entries(model: RoadModel, occupancy: np.ndarray) -> np.ndarray:
    """Normalised discounted entry distributions into each region, (C, L, R)."""
    D = model.region_length
    e = occupancy[:, :, ::D]
    return e / e.sum(axis=(0, 1), keepdims=True)


def _local_pass(model: RoadModel, pi_rows: np.ndarray, r_rows: np.ndarray,
                exit_values: np.ndarray | None = None) -> np.ndarray:
    """Backward pass over one region's D rows for ``m`` columns at once.

    ``pi_rows`` (D, 3, C, L, m) the policy rows' action blocks (:func:`action_blocks`),
    ``r_rows`` (D, C, L, m) immediate rewards, ``exit_values`` (C, L, m) values after the
    region (zero: the region-local pass with the discount restarted at the entry). Returns
    values at the region's first row (C, L, m)."""
    X = np.zeros(r_rows.shape[1:]) if exit_values is None else exit_values
    return ops.back_pass(model, pi_rows, r_rows, X)


def region_values_alone(model: RoadModel, tables: np.ndarray) -> np.ndarray:
    """Thesis region values (docs/model.md section 6, item 5): each policy driven alone over
    the whole road.

    ``tables`` (m, C, L, N, 3). Returns ``V[i, r]`` (m, R) in the normalised unit."""
    D, R = model.region_length, model.n_regions
    out = np.empty((tables.shape[0], R))
    for i, t in enumerate(tables):
        e = region_entries(model, model.occupancy(t))  # (C, L, R)
        rew = summed_reward(model, t)
        for r in range(R):
            rows = slice(r * D, (r + 1) * D)
            w = _local_pass(model, action_blocks(t[:, :, rows, None], 2),
                            np.moveaxis(rew[:, :, rows, None], 2, 0))[..., 0]
            out[i, r] = (e[:, :, r] * w).sum()
    return _normalise(out, D)


def composite_local_values(model, pi_rows, rew, entries) -> np.ndarray:
    """Region-local values of one road policy, normalised, (R,): ``pi_rows`` (N, 3, C, L) its
    action blocks per row, ``rew`` (C, L, N) its immediate rewards."""
    D, R = model.region_length, model.n_regions
    C, L, _N = model.shape
    # regions side by side as columns: (D, 3, C, L, R)
    pr = np.ascontiguousarray(pi_rows.reshape(R, D, 3, C, L).transpose(1, 2, 3, 4, 0))
    rr = rew.reshape(C, L, R, D).transpose(3, 0, 1, 2)
    w = _local_pass(model, pr, rr)  # (C, L, R)
    return _normalise((entries * w).sum(axis=(0, 1)), D)


def basis_blocks(basis_rows: np.ndarray, basis_rew: np.ndarray, R: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The constant inputs of :func:`counterfactual_from_blocks` from those of
    :func:`counterfactual_values`: action blocks (D, 3, C, L, 1, n) and rewards per region
    row (D, C, L, R, n), contiguous."""
    C, L, N, n = basis_rew.shape
    D = N // R
    rows = action_blocks(basis_rows, 2)[:, :, :, :, None]  # the same rows in every region
    rew = np.ascontiguousarray(basis_rew.reshape(C, L, R, D, n).transpose(3, 0, 1, 2, 4))
    return rows, rew


def counterfactual_values(model: RoadModel, basis_rows: np.ndarray, basis_rew: np.ndarray,
                          V: np.ndarray, entries: np.ndarray) -> np.ndarray:
    """One-pass counterfactual advantages ``A[r, i]`` (R, n), in raw value units.

    ``basis_rows`` (C, L, D, n, 3) the primitives' tables over one region's rows (a basis
    policy has period D), ``basis_rew`` (C, L, N, n) their immediate summed rewards on the
    road, ``V`` (C, L, N) the composite's values, ``entries`` (C, L, R) its normalised entry
    distributions. ``A[r, i] = E_e[Q_{r,i} - V]`` where ``Q_{r,i}`` drives region r with pi_i
    and then the composite (module docstring)."""
    rows, rew = basis_blocks(basis_rows, basis_rew, model.n_regions)
    return counterfactual_from_blocks(model, rows, rew, V, entries)


def counterfactual_from_blocks(model: RoadModel, rows: np.ndarray, rew: np.ndarray,
                    V: np.ndarray | None, entries: np.ndarray) -> np.ndarray:
    """:func:`counterfactual_values` on the blocks of :func:`basis_blocks` (computed once
    per composition: the primitives never change). ``V`` is Optional only because the
    composite's tracker returns no values when none were asked for."""
    if V is None:
        raise ValueError("counterfactual values need the composite's values V")
    D, R = model.region_length, model.n_regions
    N = model.rows
    n = rows.shape[-1]
    exit_rows = (np.arange(R) + 1) * D % N
    X = np.repeat(V[:, :, exit_rows][:, :, :, None], n, axis=3)  # (C, L, R, n)
    X = ops.back_pass(model, rows, rew, X)
    entry_V = V[:, :, ::D]  # (C, L, R)
    return np.einsum("clr,clri->ri", entries, X - entry_V[..., None])


def counterfactual_values_full(model: RoadModel, basis: list[Policy], weights: np.ndarray
                               ) -> np.ndarray:
    """Exact alternative (small roads, tests): for every (region r, policy i) evaluate the
    whole road policy "composite with region r switched to pi_i" and return the gain of the
    switch from the composite's entry distribution into region r, ``A[r, i]`` (R, n): the
    one-pass quantity of :func:`counterfactual_values` plus the effect of changed revisits."""
    D, R, N = model.region_length, model.n_regions, model.rows
    comp = model.table(mix_policies(basis, weights, N))
    V = model.evaluate(comp, summed_reward(model, comp))
    e = region_entries(model, model.occupancy(comp))
    out = np.empty((R, len(basis)))
    for r in range(R):
        for i in range(len(basis)):
            w = np.array(weights, dtype=float)
            w[r] = 0.0
            w[r, i] = 1.0
            t = model.table(mix_policies(basis, w, N))
            Vs = model.evaluate(t, summed_reward(model, t))
            out[r, i] = (e[:, :, r] * (Vs[:, :, r * D] - V[:, :, r * D])).sum()
    return out


def _occupancy_warm(model: RoadModel, rows: np.ndarray, x0: np.ndarray | None, tol: float
                    ) -> np.ndarray:
    """Discounted occupancy (C, L, N) from the model's start (as
    :meth:`RoadModel.occupancy`) of the policy with action blocks ``rows`` (N, 3, C, L), with
    the row-0 layer's lap equation ``x = rho + gamma^N Lap(x)`` solved by GMRES warm-started
    from ``x0`` (C, L) (:func:`lanegame.grid.operators.occupancy`)."""
    return ops.occupancy(model, rows, model.start[:, :, 0], tol, x0)


def _rows_last(a: np.ndarray) -> np.ndarray:
    """(N, C, L) -> (C, L, N), contiguous (the layout of the model's value arrays)."""
    return np.ascontiguousarray(a.transpose(1, 2, 0))


class ExactComposite:
    """The composite's values and occupancy on one model, tracked across refreshes.

    The first call (and every ``resolve_every``-th) solves exactly: GMRES on the lap operator
    to relative residual ``tol``. In between, Hedge moves the weights only slowly
    (``ln(1/beta)`` per unit gain, 0.06 at T = 1,000), so ``sweeps`` backward sweeps for the
    values and forward sweeps for the occupancy, started from the previous arrays, track the
    new fixed points; each sweep contracts the error by ``gamma^N``. The change made by the
    last sweep bounds the remaining error by ``change * gamma^N / (1 - gamma^N)``; if that
    bound (relative to the largest value, resp. L1 relative to the occupancy's mass) exceeds
    ``track_tol``, the call falls back to an exact solve. ``max_error`` records the largest
    bound accepted."""

    def __init__(self, model: RoadModel, tol: float, track_tol: float, resolve_every: int,
                 sweeps: int = 2):
        self.model = model
        self.tol = tol
        self.track_tol = track_tol
        self.resolve_every = max(1, int(resolve_every))
        self.sweeps = max(1, int(sweeps))
        self.V: np.ndarray | None = None
        self.occ: np.ndarray | None = None
        self.calls = 0
        self.solves = 0
        self.max_error = 0.0

    def _solve(self, rows: np.ndarray, rew: np.ndarray, values: bool
               ) -> tuple[np.ndarray | None, np.ndarray]:
        m = self.model
        self.solves += 1
        V = ops.evaluate(m, rows, rew, self.tol, self.V) if values else None
        x0 = None if self.occ is None else self.occ[:, :, 0]
        return V, _occupancy_warm(m, rows, x0, self.tol)

    def _sweep_values(self, V: np.ndarray, rows: np.ndarray, rew: np.ndarray
                      ) -> tuple[np.ndarray, float]:
        """``sweeps`` backward laps from ``V`` (C, L, N); returns the new values and the last
        lap's change relative to the largest value (at least 1)."""
        C, L, N = self.model.shape
        rew_rows = np.ascontiguousarray(rew.transpose(2, 0, 1))  # (N, C, L)
        change = 0.0
        for _ in range(self.sweeps):
            new = np.empty((N, C, L))
            ops.back_pass(self.model, rows, rew_rows, V[:, :, 0], out=new)
            new = _rows_last(new)
            change = float(np.abs(new - V).max()) / max(1.0, float(np.abs(new).max()))
            V = new
        return V, change

    def _sweep_occupancy(self, occ: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, float]:
        """``sweeps`` forward laps from ``occ`` (C, L, N); returns the new occupancy and the
        last lap's L1 change relative to its mass."""
        m = self.model
        C, L, N = m.shape
        change = 0.0
        for _ in range(self.sweeps):
            new = np.empty((N, C, L))
            x = ops.forward_pass(m, rows, occ[:, :, 0], out=new)
            new[0] = m.start[:, :, 0] + x
            new = _rows_last(new)
            change = float(np.abs(new - occ).sum()) / float(new.sum())
            occ = new
        return occ, change

    def update(self, pi: np.ndarray, rows: np.ndarray, rew: np.ndarray, values: bool = True
               ) -> tuple[np.ndarray | None, np.ndarray]:
        """Values (C, L, N) (None unless ``values``) and discounted occupancy (C, L, N) of
        the road policy ``pi`` (C, L, N, 3) (``rows``: its action blocks (N, 3, C, L)) with
        immediate rewards ``rew`` (C, L, N)."""
        gN = self.model.gamma ** self.model.rows
        factor = gN / (1.0 - gN)
        self.calls += 1
        if self.occ is None or self.calls % self.resolve_every == 0 or (
                values and self.V is None):
            self.V, self.occ = self._solve(rows, rew, values)
            return self.V, self.occ
        err = 0.0
        V = None
        if values and self.V is not None:
            V, change = self._sweep_values(self.V, rows, rew)
            err = change * factor
        occ, change = self._sweep_occupancy(self.occ, rows)
        err = max(err, change * factor)
        if err > self.track_tol:
            self.V, self.occ = self._solve(rows, rew, values)
            return self.V, self.occ
        self.max_error = max(self.max_error, err)
        self.V, self.occ = V, occ
        return V, occ


# ---------------------------------------------------------------------------------------------
# Monte Carlo region values (thesis Appendix B ``simulate``, without the departure of
# docs/model.md section 6, item 7)


def grid_sampler(road, policy: Policy, episodes: int, steps: int, seed: int):
    """The default Monte Carlo sampler: ``episodes`` grid episodes of ``steps`` steps from
    ``default_rng(seed)``; returns :class:`lanegame.grid.Records` (steps, episodes). The same
    seed gives the same traffic for every policy (the simulator draws traffic first)."""
    from ..grid.simulator import simulate_road

    rng = generator(seed)
    return simulate_road(road, policy, episodes, steps, rng, record=True).records


def mc_region_values(road, policy: Policy, episodes: int, steps: int, seed: int,
                      gamma: float, sampler=None) -> np.ndarray:
    """Thesis-normalised region values from ``episodes`` sampled episodes of ``steps`` steps,
    discount ``gamma^(t mod D)``: ``(sum mu_r + T/n) / (2T/n)``, shape (R,)."""
    rec = (sampler or grid_sampler)(road, policy, episodes, steps, seed)
    D, R = road.region_length, road.n_regions
    x = step_reward(rec.terrain, rec.collision)
    g = gamma ** (np.arange(steps) % D)
    x = x * g[:, None]
    E = x.shape[1]
    sums = np.array([(x * (rec.region == r)).sum() / E for r in range(R)])
    per = steps / R
    return (sums + per) / (2.0 * per)
