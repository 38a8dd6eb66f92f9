"""evaluation.robustness: the two robustness questions computed from a metrics table, with known
answers on a hand-made table, and the sections ``lanegame report`` adds for a traffic sweep."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from lanegame.evaluation.robustness import (
    advantage_table,
    agreement_table,
    has_traffic_modes,
    robustness_sections,
)


def _row(road, policy, backend, traffic, reward, ci=0.01, off=0.1, coll=0.01, h=0.005,
         on=""):
    return {"road": road, "policy": policy, "backend": backend, "traffic": traffic,
            "calibrated_on": on, "steps": 100, "replicates": 4, "reward_per_step": reward,
            "reward_ci95": ci, "off_paved_rate": off, "off_paved_ci95": h,
            "collision_rate": coll, "collision_ci95": h}


def table() -> pd.DataFrame:
    rows = []
    for k, road in enumerate(["road1", "road2", "road3"]):
        # thesis on highway: the composite wins on all roads; mobil: it loses on road3
        for traffic, comp in (("thesis", 0.80), ("mobil", 0.80 if k < 2 else 0.60)):
            rows += [_row(road, "composite", "highway", traffic, comp),
                     _row(road, "R1", "highway", traffic, 0.70),
                     _row(road, "R2", "highway", traffic, 0.75),
                     _row(road, "optimal", "highway", traffic, 0.90)]
            # the calibrated grid: equal rates under thesis; under mobil the simulator's
            # collisions are ten times the grid's
            for p, r in (("composite", comp), ("R1", 0.70), ("R2", 0.75), ("optimal", 0.9)):
                coll = 0.01 if traffic == "thesis" else 0.002
                rows.append(_row(road, p, "grid-calibrated", traffic, r + 0.001 * k,
                                 coll=coll, on="highway"))
            if traffic == "mobil":
                for row in rows[-8:-4]:
                    row["collision_rate"] = 0.02
    return pd.DataFrame(rows)


def test_advantage_known_answers():
    adv = advantage_table(table())
    assert list(adv.traffic) == ["thesis", "mobil"]  # modes in their documented order
    th = adv[adv.traffic == "thesis"].iloc[0]
    assert (th.backend, th.composite, th.wins, th.roads) == ("highway", "composite", 3, 3)
    assert th.mean_margin == pytest.approx(0.05) and th.failed_on == ""
    assert th.optimal_gap == pytest.approx(0.10)
    mo = adv[adv.traffic == "mobil"].iloc[0]
    assert (mo.wins, mo.failed_on) == (2, "road3")
    assert mo.mean_margin == pytest.approx((0.05 + 0.05 - 0.15) / 3)
    # the calibrated grid is not a driven backend: no advantage rows of its own
    assert set(adv.backend) == {"highway"}


def test_agreement_known_answers():
    agr = agreement_table(table()).set_index("traffic")
    assert agr.loc["thesis", "simulator"] == "highway" and agr.loc["thesis", "pairs"] == 12
    assert agr.loc["thesis", "within_ci"] == 1.0
    # mobil: collisions 0.02 against 0.002 with half-widths 0.005: no pair within CI
    assert agr.loc["mobil", "within_ci"] == 0.0 and agr.loc["mobil", "off_paved_within"] == 1
    assert agr.loc["mobil", "sim_collisions"] == pytest.approx(0.02)
    assert agr.loc["thesis", "rho"] > 0.9


def test_sections_say_where_the_grid_stops_predicting():
    sections = robustness_sections(table())
    assert [s.title for s in sections] == ["Robustness: the composites' advantage",
                                           "Robustness: does the calibrated grid predict?"]
    words = "\n".join(sections[1].text)
    assert "mobil on highway: 0% of 12" in words and "stops predicting" in words
    assert "enter the ego's lane from the side" in words and "10.0x" in words
    assert "thesis on highway: 100% of 12" in words and "still predicts" in words
    adv_words = "\n".join(sections[0].text)
    assert "mobil on highway: the advantage does not hold" in adv_words
    assert "it loses on road3" in adv_words
    for s in sections:
        (name, png), = s.figures
        assert png.startswith(b"\x89PNG")


def test_no_sections_without_a_traffic_sweep():
    t = table()
    assert has_traffic_modes(t)
    thesis = t[t.traffic == "thesis"]
    assert not has_traffic_modes(thesis) and robustness_sections(thesis) == []
    assert robustness_sections(thesis.drop(columns="traffic")) == []
    assert np.isnan(advantage_table(t.assign(policy="R1")).mean_margin.sum()) or \
        advantage_table(t.assign(policy="R1")).empty


def test_thesis_misses_are_called_sampling_noise():
    t = table()
    miss = (t.traffic == "thesis") & (t.backend == "grid-calibrated") & (t.road == "road1")
    t.loc[miss, "off_paved_rate"] = 0.5  # 4 of 12 pairs now outside the interval
    words = "\n".join(robustness_sections(t)[1].text)
    assert "thesis on highway: 67% of 12" in words and "sampling noise" in words
