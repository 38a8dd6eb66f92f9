"""The grid's traffic from a simulator's; run as ``lanegame calibrate``
(:mod:`lanegame.cli.calibrate`).

The grid's traffic (docs/model.md section 1, step 2) has two parameters: the spawn probability
``p`` (each step, one car appears in window row 1 with probability p) and the lane
distribution ``w`` (L,) of a new car. A simulator's traffic is observed at the far edge of the
window over ``T`` steps (``observed_arrivals`` of the backend adapter): ``arrived[t]`` is
whether a car entered the window in step t, ``lanes`` the grid lanes of the cars that entered.

Maximum likelihood (arrivals independent across steps, lanes independent of time):

- ``arrived[t] ~ Bernoulli(p)``: ``p_hat = k / T`` with ``k = sum(arrived)``;
- ``lanes[i] ~ Categorical(w)`` (multinomial counts ``n_l``): ``w_hat_l = n_l / n``.

95% confidence intervals are Wilson score intervals (``z = 1.96``), for ``p`` from (k, T) and
for each ``w_l`` from its binomial margin (n_l, n): each lane's interval covers 95% on its own
(not simultaneously). Wilson intervals keep their coverage near 0 and 1 where the Wald interval
collapses (Brown, Cai & DasGupta 2001).

:func:`calibrate` returns a :class:`CalibrationResult` and writes nothing; its fields are those
of ``calibration.json`` (written by :func:`lanegame.evaluation.basis_runs.write_calibration`):
``backend``, ``road``, ``roads``, ``steps``, ``episodes``, ``seed``, ``spawn_probability``,
``spawn_ci95`` ``[lo, hi]``, ``lane_weights`` (L,), ``lane_weights_ci95`` (L x [lo, hi]),
``arrival_steps`` k, ``arrivals`` n, ``lane_counts`` (L,), ``method``, the road's configured
traffic (``configured``) and the simulator's traffic mode (``traffic``:
:mod:`lanegame.traffic`, or ``scenario`` for a SUMO scenario's own demand), plus
``DIR/manifest.json``. Every simulator mode is calibrated on its own arrivals: car following and
lane changes change what reaches the window edge (docs/model.md section 8). ``lanegame
evaluate`` runs the grid with ``spawn_probability`` and ``lane_weights`` from this file
(:func:`calibrated_road`, which ``lanegame batch``'s ``grid-calibrated`` rows use too).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..adapters.registry import backend_names, get_backend
from ..errors import SettingError, UserError
from ..road import Road
from ..seeds import calibration_seeds
from ..traffic import DEFAULT_TRAFFIC, Traffic
from .traffic import road_traffic

__all__ = ["CalibrateConfig", "CalibrationResult", "calibrate", "calibrated_road", "estimate",
           "arrivals_observer", "load_calibration", "wilson_interval"]

Z95 = 1.959963984540054
#: The simulators whose traffic can be observed (registry capability ``arrivals``).
BACKENDS = backend_names("arrivals")


def wilson_interval(k: float, n: float, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion with ``k`` successes in ``n`` trials;
    ``(0, 1)`` when ``n = 0``."""
    if n <= 0:
        return 0.0, 1.0
    phat = k / n
    denom = 1.0 + z * z / n
    centre = (phat + z * z / (2 * n)) / denom
    half = z * math.sqrt(phat * (1 - phat) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def estimate(arrived: np.ndarray, lanes: np.ndarray, n_lanes: int) -> dict:
    """MLE and Wilson 95% intervals of the grid's traffic from observed arrivals.

    ``arrived`` (T,) bool per step; ``lanes`` (n,) grid lanes (0-based) of the arrivals.
    Returns ``spawn_probability``, ``spawn_ci95``, ``lane_weights`` (L,),
    ``lane_weights_ci95`` (L, 2), ``arrival_steps``, ``arrivals``, ``lane_counts``, ``steps``."""
    arrived = np.asarray(arrived, dtype=bool).reshape(-1)
    lanes = np.asarray(lanes, dtype=np.int64).reshape(-1)
    T = arrived.size
    if T == 0:
        raise SettingError("steps", "no steps observed")
    if lanes.size and (lanes.min() < 0 or lanes.max() >= n_lanes):
        raise ValueError(f"arrival lanes outside 0..{n_lanes - 1}")
    k = int(arrived.sum())
    counts = np.bincount(lanes, minlength=n_lanes)
    n = int(counts.sum())
    # no arrival, no information: the uniform prior's mode
    weights = np.full(n_lanes, 1.0 / n_lanes) if n == 0 else counts / n
    return {
        "spawn_probability": k / T,
        "spawn_ci95": list(wilson_interval(k, T)),
        "lane_weights": weights.tolist(),
        "lane_weights_ci95": [list(wilson_interval(int(c), n)) for c in counts],
        "arrival_steps": k,
        "arrivals": n,
        "lane_counts": counts.tolist(),
        "steps": T,
    }


@dataclass(frozen=True)
class CalibrateConfig:
    backend: str
    roads: tuple[str, ...]
    steps: int = 2000  # [steps] observed per episode
    episodes: int = 1  # episodes per road (independent seeds)
    seed: int = 0
    traffic: Traffic = DEFAULT_TRAFFIC  # the simulator's traffic mode (lanegame.traffic)


@dataclass(frozen=True)
class CalibrationResult:
    """The grid's traffic estimated from a simulator's arrivals (module docstring): the fields
    of ``calibration.json``, in its order (:meth:`as_dict`). ``spawn_ci95`` and each of
    ``lane_weights_ci95`` (L of them) are ``(lo, hi)``; ``steps`` per episode,
    ``observed_steps`` = roads x episodes x steps; ``configured_*`` the first road's own
    traffic; ``config`` the settings (not in the file's object; the manifest has them)."""

    backend: str
    road: str
    roads: tuple[str, ...]
    spawn_probability: float
    spawn_ci95: tuple[float, float]
    lane_weights: tuple[float, ...]
    lane_weights_ci95: tuple[tuple[float, float], ...]
    arrival_steps: int
    arrivals: int
    lane_counts: tuple[int, ...]
    steps: int
    episodes: int
    observed_steps: int
    seed: int
    traffic: str
    method: str
    configured_spawn_probability: float
    configured_lane_weights: tuple[float, ...]
    config: CalibrateConfig

    def as_dict(self) -> dict:
        """``calibration.json``'s object (lists for the tuples, ``configured`` nested)."""
        out: dict = {}
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if name == "config" or name.startswith("configured_"):
                continue
            out[name] = ([list(v) for v in value] if name == "lane_weights_ci95"
                         else list(value) if isinstance(value, tuple) else value)
        out["configured"] = {"spawn_probability": self.configured_spawn_probability,
                             "lane_weights": list(self.configured_lane_weights)}
        return out

    @classmethod
    def from_dict(cls, data: dict, config: CalibrateConfig) -> CalibrationResult:
        """The result of a ``calibration.json`` object (:meth:`as_dict`'s inverse)."""
        fields = {k: data[k] for k in cls.__dataclass_fields__
                  if k != "config" and not k.startswith("configured_")}
        for k in ("roads", "spawn_ci95", "lane_weights", "lane_counts"):
            fields[k] = tuple(fields[k])
        fields["lane_weights_ci95"] = tuple(tuple(v) for v in fields["lane_weights_ci95"])
        return cls(**fields, config=config,
                   configured_spawn_probability=data["configured"]["spawn_probability"],
                   configured_lane_weights=tuple(data["configured"]["lane_weights"]))


def adapter_module(backend: str, capability: str, setting: str):
    """The adapter module of the registry's ``backend`` with ``capability``, imported now; a
    refusal (unknown backend, simulator not installed) is a :class:`SettingError` of
    ``setting``."""
    try:
        return get_backend(backend, setting, capability).load(setting)
    except SettingError:
        raise
    except UserError as exc:  # the registry words it "<setting>: <problem>"
        raise SettingError(setting, str(exc).removeprefix(f"{setting}: ")) from None


def arrivals_observer(backend: str):
    """The ``observed_arrivals`` function of ``backend``'s adapter (a one-line
    :class:`SettingError` of ``backend`` for an unknown backend or one without it)."""
    if backend not in BACKENDS:
        raise SettingError("backend", f"{backend!r}: expected one of {', '.join(BACKENDS)}")
    fn = getattr(adapter_module(backend, "arrivals", "backend"), "observed_arrivals", None)
    if fn is None:
        raise SettingError("backend", f"{backend}: the adapter has no observed_arrivals() yet; "
                                      "calibration from it is not available")
    return fn


def calibrate(roads: list[Road], config: CalibrateConfig,
              progress: bool = True) -> CalibrationResult:
    """Observe ``config.episodes`` x ``config.steps`` steps of the simulator's traffic on each
    road (all with the same lane count; arrivals pooled) and estimate the grid's traffic.
    Episode j of road i is seeded by the state word ``i * episodes + j`` of
    ``SeedSequence(config.seed)`` (mod 2^31 - 1); nothing is written."""
    if not roads:
        raise SettingError("roads", "no road given")
    lane_counts = {r.lanes for r in roads}
    if len(lane_counts) > 1:
        raise SettingError("roads", f"roads with different lane counts {sorted(lane_counts)} "
                                    "cannot be pooled into one lane distribution")
    for setting in ("steps", "episodes"):
        if getattr(config, setting) < 1:
            raise SettingError(setting, f"{getattr(config, setting)}: must be at least 1")
    observe = arrivals_observer(config.backend)
    seeds = calibration_seeds(config.seed, len(roads) * config.episodes)
    jobs = [(road, int(s)) for road, s in zip(
        [r for r in roads for _ in range(config.episodes)], seeds, strict=True)]
    iterator: Iterable[tuple[Road, int]] = jobs
    if progress:
        from tqdm import tqdm

        iterator = tqdm(jobs, desc=f"calibrate {config.backend}", unit="episode", leave=False)
    from .traffic import traffic_label

    arrived, lanes = [], []
    for road, s in iterator:
        a, ln = observe(road, config.steps, s,
                        get_backend(config.backend).options(road_traffic(config, road)))
        arrived.append(np.asarray(a, dtype=bool))
        lanes.append(np.asarray(ln, dtype=np.int64))
    est = estimate(np.concatenate(arrived), np.concatenate(lanes), roads[0].lanes)
    first = roads[0]
    assert first.lane_weights is not None  # Road.__post_init__ resolves the default
    return CalibrationResult.from_dict({
        "backend": config.backend, "road": ",".join(r.name for r in roads),
        "roads": [r.name for r in roads], **est, "steps": config.steps,
        "episodes": config.episodes, "observed_steps": est["steps"], "seed": config.seed,
        "traffic": traffic_label(config, first),
        "method": "Bernoulli/multinomial MLE; Wilson score 95% intervals (per lane marginal)",
        "configured": {"spawn_probability": first.spawn_probability,
                       "lane_weights": first.lane_weights.tolist()}}, config)


def read_json_object(path: Path) -> dict:
    """The JSON object in the file ``path``; a one-line :class:`UserError` naming the file
    when it is missing, not JSON or not an object."""
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{path}: not a JSON file ({exc})") from None
    if not isinstance(data, dict):
        raise UserError(f"{path}: expected a JSON object")
    return data


def load_calibration(path) -> tuple[float, np.ndarray]:
    """``spawn_probability`` and ``lane_weights`` (L,) of a ``lanegame calibrate`` result
    (``calibration.json``); anything else is a :class:`UserError` naming the file."""
    p = Path(path)
    data = read_json_object(p)
    sp = data.get("spawn_probability")
    if isinstance(sp, bool) or not isinstance(sp, (int, float)) or not 0 <= sp <= 1:
        raise UserError(f"{p}: spawn_probability: expected a number in [0, 1], got {sp!r}")
    w = data.get("lane_weights")
    if (not isinstance(w, list) or not w or any(isinstance(v, bool) or not isinstance(
            v, (int, float)) or v < 0 or not math.isfinite(v) for v in w) or sum(w) <= 0):
        raise UserError(f"{p}: lane_weights: expected a list of non-negative numbers, "
                        f"not all zero, got {w!r}")
    return float(sp), np.asarray(w, dtype=float)


def calibrated_road(road: Road, path) -> Road:
    """``road`` with the traffic of the calibration file ``path`` (spawn probability and lane
    weights; the road normalises the weights); the file's lane count must be the road's."""
    sp, w = load_calibration(path)
    if w.shape != (road.lanes,):
        raise UserError(f"{path}: lane_weights: {w.size} weights for road {road.name} "
                        f"with {road.lanes} lanes")
    return road.with_traffic(sp, w)
