"""lanegame report: the tables and numbers it computes from a run's files, and the HTML as
rendered by headless Chromium (figures decoded, tables present, no broken images)."""

from __future__ import annotations

import base64
import html
import json
import re
import shutil
import struct
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from lanegame.batch import METRIC_COLUMNS, BatchConfig, run_batch
from lanegame.cli import main
from lanegame.errors import UserError
from lanegame.evaluation.report import write_report
from lanegame.evaluation.run_report import build_report, run_labels
from lanegame.evaluation.tables import reference_tables
from lanegame.pipeline.verdicts import (
    agreement,
    composite_comparison,
    grid_pairs,
    headline_composite,
    rank_correlations,
)

# off-paved rate of each policy on the grid (reward = 1 - 1.5 * off): the composite beats the
# best primitive (R1), the purified composite ties with it within the CI, the oracle is best.
POLICIES = {"composite": 0.1, "composite-purified": 0.205, "R1": 0.2, "R2": 0.3, "R3": 0.4,
            "R4": 0.5, "optimal": 0.05}


def synthetic_run(tmp_path: Path) -> Path:
    """A run directory as lanegame batch writes it, with known numbers: on sumo the policies'
    rates are grid's; on highway the off-paved order is reversed; grid@sumo equals grid."""
    rows = []
    for road in ("road1", "road6"):
        for k, (policy, off) in enumerate(POLICIES.items()):
            base = {"road": road, "policy": policy, "steps": 100, "replicates": 4,
                    "off_paved_ci95": 0.01, "collision_ci95": 0.002, "reward_ci95": 0.02,
                    "exact_off_paved_rate": np.nan, "exact_collision_rate": np.nan,
                    "learner": "mwal", "seed": 0}
            for backend, on, sign in (("grid", "", 1), ("sumo", "", 1), ("highway", "", -1),
                                      ("grid-calibrated", "sumo", 1)):
                o = off if sign > 0 else 0.6 - off
                rows.append({**base, "backend": backend, "calibrated_on": on,
                             "off_paved_rate": o, "collision_rate": 0.01 * (k + 1) * sign % 0.07,
                             "reward_per_step": 1.0 - 1.5 * o})
    df = pd.DataFrame(rows)
    run = tmp_path / "run"
    (run / "calibration" / "sumo-s0").mkdir(parents=True)
    df.to_csv(run / "metrics.csv", index=False)
    cal = {"backend": "sumo", "spawn_probability": 0.42, "spawn_ci95": [0.4, 0.44],
           "lane_weights": [0.2] * 5, "lane_weights_ci95": [[0.18, 0.22]] * 5,
           "arrivals": 840, "configured": {"spawn_probability": 0.5}}
    (run / "calibration" / "sumo-s0" / "calibration.json").write_text(json.dumps(cal))
    (run / "manifest.json").write_text(json.dumps({
        "suite": "synthetic", "argv": ["lanegame", "batch", "synthetic", "--quick"], "seed": 7,
        "settings": {"steps": 100, "replicates": 4, "iterations": 30},
        "versions": {"lanegame": "0.1.0", "numpy": "2"}}))
    return run


# figures: one per road, the roads' terrain, one scatter per rate (off-paved, collisions,
# reward), and the thesis-vs-ours figure when the reference tables are shipped
def n_figures(roads: int = 2, scatter: int = 3) -> int:
    return 1 + roads + 1 + scatter + bool(reference_tables())  # 1: the verdict's headline


def summary_of(report) -> list[str]:
    return next(s for s in report.sections if s.title == "Summary").text


def test_rank_correlations_known_orderings(tmp_path):
    table = pd.read_csv(synthetic_run(tmp_path) / "metrics.csv", keep_default_na=False,
                        na_values=[""])
    rho = rank_correlations(run_labels(table))
    reward = rho[rho.metric == "reward_per_step"].set_index(["road", "a", "b"])["rho"]
    assert reward[("road1", "grid", "sumo")] == pytest.approx(1.0)
    assert reward[("road1", "grid", "highway")] == pytest.approx(-1.0)
    assert reward[("road6", "grid", "grid-calibrated@sumo")] == pytest.approx(1.0)
    assert set(rho.policies) == {7}


def test_each_composite_against_the_best_primitive(tmp_path):
    comp = composite_comparison(run_labels(pd.read_csv(synthetic_run(tmp_path) / "metrics.csv",
                                                    keep_default_na=False, na_values=[""])))
    grid = comp[(comp.backend == "grid") & (comp.road == "road1")].set_index("composite")
    assert grid.loc["composite", "best_primitive"] == "R1"
    assert grid.loc["composite", "diff"] == pytest.approx(0.15)  # 0.85 - 0.7
    assert grid.loc["composite", "verdict"] == "better"
    assert grid.loc["composite-purified", "verdict"] == "within CI"  # -0.0075 vs 0.028
    # the oracle is neither a learner nor a primitive: 2 composites + 4 primitives ranked
    assert set(comp["learners"]) == {6} and grid.loc["composite", "rank"] == 1
    assert grid.loc["composite", "oracle_reward"] == pytest.approx(0.925)
    hw = comp[comp.backend == "highway"]
    assert set(hw["verdict"]) == {"worse"} and set(hw["best_primitive"]) == {"R4"}
    name, score = headline_composite(comp)
    # both are at least as good on 6 of 8 cells; the composite's margin is larger
    assert name == "composite"
    assert list(score["at_least"]) == [6, 6] and list(score["cells"]) == [8, 8]


def test_summary_names_the_headline_and_marks_the_oracle(tmp_path):
    report = build_report(synthetic_run(tmp_path))
    summary = summary_of(report)
    text = " ".join(summary)
    assert ("composite against the best primitive on each road, by reward per step (at least "
            "as good within the 95% CI of the difference): grid 2 of 2 (better 2, within CI 0); "
            "highway 0 of 2 (better 0, within CI 0); sumo 2 of 2 (better 2, within CI 0)") in text
    assert "composite-purified against the best primitive" in text
    assert "grid 2 of 2 (better 0, within CI 2)" in text
    assert ("Headline: composite, because it is at least as good as the best primitive in the "
            "most (road, backend) cells: 6 of 8") in text
    assert "Oracle optimal" in text and "not a learner or a primitive" in text
    # sumo's rates are the grid's: perfect agreement; highway's off-paved order is reversed
    assert ("sumo against grid (14 (road, policy) points): off-paved bias +0.000, r +1.00, "
            "within CI 100%") in text
    assert "highway against grid (14 (road, policy) points): off-paved bias" in text
    assert "off-paved bias +0.000, r -1.00" not in text  # highway's bias is not zero
    # the verdict: at most five of these answers, the headline first
    verdict = report.sections[0].verdict
    assert report.sections[0].title == "Verdict" and 3 <= len(verdict) <= 5
    assert verdict[0].startswith("composite leads: at least as good as the best primitive in "
                                 "6 of 8 (road, backend) cells within the 95% CI (better 6, "
                                 "within CI 0, worse 2)")
    assert verdict[1] == "The other composites, cells not worse: composite-purified 6 of 8."
    assert verdict[2].startswith("Against the grid, reward per step: ")
    assert "sumo r +1.00, within CI 100%" in verdict[2] and "highway r -1.00" in verdict[2]
    assert verdict[-1] == "56 rows: 2 road(s), 7 policies, backend(s) grid, highway, sumo, " \
        "grid-calibrated@sumo."
    road = next(s for s in report.sections if s.title == "Road road1")
    rates = road.details[0][1]
    assert rates["policy"].iloc[0] == "composite" and rates["policy"].iloc[-1] == "optimal (oracle)"


def test_agreement_statistics_known_answers(tmp_path):
    t = run_labels(pd.read_csv(synthetic_run(tmp_path) / "metrics.csv", keep_default_na=False,
                            na_values=[""]))
    st = agreement(grid_pairs(t)).set_index(["metric", "backend"])
    assert st.loc[("off_paved_rate", "sumo"), "r"] == pytest.approx(1.0)
    assert st.loc[("off_paved_rate", "sumo"), "within CI"] == 1.0
    assert st.loc[("off_paved_rate", "highway"), "r"] == pytest.approx(-1.0)
    # highway: y = 0.6 - x, so the mean of y - x is 0.6 - 2 * mean(x)
    x = np.array(list(POLICIES.values()))
    assert st.loc[("off_paved_rate", "highway"), "bias"] == pytest.approx(0.6 - 2 * x.mean())
    assert st.loc[("reward_per_step", "grid-calibrated@sumo"), "points"] == 14


def test_report_contents(tmp_path):
    run = synthetic_run(tmp_path)
    report = build_report(run)
    titles = [s.title for s in report.sections]
    assert titles[:6] == ["Verdict", "Summary", "Settings", "Composites against the primitives",
                          "Grid against the simulators", "Roads"]
    assert "Road road1" in titles and "Calibrated traffic" in titles
    summary = " ".join(summary_of(report))
    assert "grid vs highway" in summary and "-1.00" in summary
    assert "grid vs sumo" in summary and "+1.00" in summary
    assert ("grid vs sumo: Spearman rho of the policy orderings (mean over 2 road(s)) "
            "off-paved +1.00") in summary
    assert "same best policy by reward on 2 of 2" in summary and "on 0 of 2" in summary
    settings = dict(report.sections[2].tables[0][1].itertuples(index=False))
    assert settings["settings.steps"] == "100" and settings["seed"] == "7"
    assert settings["command line"] == "lanegame batch synthetic --quick"
    assert "numpy 2" in settings["versions"]
    glance = report.sections[3].tables[0][1]
    assert list(glance.columns) == ["road", "composite", "grid", "highway", "sumo",
                                    "grid-calibrated@sumo"]
    assert glance.iloc[0]["grid"] == "better (+0.150)"
    detail = report.sections[3].details[0][1]
    grid = detail[(detail.backend == "grid") & (detail.composite == "composite")]
    assert list(grid["rank"]) == ["1 of 6", "1 of 6"]
    assert list(grid["oracle ± CI"]) == ["0.9250 ± 0.0200"] * 2
    md, _page = write_report(report, run)
    text = md.read_text()
    assert "0.4200" in text and "[0.4000, 0.4400]" in text  # the calibrated spawn probability
    assert "0.1000 ± 0.0100" in text  # composite off-paved on grid with its half-width
    assert len(list((run / "report").glob("*.png"))) == n_figures()
    # no recomputation: the report reads only the run's files (a deleted ledger is fine)
    assert not (run / "ledger.sqlite").exists()


def test_every_named_figure_is_embedded(tmp_path):
    """Each figure the report names (Markdown image, section figure or figure beside a table)
    is a PNG file in DIR/report and the same bytes are embedded in report.html."""
    run = synthetic_run(tmp_path)
    report = build_report(run)
    md, page = write_report(report, run)
    named = re.findall(r"!\[([^\]]+)\]\((report/[^)]+\.png)\)", md.read_text())
    expected = [f[0] for s in report.sections for f in s.figures] + [
        b[0] for s in report.sections for b in s.beside]
    assert sorted(n for n, _f in named) == sorted(expected) and len(expected) == n_figures()
    assert {"grid-vs-off_paved_rate", "grid-vs-collision_rate", "grid-vs-reward_per_step",
            "roads", "road1", "road6"} <= set(expected)
    embedded = dict(re.findall(r'<img alt="([^"]+)" src="data:image/png;base64,([^"]+)"',
                               page.read_text()))
    for name, fname in named:
        assert name in embedded, f"figure {name} is not in report.html"
        assert base64.b64decode(embedded[name]) == (run / fname).read_bytes()


def test_terrain_figures_have_a_legend_and_region_boundaries():
    from matplotlib.figure import Figure

    from lanegame.evaluation.figures import draw_terrain, roads_figure
    from lanegame.scenarios import load_road

    ax = Figure().add_subplot()
    draw_terrain(ax, load_road("road6"))
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["paved (+0.5)", "unpaved (-1)", "region boundary"]
    dashed = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    assert len(dashed) == 2  # road6: 3 regions, 2 boundaries
    fig = roads_figure([load_road("road6"), load_road("R3")])
    assert [t.get_text() for t in fig.legends[0].get_texts()] == labels


def test_thesis_beside_ours(tmp_path, monkeypatch):
    from lanegame.evaluation import run_report as report

    ref = {"off_paved_rate": pd.DataFrame(
        {"road1": [0.4, 0.5, 0.3], "road6": [0.12, 0.36, 0.2]},
        index=pd.Index(["composite", "R1", "R2"], name="policy"))}
    monkeypatch.setattr(report, "reference_tables", lambda: ref)
    rep = build_report(synthetic_run(tmp_path))
    sec = next(s for s in rep.sections if s.title == "Thesis beside ours")
    (_name, table), = sec.details  # folded under the figure
    assert len(table) == 6 and len(sec.figures) == 1  # 2 roads x 3 shared policies
    row = table[(table.road == "road6") & (table.policy == "composite")].iloc[0]
    assert (row.thesis, row.ours) == (pytest.approx(0.12), pytest.approx(0.1))
    summary = " ".join(summary_of(rep))
    # ours: composite 0.1 on both roads, below the thesis's 0.4 and 0.12
    assert "our composite is lower than the thesis's on 2 of 2 road(s)" in summary


def test_reference_tables_are_read_when_shipped():
    ref = reference_tables()
    for df in ref.values():  # as in the thesis: one row per policy, one column per road
        assert "composite" in df.index and "road1" in df.columns


def test_report_errors(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nope")]) == 2
    assert "no such run directory" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="no metrics.parquet or metrics.csv"):
        build_report(tmp_path / "empty")
    (tmp_path / "bad").mkdir()
    pd.DataFrame({"road": ["x"]}).to_csv(tmp_path / "bad" / "metrics.csv", index=False)
    with pytest.raises(UserError, match=r"metrics: missing column\(s\) backend"):
        build_report(tmp_path / "bad")


# ----------------------------------------------------------------------------------------------
# Chromium

CHECK = """
<script>
window.addEventListener("load", function () {
  var imgs = Array.prototype.slice.call(document.images);
  var broken = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); });
  var out = document.createElement("pre");
  out.id = "render-check";
  out.textContent = JSON.stringify({
    images: imgs.length, broken: broken.length,
    widths: imgs.map(function (i) { return i.naturalWidth; }),
    tables: document.querySelectorAll("table").length,
    rows: document.querySelectorAll("tbody tr").length,
    h2: Array.prototype.map.call(document.querySelectorAll("h2"),
                                 function (h) { return h.textContent; })
  });
  document.body.appendChild(out);
});
</script>
"""


def chromium() -> str:
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    if Path("/usr/bin/chromium").exists():
        return "/usr/bin/chromium"
    pytest.fail("headless Chromium is needed to check the HTML report: install the Debian "
                "package 'chromium' (scripts/setup-system.sh does)", pytrace=False)


def render(page: Path, tmp_path: Path) -> dict:
    """Load a copy of ``page`` with a checking script in headless Chromium; return the
    script's findings (written into the DOM, read back with --dump-dom)."""
    probe = tmp_path / "probe.html"
    probe.write_text(page.read_text().replace("</body>", CHECK + "</body>"))
    cmd = [chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", "--disable-dev-shm-usage", f"--user-data-dir={tmp_path / 'chr'}",
           "--virtual-time-budget=10000", "--dump-dom", probe.as_uri()]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    m = re.search(r'<pre id="render-check">(.*?)</pre>', r.stdout, re.DOTALL)
    assert m, f"Chromium did not run the check (exit {r.returncode}): {r.stderr[-800:]}"
    return json.loads(html.unescape(m.group(1)))


def png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_html_renders_in_chromium(tmp_path):
    run = synthetic_run(tmp_path)
    _md, page = write_report(build_report(run), run)
    text = page.read_text()
    # self-contained: every image is an embedded PNG, nothing is fetched
    srcs = re.findall(r'<img [^>]*src="([^"]+)"', text)
    figures = n_figures()
    assert len(srcs) == figures and all(s.startswith("data:image/png;base64,") for s in srcs)
    for s in srcs:
        w, h = png_size(base64.b64decode(s.split(",", 1)[1]))
        assert w > 100 and h > 100
    assert not re.search(r'(src|href)="(https?:|file:|/)', text)
    found = render(page, tmp_path)
    assert found["images"] == figures and found["broken"] == 0 and min(found["widths"]) > 100
    assert found["tables"] >= 6 and found["rows"] > 20
    assert found["h2"][:4] == ["Verdict", "Summary", "Settings",
                               "Composites against the primitives"]
    assert "Grid against the simulators" in found["h2"] and "Roads" in found["h2"]
    assert "Rank correlation between backends" in found["h2"]


def test_batch_then_report_end_to_end(tmp_path, capsys):
    """lanegame batch (grid-expert, quick) then lanegame report on its directory."""
    suite = tmp_path / "s.toml"
    suite.write_text('name = "e2e"\nbasis = ["R1"]\nroads = ["R2", "road6"]\n' + textwrap.dedent(
        """
        [batch]
        kind = "grid-expert"
        backends = ["grid"]
        [batch.quick]
        steps = 40
        replicates = 2
        """))
    res = run_batch(BatchConfig(str(suite), str(tmp_path / "run"), quick=True), progress=False)
    assert list(res.table.columns[:len(METRIC_COLUMNS)]) == list(METRIC_COLUMNS)
    assert main(["report", str(tmp_path / "run")]) == 0
    out = capsys.readouterr().out
    assert "- 4 rows: 2 road(s), 2 policies, backend(s) grid." in out and "report.html" in out
    found = render(tmp_path / "run" / "report.html", tmp_path)
    # the headline, one figure per road and the roads' terrain; no scatter (the grid is the
    # only backend)
    assert found["images"] == 4 and found["broken"] == 0
    assert "No composite in this run" in out


def test_batch_settings_per_task(tmp_path):
    """A batch's manifest has no run seed (each task has its own): the settings say so and list
    the tasks with their seeds."""
    run = synthetic_run(tmp_path)
    t = pd.read_csv(run / "metrics.csv")
    t["seed"] = np.where(t.road == "road1", 0, 1)
    t["task"] = "evaluate-" + t.road + "-s" + t.seed.astype(str)
    t.to_csv(run / "metrics.csv", index=False)
    man = json.loads((run / "manifest.json").read_text())
    (run / "manifest.json").write_text(json.dumps({**man, "seed": None}))
    sec = next(s for s in build_report(run).sections if s.title == "Settings")
    settings = dict(sec.tables[0][1].itertuples(index=False))
    assert settings["seed"] == "per task: 0, 1"
    tasks = sec.tables[1][1]
    assert list(tasks["task"]) == ["evaluate-road1-s0", "evaluate-road6-s1"]
    assert list(tasks["seed"]) == [0, 1]


def test_headers_in_words_match_whole_parts_of_a_name():
    from lanegame.evaluation.tables import header_words

    assert header_words("off_paved_ci95") == "off-paved ± 95%"
    assert header_words("lp_value") == "LP value"
    assert header_words("mw_check_bound") == "MW check bound"
    assert header_words("p_value") == "P value"
    # a part's letters inside another word stay as they are ("step_" holds "p_")
    assert header_words("reward_per_step_ci95") == "reward per step ± 95%"
    assert header_words("help_lp") == "help LP"
    assert header_words("composite") == "composite"
