"""The compiled layer kernels (lanegame.grid.kernels) against the numpy reference of each layer
operator (docs/model.md section 1.6): random inputs of every layer shape the built-in roads
produce and of random road sizes, with the trailing axes and broadcasts the pipeline uses,
agree to 1e-12; inputs the kernels do not take run the reference; one thread and two give the
same bits; the implementation is chosen by LANEGAME_KERNELS; and the kernels work without a
writable cache directory."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys

import numpy as np
import pytest

from lanegame.errors import UserError
from lanegame.grid import kernels
from lanegame.grid import operators as ops
from lanegame.grid.model import RoadModel
from lanegame.scenarios import load_road
from lanegame.scenarios.catalogue import builtin_road_names

TOL = 1e-12

#: (layer trailing axes, action blocks' trailing axes) as the pipeline passes them: one
#: policy; m policies side by side; k features under one policy; regions x primitives (the
#: composition's region values); every row at once (the rows as trailing columns)
TRAILING = [((), ()), ((1,), (1,)), ((4,), (4,)), ((6,), (1,)), ((3, 2), (1, 2)),
            ((2, 3), (2, 1)), ((5,), (5,))]


def _model(lanes: int, depth: int, p: float = 0.5) -> RoadModel:
    """One region of ``lanes`` x ``depth`` (straight from the terrain: a road file asks for two
    lanes, the model does not, and one lane is the edge case of the lane shifts)."""
    terrain = np.full((depth, lanes), 0.5)
    terrain[:, 0] = -1.0
    return RoadModel(terrain, depth, p, None)


def _builtin_sizes() -> list[tuple[int, int, float]]:
    """The (lanes, region length, spawn probability) of every built-in road's region: the
    layer shapes and traffic matrices the shipped roads produce."""
    out = set()
    for name in builtin_road_names():
        r = load_road(name)
        out.add((r.lanes, r.region_length, r.spawn_probability))
    return sorted(out)


#: the built-in roads' sizes and some random ones (one lane and two lanes exercise the edges
#: of the lane shifts)
SIZES = _builtin_sizes() + [(1, 3, 0.4), (2, 2, 0.7), (3, 4, 0.5), (4, 3, 0.3), (6, 2, 0.5)]


@pytest.fixture(autouse=True)
def _numba():
    kernels.use("numba")
    yield
    kernels.use(None)


def _inputs(model: RoadModel, xt, pt, seed: int):
    rng = np.random.default_rng(seed)
    C, L, _ = model.shape
    x = rng.random((C, L) + xt) - 0.25  # values of either sign, as value arrays hold
    p = rng.random((3, C, L) + pt)
    return x, p / p.sum(axis=0)


def _check(model: RoadModel, x: np.ndarray, p: np.ndarray) -> None:
    pairs = [(ops.move(x, p), ops.move_numpy(x, p)),
             (ops.back(model, x, p), ops.back_numpy(model, x, p)),
             (ops.forward(model, x, p), ops.traffic_step_numpy(model, ops.move_numpy(x, p))),
             (ops.traffic_step(model, x), ops.traffic_step_numpy(model, x)),
             *zip(ops.tally(model, x), ops.tally_numpy(model, x), strict=True)]
    for got, want in pairs:
        assert got.shape == want.shape and got.dtype == want.dtype
        np.testing.assert_allclose(got, want, rtol=0, atol=TOL)


@pytest.mark.parametrize(("lanes", "depth", "spawn"), SIZES)
def test_kernels_agree_with_numpy(lanes, depth, spawn, monkeypatch):
    model = _model(lanes, depth, spawn)
    # the kernels must really run: the numpy reference raises if the operators fall back
    refs = {n: getattr(ops, n) for n in ("move_numpy", "back_numpy", "traffic_step_numpy",
                                         "tally_numpy")}
    for i, (xt, pt) in enumerate(TRAILING):
        x, p = _inputs(model, xt, pt, seed=100 * lanes + 10 * depth + i)
        results = {"move": ops.move(x, p), "back": ops.back(model, x, p),
                   "forward": ops.forward(model, x, p), "step": ops.traffic_step(model, x),
                   "tally": ops.tally(model, x)}
        for n in refs:
            monkeypatch.setattr(ops, n, _refuse)
        try:
            again = {"move": ops.move(x, p), "back": ops.back(model, x, p),
                     "forward": ops.forward(model, x, p), "step": ops.traffic_step(model, x),
                     "tally": ops.tally(model, x)}
        finally:
            for n, f in refs.items():
                monkeypatch.setattr(ops, n, f)
        for k, v in results.items():
            np.testing.assert_array_equal(np.asarray(again[k]), np.asarray(v))
        _check(model, x, p)


def _refuse(*args, **kwargs):
    raise AssertionError("the numpy reference ran where the kernels should have")


def test_kernels_on_the_builtin_policies():
    """The thesis road's layer (C = 1,546) under the expert's and a random policy's action
    blocks, as the pipeline builds them (contiguous (N, 3, C, L) blocks, one row's block)."""
    from lanegame.grid.simulator import expert_policy

    model = RoadModel.from_road(load_road("road11"))
    blocks = model.blocks(expert_policy(model.terrain, model.region_length))
    rng = np.random.default_rng(3)
    C, L, N = model.shape
    for n in (0, N // 2, N - 1):
        p = blocks[n]
        _check(model, rng.random((C, L)), p)
        _check(model, rng.random((C, L, 1)), p[..., None])
        _check(model, rng.random((C, L, 9, 8)), np.broadcast_to(p[..., None, None],
                                                                p.shape + (1, 8)))


def test_views_and_read_only_inputs():
    model = _model(3, 3)
    x, p = _inputs(model, (4,), (4,), seed=7)
    xs = x[:, :, ::2]  # strided
    ps = p[:, :, :, ::2]
    _check(model, xs, ps)
    ro = x.copy()
    ro.flags.writeable = False
    _check(model, ro, p)
    _check(model, np.asfortranarray(x), np.asfortranarray(p))


def test_other_inputs_run_the_reference():
    model = _model(3, 2)
    x, p = _inputs(model, (), (), seed=1)
    # float32 keeps numpy's dtype; a layer of one axis fewer than the blocks is numpy's error
    got = ops.move(x.astype(np.float32), p.astype(np.float32))
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, ops.move_numpy(x, p), rtol=1e-6)
    with pytest.raises(ValueError):
        ops.move(x, p[..., None])
    with pytest.raises(ValueError):
        ops.back(model, x, p[..., None])


def test_the_laps_agree():
    """Whole solves built on the operators: evaluate, occupancy and long-run rates with the
    kernels and with the numpy reference."""
    model = RoadModel.from_road(load_road("road1"))
    pi = np.random.default_rng(5).random(model.shape + (3,))
    pi /= pi.sum(axis=-1, keepdims=True)
    R = model.policy_features(pi)
    out = {}
    for name in ("numba", "numpy"):
        kernels.use(name)
        out[name] = (model.evaluate(pi, R), model.occupancy(pi),
                     model.long_run_rates(pi)["features"], model.finite_horizon(pi, 30)["rates"])
    for a, b in zip(out["numba"], out["numpy"], strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * max(1.0, np.abs(b).max()))


_DIGEST = """
import hashlib, numpy as np
from lanegame.grid import operators as ops
from lanegame.grid.model import RoadModel
from lanegame.scenarios import load_road
m = RoadModel.from_road(load_road("R1"))
rng = np.random.default_rng(0)
C, L, N = m.shape
x = rng.random((C, L, 9, 8)); p = rng.random((3, C, L, 1, 8)); p /= p.sum(axis=0)
h = hashlib.sha256()
for a in (ops.move(x, p), ops.back(m, x, p), ops.forward(m, x, p), ops.traffic_step(m, x),
          *ops.tally(m, x)):
    h.update(np.ascontiguousarray(a).tobytes())
print(h.hexdigest())
"""


def test_one_thread_and_two_give_the_same_bits():
    digests = set()
    for threads in ("1", "2"):
        env = dict(os.environ, NUMBA_NUM_THREADS=threads, LANEGAME_KERNELS="numba")
        r = subprocess.run([sys.executable, "-c", _DIGEST], env=env, capture_output=True,
                           text=True, check=True)
        digests.add(r.stdout.strip())
    assert len(digests) == 1 and len(digests.pop()) == 64


def test_the_environment_chooses(monkeypatch):
    kernels.use(None)
    monkeypatch.setenv(kernels.ENV, "numpy")
    assert kernels.backend() == "numpy" and kernels.compiled() is None
    kernels.use(None)
    monkeypatch.setenv(kernels.ENV, "NumBa ")
    assert kernels.backend() == "numba" and kernels.compiled() is not None
    kernels.use(None)
    monkeypatch.delenv(kernels.ENV)
    assert kernels.backend() == "numba"
    kernels.use(None)
    monkeypatch.setenv(kernels.ENV, "fortran")
    with pytest.raises(UserError, match=r"LANEGAME_KERNELS='fortran'.*numba, numpy"):
        kernels.backend()
    with pytest.raises(UserError, match="unknown layer kernels 'c'"):
        kernels.use("c")


def test_no_writable_cache_compiles_in_memory(monkeypatch):
    """Where numba finds no cache directory (cache=True raises at decoration), the kernels are
    compiled per process instead, and compute the same."""
    import numba

    from lanegame.grid import _numba_kernels as nk

    real = numba.njit

    def no_cache(*args, **kwargs):
        if kwargs.get("cache"):
            raise RuntimeError("cannot cache function 'f': no locator available for file 'x'")
        return real(*args, **kwargs)

    monkeypatch.setattr(numba, "njit", no_cache)
    move = nk._jit(nk.move_kernel.py_func)
    assert type(move._cache).__name__ == "NullCache"
    model = _model(2, 2)
    x, p = _inputs(model, (3,), (1,), seed=2)
    out = np.empty_like(x)
    idx = np.zeros(3, dtype=np.int64)
    move(x, p, np.arange(3, dtype=np.int64), idx, out)
    np.testing.assert_allclose(out, ops.move_numpy(x, p), rtol=0, atol=TOL)


def test_a_read_only_cache_dir_falls_back(tmp_path):
    """NUMBA_CACHE_DIR naming a place that cannot be a directory: numba falls back to its
    other cache locations, and a command still works (exit 0, the same figures)."""
    blocked = tmp_path / "afile"
    blocked.write_text("not a directory\n")
    outs = []
    for env in ({"NUMBA_CACHE_DIR": str(blocked / "cache")}, {"LANEGAME_KERNELS": "numpy"}):
        r = subprocess.run([sys.executable, "-m", "lanegame.cli", "demo", "R3", "--episodes",
                            "2", "--steps", "20"], env=dict(os.environ, **env),
                           capture_output=True, text=True, check=False)
        assert r.returncode == 0, r.stderr[-2000:]
        outs.append(hashlib.sha256(r.stdout.encode()).hexdigest())
    assert outs[0] == outs[1]
