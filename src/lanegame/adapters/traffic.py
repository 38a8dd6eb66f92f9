"""Traffic modes: how the simulators' traffic cars drive, as one typed, frozen setting.

The thesis's traffic (docs/model.md section 1) is exogenous: each step a car may appear at the
far edge of the window and then keeps its lane at one speed. The simulators can drive richer
traffic, and a *traffic mode* names which (``--traffic`` on ``evaluate``, ``calibrate``,
``basis --demos-from``; the ``traffic`` setting of a suite's batch). Every mode keeps the grid's
arrival process at the window edge (so the grid calibrated on the mode's arrivals is the right
comparison); what changes is what the cars do once they are on the road:

========== ========= ==========================================================================
mode       simulator the traffic cars
========== ========= ==========================================================================
thesis     all       keep their lane at constant speed (highway-env: a kinematic car that never
                     brakes; SUMO: Krauss with ``sigma = 0`` and lane changes off). Default.
idm        highway   highway-env's ``IDMVehicle`` (Treiber's Intelligent Driver Model): brake
                     for the car ahead, keep their lane.
mobil      highway   IDM cars that also change lanes by MOBIL (Kesting et al. 2007,
                     ``enable_lane_change=True``): a faster car overtakes a slower one.
krauss     sumo      SUMO's Krauss car following with driver imperfection ``sigma``
                     (default 0.5, SUMO's own default; random dawdling), lanes kept.
krauss-lc  sumo      Krauss (``sigma`` as above) and SUMO's LC2013 lane-change model (strategic,
                     cooperative, speed gain and keep-right changes), lanes free.
========== ========= ==========================================================================

``spread`` [1] is the relative standard deviation of the traffic cars' desired speeds: each car
drives at ``traffic_speed * f``, ``f ~ Normal(1, spread)`` clipped to ``[0.5, 1.5]`` and below the
ego's speed (drawn from a generator of its own, so the arrivals' random stream is the same
with and without a spread). Speed differences are what make IDM cars brake and MOBIL/LC2013 cars
overtake, so the richer modes default to ``spread = 0.2``; ``thesis`` defaults to 0 (the grid's
cars all approach one cell per step).

Written as ``MODE[:key=value,...]``: ``krauss:sigma=0.5``, ``mobil:spread=0.1``,
``thesis:spread=0.2``. :func:`parse_traffic` is the one parser (its errors are one line naming
the option); :meth:`Traffic.check` refuses a mode on a simulator it does not belong to, and
:meth:`Traffic.options` builds that backend's options (:class:`~lanegame.adapters.highway.
HighwayOptions`, :class:`~lanegame.adapters.sumo.SumoOptions`). Only the standard library and
:mod:`lanegame.errors` are imported here; the options classes are imported when asked for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..errors import UserError

__all__ = ["DEFAULT_TRAFFIC", "MODES", "Traffic", "car_speed", "parse_traffic", "traffic_help"]

#: mode -> (the simulators it runs on, its default spread, its default sigma, one line)
MODES: dict[str, tuple[tuple[str, ...], float, float, str]] = {
    "thesis": (("grid", "highway", "sumo"), 0.0, 0.0,
               "lane-keeping cars at constant speed (the thesis; default)"),
    "idm": (("highway",), 0.2, 0.0, "highway-env IDM car following, lanes kept"),
    "mobil": (("highway",), 0.2, 0.0, "highway-env IDM car following and MOBIL lane changes"),
    "krauss": (("sumo",), 0.2, 0.5, "SUMO Krauss car following with imperfection sigma"),
    "krauss-lc": (("sumo",), 0.2, 0.5, "SUMO Krauss (sigma) and LC2013 lane changes"),
}
_KEYS = ("sigma", "spread")


@dataclass(frozen=True)
class Traffic:
    """One traffic mode (module docstring). ``mode`` a key of :data:`MODES`; ``sigma`` [1]
    Krauss driver imperfection in [0, 1] (SUMO modes only); ``spread`` [1] relative standard
    deviation of the traffic cars' desired speeds, in [0, 0.5]. Use :func:`parse_traffic` to
    get the mode's defaults."""

    mode: str = "thesis"
    sigma: float = 0.0
    spread: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise UserError(f"--traffic: unknown mode {self.mode!r} (choose from "
                            f"{', '.join(MODES)})")
        if not (math.isfinite(self.sigma) and 0.0 <= self.sigma <= 1.0):
            raise UserError(f"--traffic: {self.mode}: sigma {self.sigma:g} outside [0, 1]")
        if not (math.isfinite(self.spread) and 0.0 <= self.spread <= 0.5):
            raise UserError(f"--traffic: {self.mode}: spread {self.spread:g} outside [0, 0.5]")
        if self.sigma and "sumo" not in MODES[self.mode][0]:
            raise UserError(f"--traffic: {self.mode}: sigma is SUMO's Krauss parameter "
                            f"(use krauss or krauss-lc)")

    @property
    def simulators(self) -> tuple[str, ...]:
        """The backends this mode runs on (``grid`` only for ``thesis``)."""
        return MODES[self.mode][0]

    @property
    def lane_changes(self) -> bool:
        """Whether traffic cars change lanes (the grid has no state for a car entering the
        ego's lane from the side)."""
        return self.mode in ("mobil", "krauss-lc")

    def spec(self) -> str:
        """The canonical text: ``MODE`` plus every value that differs from the mode's
        defaults (``parse_traffic(t.spec()) == t``)."""
        _, d_spread, d_sigma, _ = MODES[self.mode]
        extra = [f"{k}={v:g}" for k, v, d in (("sigma", self.sigma, d_sigma),
                                              ("spread", self.spread, d_spread)) if v != d]
        return self.mode + (":" + ",".join(extra) if extra else "")

    def __str__(self) -> str:
        return self.spec()

    def as_dict(self) -> dict:
        return {"mode": self.mode, "sigma": self.sigma, "spread": self.spread,
                "spec": self.spec()}

    def check(self, backend: str, option: str = "--traffic") -> Traffic:
        """``self`` if the mode runs on ``backend``, else a one-line :class:`UserError`."""
        if backend not in self.simulators:
            where = " or ".join(self.simulators)
            raise UserError(f"{option}: {self.spec()}: a {where} traffic mode, not for "
                            f"--backend {backend} (modes for {backend}: "
                            f"{', '.join(m for m, v in MODES.items() if backend in v[0])})")
        if backend == "grid" and self.spread:
            raise UserError(f"{option}: {self.spec()}: the grid's cars all drive one speed; "
                            f"a speed spread needs --backend highway or sumo")
        return self

    def options(self, backend: str, base: Any = None) -> Any:
        """The options of ``backend`` that drive this mode (None for the grid). ``base``: the
        backend's options to start from (default: the backend's defaults)."""
        self.check(backend)
        if backend == "grid":
            return None
        from dataclasses import replace

        if backend == "highway":
            from .highway import HighwayOptions

            return replace(base or HighwayOptions(),
                           traffic_model="constant" if self.mode == "thesis" else "idm",
                           mobil=self.mode == "mobil", speed_spread=self.spread)
        from .sumo import SumoOptions

        return replace(base or SumoOptions(), sigma=self.sigma, speed_spread=self.spread,
                       traffic_lane_changes=self.mode == "krauss-lc")


#: The default: the thesis's traffic.
DEFAULT_TRAFFIC = Traffic()


def parse_traffic(text: Any, option: str = "--traffic") -> Traffic:
    """A :class:`Traffic` from ``MODE[:key=value,...]`` (or a :class:`Traffic`); the mode's
    defaults fill what is not given. Bad text is a one-line :class:`UserError` naming
    ``option``."""
    if isinstance(text, Traffic):
        return text
    if not isinstance(text, str) or not text.strip():
        raise UserError(f"{option}: expected a traffic mode ({', '.join(MODES)}), got {text!r}")
    mode, _, rest = text.strip().partition(":")
    mode = mode.strip()
    if mode not in MODES:
        raise UserError(f"{option}: unknown traffic mode {mode!r} (choose from "
                        f"{', '.join(MODES)})")
    _, spread, sigma, _ = MODES[mode]
    values = {"sigma": sigma, "spread": spread}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq or key not in _KEYS:
            raise UserError(f"{option}: {text}: {item!r}: expected key=value with key "
                            f"{' or '.join(_KEYS)}")
        try:
            values[key] = float(value)
        except ValueError:
            raise UserError(f"{option}: {text}: {key}: {value!r} is not a number") from None
    try:
        return Traffic(mode, values["sigma"], values["spread"])
    except UserError as exc:
        raise UserError(str(exc).replace("--traffic", option, 1)) from None


def car_speed(geometry: Any, spread: float, rng: Any) -> float:
    """[m/s] one traffic car's speed: ``traffic_speed`` when ``spread`` is 0 (no draw), else
    ``traffic_speed * f`` with ``f ~ Normal(1, spread)`` clipped to [0.5, 1.5] and kept below
    95% of the ego's speed (the ego must still overtake it). ``rng`` a
    ``numpy.random.Generator``."""
    v = float(geometry.traffic_speed)
    if not spread:
        return v
    f = min(max(1.0 + float(spread) * float(rng.standard_normal()), 0.5), 1.5)
    return min(v * f, 0.95 * float(geometry.ego_speed))


def traffic_help() -> str:
    """One ``--help`` paragraph listing the modes."""
    modes = "; ".join(f"{m} ({'/'.join(s for s in v[0] if s != 'grid') or 'grid'}): {v[3]}"
                      for m, v in MODES.items())
    return (f"traffic mode MODE[:sigma=S,spread=F] (default thesis). {modes}. spread: "
            f"relative std of the cars' speeds (default 0.2 for the richer modes)")
