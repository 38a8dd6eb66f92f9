"""Traffic modes: how the simulators' traffic cars drive, as one typed, frozen setting.

The thesis's traffic (docs/model.md section 1) is exogenous: each step a car may appear at the
far edge of the window and then keeps its lane at one speed. The simulators can drive richer
traffic, and a *traffic mode* names which (the ``traffic`` setting of ``evaluate``,
``calibrate``, ``basis`` on a simulator's demonstrations and a suite's batch). Every mode keeps
the grid's arrival process at the window edge (so the grid calibrated on the mode's arrivals is
the right comparison); what changes is what the cars do once they are on the road:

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
``thesis:spread=0.2``. :func:`parse_traffic` is the one parser, called once where the text
enters (the command line, a suite's batch table); configs hold the :class:`Traffic` it returns,
and a manifest holds its spec (:meth:`Traffic.to_manifest`). :meth:`Traffic.check` refuses a
mode on a simulator it does not belong to. What a mode means to a simulator is that simulator's
adapter's business: each maps a :class:`Traffic` to its own options
(:meth:`lanegame.adapters.highway.HighwayOptions.from_traffic`,
:meth:`lanegame.adapters.sumo_common.SumoOptions.from_traffic`), reached through
:meth:`lanegame.adapters.registry.Backend.options`. Only the standard library and
:mod:`lanegame.errors` are imported here. Errors are :class:`~lanegame.errors.SettingError` of
the setting ``traffic`` (or the one named), one line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .errors import SettingError

__all__ = ["DEFAULT_TRAFFIC", "MODES", "Traffic", "car_speed", "parse_traffic"]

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
            raise SettingError("traffic", f"unknown mode {self.mode!r} (choose from "
                                          f"{', '.join(MODES)})")
        if not (math.isfinite(self.sigma) and 0.0 <= self.sigma <= 1.0):
            raise SettingError("traffic", f"{self.mode}: sigma {self.sigma:g} outside [0, 1]")
        if not (math.isfinite(self.spread) and 0.0 <= self.spread <= 0.5):
            raise SettingError("traffic", f"{self.mode}: spread {self.spread:g} outside "
                                          f"[0, 0.5]")
        if self.sigma and "sumo" not in MODES[self.mode][0]:
            raise SettingError("traffic", f"{self.mode}: sigma is SUMO's Krauss parameter "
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

    def to_manifest(self) -> str:
        """What a manifest holds: the spec (:func:`lanegame.runio.write_manifest`)."""
        return self.spec()

    def check(self, backend: str, setting: str = "traffic") -> Traffic:
        """``self`` if the mode runs on ``backend``, else a one-line :class:`SettingError` of
        ``setting``."""
        if backend not in self.simulators:
            where = " or ".join(self.simulators)
            here = ", ".join(m for m, v in MODES.items() if backend in v[0])
            raise SettingError(setting, f"{self.spec()}: a {where} traffic mode, not for "
                                        f"`backend` {backend} (modes for {backend}: {here})")
        if backend == "grid" and self.spread:
            raise SettingError(setting, f"{self.spec()}: the grid's cars all drive one speed; "
                                        f"a speed spread needs `backend` highway or sumo")
        return self


#: The default: the thesis's traffic.
DEFAULT_TRAFFIC = Traffic()


def parse_traffic(text: Any, setting: str = "traffic") -> Traffic:
    """A :class:`Traffic` from ``MODE[:key=value,...]`` (or a :class:`Traffic`, returned as it
    is); the mode's defaults fill what is not given. Bad text is a one-line
    :class:`SettingError` of ``setting``."""
    if isinstance(text, Traffic):
        return text
    if not isinstance(text, str) or not text.strip():
        raise SettingError(setting, f"expected a traffic mode ({', '.join(MODES)}), got "
                                    f"{text!r}")
    mode, _, rest = text.strip().partition(":")
    mode = mode.strip()
    if mode not in MODES:
        raise SettingError(setting, f"unknown traffic mode {mode!r} (choose from "
                                    f"{', '.join(MODES)})")
    _, spread, sigma, _ = MODES[mode]
    values = {"sigma": sigma, "spread": spread}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq or key not in _KEYS:
            raise SettingError(setting, f"{text}: {item!r}: expected key=value with key "
                                        f"{' or '.join(_KEYS)}")
        try:
            values[key] = float(value)
        except ValueError:
            raise SettingError(setting, f"{text}: {key}: {value!r} is not a number") from None
    try:
        return Traffic(mode, values["sigma"], values["spread"])
    except SettingError as exc:
        raise SettingError(setting, exc.problem) from None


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
