"""evaluation.reproduction: the report of a ``lanegame reproduce`` run, built from a synthetic
run directory with known numbers, its computed verdict, its number formats, and its layout as
rendered by headless Chromium at 1400 px (the verdict first, the first figure within 2,000 px
and before any long table)."""

from __future__ import annotations

import html
import io
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from lanegame.cli import main
from lanegame.evaluation.report import FOLD_ROWS, write_report
from lanegame.evaluation.reproduction import (
    is_reproduction_run,
    load_reproduction_data,
    reproduction_report,
    statements,
)
from lanegame.evaluation.sections import MAX_VERDICT_LINES, Section, verdict_problems
from lanegame.evaluation.tables import reference_tables
from lanegame.fmt import cell, column_kind

ROADS = [f"road{i}" for i in range(1, 12)]
PRIMS = [f"R{i}" for i in range(1, 9)]
POLICIES = ["composite", "composite-gpi", "optimal", *PRIMS]
COLLISION_FACTOR = 10  # our primitives collide this many times less than the thesis's


def _png() -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4, 1.5))
    FigureCanvasAgg(fig)
    fig.add_subplot().plot([0, 1], [0, 1])
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=60)
    return buf.getvalue()


def metrics_table(roads=ROADS) -> pd.DataFrame:
    """Primitives at the thesis's off-paved rates and a tenth of its collisions; the composite
    best (off-paved 0.01, reward 0.9) everywhere, the oracle above it."""
    ref = reference_tables()
    rows = []
    for road in roads:
        for p in POLICIES:
            if p in PRIMS:
                off = float(ref["off_paved_rate"].at[p, road]) if road in ref[
                    "off_paved_rate"] else 0.3
                coll = (float(ref["collision_rate"].at[p, road]) if road in ref[
                    "collision_rate"] else 0.02) / COLLISION_FACTOR
            else:
                off, coll = {"composite": (0.01, 0.001), "composite-gpi": (0.005, 0.004),
                             "optimal": (0.002, 0.003)}[p]
            rows.append({"road": road, "policy": p, "backend": "grid", "traffic": "thesis",
                         "steps": 4500, "replicates": 20, "off_paved_rate": off,
                         "off_paved_ci95": 0.001, "collision_rate": coll,
                         "collision_ci95": 0.0001, "reward_per_step": 1 - 1.5 * off - coll,
                         "reward_ci95": 0.002})
    return pd.DataFrame(rows)


def synthetic_reproduction(tmp_path: Path, roads=ROADS) -> Path:
    """A run directory laid out as ``lanegame reproduce`` writes it."""
    run = tmp_path / "repro"
    ev = run / "evaluation"
    m = metrics_table(roads)
    (ev / "compositions").mkdir(parents=True)
    m.to_csv(ev / "metrics.csv", index=False)
    gaps = m[["road", "policy"]].assign(
        exact_reward_per_step=m.reward_per_step, random_reward_per_step=-0.05,
        optimal_reward_per_step=1.0)
    gaps["gap_closed"] = (gaps.exact_reward_per_step + 0.05) / 1.05
    gaps.to_csv(ev / "gaps.csv", index=False)
    for road in roads:
        d = ev / "compositions" / road
        d.mkdir()
        worst = m[m.road == road][["policy", "reward_per_step", "off_paved_rate",
                                   "collision_rate"]].assign(process="p0.7")
        worst.to_csv(d / "worst_case.csv", index=False)
        (d / "manifest.json").write_text(json.dumps({"config": {"composition": {
            "iterations": 1000, "step_size": "tuned", "values": "counterfactual",
            "nature": "random", "solver": "exact", "refresh_every": 10}}}))
    for exp in ("road6", "road1-R7R8"):
        d = run / "experiments" / exp
        d.mkdir(parents=True)
        (d / "manifest.json").write_text(json.dumps({"final_weights": {
            "region 1": {"R3": 1.0, "R4": 0.0}, "region 2": {"R3": 0.25, "R4": 0.75}}}))
        pd.DataFrame({"region": [1, 2], "lp_value": [0.9, 0.8],
                      "mw_check": [0.89, 0.75]}).to_csv(d / "games.csv", index=False)
        (d / "figure.png").write_bytes(_png())
    (run / "basis").mkdir()
    (run / "basis" / "manifest.json").write_text(json.dumps({"config": {
        "learners": ["mwal"], "solver": "exact", "iterations": 100, "step_size": "tuned",
        "demos": 500, "demo_steps": 2500, "seed": 0}}))
    (run / "manifest.json").write_text(json.dumps({
        "command": "reproduce", "config": {"experiments": ["road6", "road1-R7R8"]},
        "times": {"basis": 36.75937, "compositions": 66.3, "total": 136.70715}}))
    (run / "notes.txt").write_text("the user's own file")
    return run


def test_verdict_is_computed_from_the_data(tmp_path):
    data = load_reproduction_data(synthetic_reproduction(tmp_path),
                                  {"road6": ("4.12", "R3 -> R4 -> R1 with the full basis")})
    report = reproduction_report(data)
    assert report.sections[0].title == "Verdict"
    verdict = report.sections[0].verdict
    assert 1 <= len(verdict) <= MAX_VERDICT_LINES
    text = " ".join(verdict)
    # the composite has the lowest off-paved rate on every road, the thesis's on fewer
    ref = reference_tables()["off_paved_rate"]
    thesis_best = sum(ref.at["composite", r] <= ref[r].drop("composite").min() for r in ROADS)
    assert text.startswith("Reproduced:")
    assert f"lowest on 11 of 11 (thesis: {thesis_best} of 11)" in text
    # the primitives' off-paved rates are the thesis's: no difference, r = 1
    assert "Table C.1 (off-paved) agrees" in text and "0.000 from the thesis's" in text
    assert "(r 1.00, 88 cells)" in text
    assert f"differs: ours {COLLISION_FACTOR}x fewer" in text  # computed from the tables
    assert "exact best responses keep their lanes" in text  # the basis is exact
    assert data.experiments[0].figure == "4.12" and data.experiments[1].figure == ""


def test_statements_without_a_thesis_reference(tmp_path):
    m = metrics_table(["my-road", "other-road"])
    lines = statements(m, None)
    # no comparison with the thesis (the labels "beyond the thesis" name what a policy is)
    assert not any(re.search(r"the thesis: |as the thesis's|Table C\.|0 of 0", x)
                   for x in lines), lines
    assert any("off-paved rate on 2 of 2 roads." in x for x in lines)
    data = load_reproduction_data(synthetic_reproduction(tmp_path, ["my-road"]))
    verdict = reproduction_report(data).sections[0].verdict
    assert verdict[0].startswith("No thesis numbers for these roads")
    assert not any("Table C." in x for x in verdict)


def test_section_refuses_a_long_verdict():
    with pytest.raises(ValueError, match="at most 5"):
        Section("Verdict", [], verdict=["x"] * (MAX_VERDICT_LINES + 1))


def test_section_refuses_a_count_without_its_total():
    """No verdict line states a count without its total, nor an equivalence count without the
    share left undecided: the engine refuses such a line for every report kind."""
    bad = {"Calibrated grid equivalent to the simulator (TOST at 5%): highway 75 of 462 rows.":
           "without the inconclusive",
           "The composite is best on 3 of the roads.": "names no total",
           "highway: 75 equivalent, 387 inconclusive.": "without its total"}
    for line, why in bad.items():
        assert any(why in p for p in verdict_problems(line)), line
        with pytest.raises(ValueError, match=why):
            Section("Verdict", [], verdict=[line])
    good = ["highway 75 equivalent, 387 inconclusive, 0 different of 462 rows at 200 steps x "
            "3 drives: too few drives to decide.",
            "composite leads: not worse in 6 of 8 cells (better 6, equivalent 0, tied 0, "
            "worse 2).",
            "The game value is within 8.95e-03 of the linear programme's on 2 of 2 regions.",
            "Against nature's 12 traffic processes the composite's worst case is at least "
            "every primitive's on 11 of 11 roads."]
    assert [verdict_problems(x) for x in good] == [[]] * len(good)


def test_every_report_kind_states_counts_with_their_totals(tmp_path):
    """The verdicts of a reproduction and of an evaluate run, as built: every "N of" names
    its total (the engine checks it; here the sentences are read back)."""
    run = synthetic_reproduction(tmp_path)
    verdicts = [reproduction_report(load_reproduction_data(run)).sections[0].verdict]
    ev = tmp_path / "eval"
    ev.mkdir()
    metrics_table().to_csv(ev / "metrics.csv", index=False)
    (ev / "manifest.json").write_text(json.dumps({"command": "evaluate", "seed": 0}))
    from lanegame.evaluation.run_report import build_report

    verdicts.append(build_report(ev).sections[0].verdict)
    for verdict in verdicts:
        counts = [m for x in verdict for m in re.findall(r"\b\d+ of \S+", x)]
        assert counts and all(re.fullmatch(r"\d+ of \d+\S*", c) for c in counts), verdict
        assert all(verdict_problems(x) == [] for x in verdict)


def test_number_formats_by_column_kind():
    assert [column_kind(c) for c in ("seconds", "gap_closed", "steps", "reward_per_step",
                                     "within CI")] == ["seconds", "share", "count", "rate",
                                                       "share"]
    assert cell(66.3, "seconds") == "66.3 s" and cell(np.float64(36.75937), "seconds") == "36.8 s"
    assert cell(0.79245, "share") == "79.2%" and cell(1.0, "share") == "100.0%"
    assert cell(4500.0, "count") == "4500" and cell(np.int64(20), "count") == "20"
    assert cell(-1e-12) == "0.0000" and cell(0.015) == "0.0150" and cell(float("nan")) == ""
    assert cell("R1") == "R1" and cell(True) == "True"


def _chromium() -> str:
    for name in ("chromium", "chromium-browser"):
        if shutil.which(name):
            return str(shutil.which(name))
    pytest.fail("headless Chromium is needed to check the HTML report: install the Debian "
                "package 'chromium' (scripts/setup-system.sh does)", pytrace=False)


# positions in CSS px from the top of the page, measured after layout
LAYOUT = """
<script>
window.addEventListener("load", function () {
  function top(el) { return el.getBoundingClientRect().top + window.scrollY; }
  var h2 = Array.prototype.slice.call(document.querySelectorAll("h2"));
  var imgs = Array.prototype.slice.call(document.images);
  var long = Array.prototype.slice.call(document.querySelectorAll("table")).filter(
      function (t) { return t.querySelectorAll("tbody tr").length > FOLD_ROWS; });
  var out = document.createElement("pre");
  out.id = "layout";
  out.textContent = JSON.stringify({
    width: document.documentElement.clientWidth,
    h2: h2.map(function (h) { return [h.textContent, top(h)]; }),
    first_img: imgs.length ? top(imgs[0]) : null,
    broken: imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); }).length,
    long_tables: long.map(function (t) { return top(t.closest("details") || t); }),
    long_folded: long.map(function (t) { return !!t.closest("details"); }),
    verdict_lines: document.querySelectorAll(".verdict p").length,
    verdict_rendered_lines: Array.prototype.reduce.call(
        document.querySelectorAll(".verdict p"), function (n, p) {
          var lh = parseFloat(getComputedStyle(p).lineHeight);
          return n + Math.round(p.getBoundingClientRect().height / lh); }, 0)
  });
  document.body.appendChild(out);
});
</script>
""".replace("FOLD_ROWS", str(FOLD_ROWS))


def layout(page: Path, tmp_path: Path) -> dict:
    probe = tmp_path / "layout.html"
    probe.write_text(page.read_text().replace("</body>", LAYOUT + "</body>"))
    cmd = [_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--disable-dev-shm-usage", "--hide-scrollbars", "--window-size=1400,2000",
           f"--user-data-dir={tmp_path / 'chr'}", "--virtual-time-budget=10000",
           "--dump-dom", probe.as_uri()]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    m = re.search(r'<pre id="layout">(.*?)</pre>', r.stdout, re.DOTALL)
    assert m, f"Chromium did not run the check (exit {r.returncode}): {r.stderr[-800:]}"
    return json.loads(html.unescape(m.group(1)))


def test_reproduce_report_answers_first_in_chromium(tmp_path, capsys):
    run = synthetic_reproduction(tmp_path)
    assert is_reproduction_run(run)
    assert main(["report", str(run)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("- Reproduced:") and "report.html" in out
    assert (run / "notes.txt").read_text() == "the user's own file"  # nothing else touched
    assert (run / "report" / "figure_4_24.png").is_file()
    found = layout(run / "report.html", tmp_path)
    assert found["width"] == 1400 and found["broken"] == 0
    titles = [t for t, _y in found["h2"]]
    assert titles[:2] == ["Verdict", "Thesis Figures 4.24 and 4.25"]
    verdict_y = found["h2"][0][1]
    assert verdict_y < found["first_img"] < 2000, found
    assert 1 <= found["verdict_lines"] <= MAX_VERDICT_LINES
    # ... and each fits on one line at 1400 px: five lines on the screen
    assert found["verdict_rendered_lines"] == found["verdict_lines"], found
    # the long tables (metrics and worst case: 121 rows each) are folded, below the figure
    assert len(found["long_tables"]) >= 2 and all(found["long_folded"])
    assert min(found["long_tables"]) > found["first_img"]
    md = (run / "report.md").read_text()
    assert "| basis | 36.8 s |" in md and "| compositions | 66.3 s |" in md  # timings
    assert "66.3000" not in md
    assert re.search(r"\| road1 \| [0-9.]+% \|", md)  # the gap closed, as shares
    assert "| 4500 | 20 |" in md  # steps and replicates as integers


def test_reproduce_report_fits_1280_px(tmp_path, rendered_widths):
    """The report of a reproduction of all 11 roads at 1280 px, every folded table opened:
    no table is wider than the room it has (Tables C.1 and C.2, 23 columns, come in parts,
    each led by the policy), no header is a snake_case name, and every figure drawn from the
    run's numbers is at least 300 px wide (the experiments' figures here are stand-ins; the
    real ones are checked on a reproduce run in tests/pipeline/test_reproduce.py)."""
    run = synthetic_reproduction(tmp_path)
    assert main(["report", str(run)]) == 0
    found = rendered_widths(run / "report.html", 1280)
    assert found["page"] == 1280
    for t in found["tables"]:
        assert t["width"] <= t["room"] + 0.5 and t["right"] <= found["page"], t
    c1 = [t for t in found["tables"] if t["name"].startswith("Table C.1")]
    assert len(c1) == 2 and sum(t["columns"] - 1 for t in c1) == 22  # 11 roads x 2
    drawn = [i for i in found["images"] if not i["alt"].startswith("experiment_")]
    assert {"figure_4_24", "figure_4_25", "thesis-vs-ours"} <= {i["alt"] for i in drawn}
    assert min(i["width"] for i in drawn) >= 300, drawn
    page = (run / "report.html").read_text()
    headers = re.findall(r"<th>([^<]*)</th>", page)
    assert headers and not [h for h in headers if "_" in h], set(headers)


def test_evaluate_report_answers_first_in_chromium(tmp_path):
    """The run report of an evaluate-like run: a verdict, then its headline figure before the
    long tables (the metrics written as lanegame evaluate writes them)."""
    run = tmp_path / "eval"
    run.mkdir()
    metrics_table().to_csv(run / "metrics.csv", index=False)
    (run / "manifest.json").write_text(json.dumps({"command": "evaluate", "seed": 0}))
    assert not is_reproduction_run(run)
    assert main(["report", str(run)]) == 0
    found = layout(run / "report.html", tmp_path)
    assert found["h2"][0][0] == "Verdict"
    assert found["h2"][0][1] < found["first_img"] < 2000
    assert all(y > found["first_img"] for y in found["long_tables"])
    assert 1 <= found["verdict_lines"] <= MAX_VERDICT_LINES


def test_write_report_folds_long_tables_below_the_figures(tmp_path):
    from lanegame.evaluation.sections import Report

    long = pd.DataFrame({"road": [f"r{i}" for i in range(FOLD_ROWS + 1)], "seconds": 1.5})
    short = pd.DataFrame({"road": ["a"], "gap_closed": [0.5]})
    report = Report("t", [Section("S", ["words"], [("long", long), ("short", short)],
                                  [("fig", _png(), "a caption")], verdict=["answer"])])
    md, page = write_report(report, tmp_path)
    text = page.read_text()
    i_verdict, i_fig = text.index('class="verdict"'), text.index("<img")
    i_short, i_long = text.index("<em>short</em>"), text.index("<details><summary><em>long")
    assert i_verdict < i_fig < i_short < i_long
    assert "a caption" in text and "1.5 s" in text and "50.0%" in text
    assert f"*long* ({FOLD_ROWS + 1} rows)" in md.read_text()


def test_coincident_lines_are_grouped():
    from lanegame.evaluation.figures import coincident_groups

    a = np.array([0.1, 0.5, 0.3])
    groups = coincident_groups({"composite": a, "composite-purified": a + 0.004,
                                "composite-gpi": a - 0.05, "composite-assigned": a - 0.003},
                               tol=0.005)
    assert groups == [["composite", "composite-purified", "composite-assigned"],
                      ["composite-gpi"]]


def test_rate_figure_legend_outside_the_axes():
    """Figures 4.24/4.25: the legend lies right of the axes (it covers no point), and the
    coinciding composites are one line labelled with all their names."""
    from lanegame.evaluation import figures

    drawn = {}
    real = figures.png_bytes

    def keep(fig, dpi=90):
        drawn["fig"] = fig
        return real(fig, dpi)

    m = metrics_table()
    # apart from the composite by more than 1% of the axis: lines of their own
    m.loc[m.policy == "optimal", "off_paved_rate"] = 0.1
    m.loc[m.policy == "composite-gpi", "off_paved_rate"] = 0.05
    m = pd.concat([m, m[m.policy == "composite"].assign(policy="composite-purified")])
    try:
        figures.png_bytes = keep
        figures.thesis_rate_figure(m, "off_paved_rate", "t", "y")
    finally:
        figures.png_bytes = real
    fig = drawn["fig"]
    ax = fig.axes[0]
    renderer = fig.canvas.get_renderer()
    legend = ax.get_legend().get_window_extent(renderer)
    assert legend.x0 >= ax.get_window_extent(renderer).x1
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "composite = composite-purified (one marker)" in labels
    # the roads are categories: markers, no line from one road to the next (the only lines
    # are the vertical separators between roads)
    for line in ax.get_lines():
        xs = np.asarray(line.get_xdata(), dtype=float)
        assert line.get_linestyle() == "None" or np.ptp(xs) == 0, line.get_label()
    # the primitives are one legend entry, the legend's type at least 8 pt (10 px at 90 dpi)
    assert sum(t.startswith("primitives (R1..R8") for t in labels) == 1
    assert not {f"R{i}" for i in range(1, 9)} & set(labels) and len(labels) <= 10
    assert min(t.get_fontsize() for t in ax.get_legend().get_texts()) >= 8
    assert "thesis composite" in labels and "optimal (oracle)" in labels
    assert "composite, GPI per state" in labels


def test_the_engine_and_the_robustness_sections_import_neither_the_other():
    """report.py (the engine) and robustness.py (sections) share only sections.py: no import
    between them at any level, lazy ones included."""
    import ast

    import lanegame.evaluation as ev

    folder = Path(ev.__file__).parent

    def imports(name: str) -> set[str]:
        tree = ast.parse((folder / f"{name}.py").read_text())
        return {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}

    assert not {"report", "lanegame.evaluation.report", "run_report"} & imports("robustness")
    assert not {"robustness", "lanegame.evaluation.robustness"} & imports("report")


def test_experiments_in_the_given_order_without_a_manifest(tmp_path):
    run = synthetic_reproduction(tmp_path)
    (run / "manifest.json").unlink()  # as while lanegame reproduce still runs
    data = load_reproduction_data(run, {"road1-R7R8": ("4.13", "R7 -> R8"), "road6": ("4.12",
                                                                                     "")})
    assert [e.id for e in data.experiments] == ["road1-R7R8", "road6"]
    assert data.times == {} and data.basis_config["iterations"] == 100


def test_gate_panel_is_legible_at_100_percent():
    """The composition figure's gate panel ((e) who drives where) on a row of its own: at least
    300 px wide as saved (90 dpi) and shown (the figure fits the 1,200 px page unscaled), its
    legend at 10 points (12.5 px), every primitive that drives somewhere in it."""
    from types import SimpleNamespace

    from lanegame.evaluation import figures
    from lanegame.scenarios import load_road

    road = load_road("road6")
    rng = np.random.default_rng(0)
    names = [f"R{i}" for i in range(1, 9)]
    R, n = road.n_regions, len(names)
    result = SimpleNamespace(names=names, game_values=rng.uniform(0.5, 1, (20, R)),
                             final_weights=rng.dirichlet(np.ones(n), R))
    drive = rng.uniform(0, 1, (road.rows, road.lanes, n))
    drawn = {}
    real = figures.png_bytes

    def keep(fig, dpi=90):
        drawn["fig"], drawn["dpi"] = fig, dpi
        return real(fig, dpi)

    try:
        figures.png_bytes = keep
        png = figures.composition_figure(road, result, rng.uniform(0, 1, (R, road.lanes)),
                                         rng.uniform(0, 0.1, R), "t", drive)
    finally:
        figures.png_bytes = real
    fig, dpi = drawn["fig"], drawn["dpi"]
    width_px = int.from_bytes(png[16:20], "big")
    assert width_px <= 1200  # shown at 100% in the report's page
    renderer = fig.canvas.get_renderer()
    gate = next(ax for ax in fig.axes if ax.get_title() == "(e) gate: who drives where")
    assert gate.get_window_extent(renderer).width / fig.dpi * dpi >= 300
    legend = next(ax.get_legend() for ax in fig.axes if ax.get_legend() is not None
                  and ax.get_legend().get_title().get_text() == "drives the cell")
    texts = [t.get_text() for t in legend.get_texts()]
    assert set(names) <= set(texts) and min(t.get_fontsize() for t in legend.get_texts()) >= 10


def test_a_rare_collision_rate_is_not_printed_as_zero():
    from lanegame.fmt import small_rate

    assert small_rate(0.0) == "0"
    assert small_rate(0.0115) == "0.0115"  # four decimals as the tables
    assert small_rate(0.0008) == "0.00080"  # two significant digits below 0.001
    assert small_rate(1.9e-5) == "0.000019"
    assert float(small_rate(3.3e-7)) == pytest.approx(3.3e-7)
