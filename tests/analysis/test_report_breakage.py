"""The report and the collected tables of runs that crush their grains (ISO 13503-2: fines per closure stress
and the K-value), on the real runs of tests/data/breakage_run/ (its README): the answer's fines and K-value
columns against the run's own files, the lower-bound footnote of a crush loop stopped at max_rounds, the
fines figure, the conductivity with and without crushing of a study's pairs, the per-case K-value and the
breakage columns of `collect`, and that a run without breakage gets none of it. No engine runs."""

from __future__ import annotations

import base64
import json
import math
import re
import shutil
import struct

import pandas as pd
import pytest

from demdeck.analysis.report import (LOWER_BOUND, LOWER_BOUND_NOTE, _crushing, _crushing_pairs, _k_text,
                                     _line_label, _study_inputs, write_report)
from demdeck.breakage.iso import k_value
from demdeck.sweep.collect import collect

from conftest import DATA
from test_report import _md_tables

FIXTURE = DATA / "breakage_run"
STUDY_CASES = {  # case id -> (proppant, crushing)
    "2c877222b37d0ad1-liggghts": ("silica_sand", True),
    "26068106ea3c4d7e-liggghts": ("silica_sand", False),
    "d9b53dba169dc502-liggghts": ("ceramic", True),
    "830be84a6cbf31d6-liggghts": ("ceramic", False),
}
PLAIN_RUN = "830be84a6cbf31d6-liggghts"   # ceramic without crushing, kept as a run directory
STANDARD_FIGURES = ["conductivity_md_ft_vs_stress.png", "porosity_core_vs_stress.png", "strain_vs_stress.png",
                    "stress_vs_time.png"]


def _with_parquet(folder):
    """Every response.csv under folder also as the response.parquet the run wrote beside it."""
    for csv in folder.rglob("response.csv"):
        if not (csv.parent / "response.parquet").exists():
            pd.read_csv(csv).to_parquet(csv.parent / "response.parquet", index=False)
    return folder


@pytest.fixture
def run_dir(tmp_path):
    """The LIGGGHTS run with breakage, copied (without the study beside it)."""
    out = tmp_path / "run"
    shutil.copytree(FIXTURE, out, ignore=shutil.ignore_patterns("study", "README.md"))
    return _with_parquet(out)


@pytest.fixture
def study_dir(tmp_path):
    out = tmp_path / "study"
    shutil.copytree(FIXTURE / "study", out)
    return _with_parquet(out)


def _answer(md: str) -> pd.DataFrame:
    return next(t for title, t in _md_tables(md).items() if title.startswith("The answer"))


def _png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def _check_png(path) -> None:
    w, h = _png_size(path)
    assert 500 <= w <= 2500 and 350 <= h <= 1500, (w, h)
    assert path.stat().st_size > 15_000       # lines, labels and a legend, not an empty canvas


def test_run_report_has_fines_per_stress_and_the_k_value(run_dir):
    rep = write_report(run_dir, paraview=False)
    md = rep.markdown.read_text()
    own = pd.read_csv(run_dir / "response.csv")
    result = json.loads((run_dir / "result.json").read_text())
    stages = json.loads((run_dir / "breakage.json").read_text())["stages"]
    assert re.findall(r"^## (.+)$", md, flags=re.MULTILINE)[0] == (
        "The answer: porosity, conductivity and fines at each closure stress, and the K-value")
    answer = _answer(md)
    assert len(answer) == 1
    cols = list(answer.columns)
    assert cols.index("conductivity md·ft at 8000 psi") < cols.index("fines % at 4000 psi") \
        < cols.index("fines % at 8000 psi") < cols.index("K-value psi") == len(cols) - 2
    for r in own.itertuples():
        psi = f"{r.closure_stress_psi:.0f}"
        cell = answer[f"fines % at {psi} psi"].iloc[0]
        text = f"{100 * r.fines_fraction:.3g}"
        if stages[r.stage]["finished"]:
            assert cell == text
        else:                                    # the crush loop stopped at max_rounds, still crushing
            assert cell == f"{text} {LOWER_BOUND}"
    assert answer["fines % at 8000 psi"].iloc[0] == "20.3 †" and answer["fines % at 4000 psi"].iloc[0] == "0"
    # the K-value of result.json (write_response), with its bound: 8000 psi is not the next 1000 psi step
    assert result["k_value"]["bound"] == "at_least" and result["k_value_psi"] == 4000
    assert answer["K-value psi"].iloc[0] == "≥ 4000"
    assert f"{LOWER_BOUND} {LOWER_BOUND_NOTE}" in md and LOWER_BOUND_NOTE == (
        "fines are a lower bound (breakage.max_rounds reached)")
    assert "0.212 mm here" in md and "at most 10 % fines" in md
    assert "Crushing was off" not in md
    # a run has no case without crushing to compare with: one sentence says what it needs
    assert "needs a case with `breakage.enabled = false`" in md
    # the per-stage table carries the fines and the crushed grains
    per_stage = _md_tables(md)["Response per case and loading stage"]
    assert list(per_stage["crushed"]) == [str(v) for v in own["crushed_grains"]]
    assert list(per_stage["crushed total"]) == [str(v) for v in own["crushed_grains_total"]]
    assert list(per_stage["fines %"]) == ["0", "20.3 †"]
    # the numbers in summary.csv, as mass fractions
    summary = pd.read_csv(rep.tables["summary"])
    assert summary["fines_fraction_8000psi_mean"].iloc[0] == pytest.approx(own["fines_fraction"].iloc[1], rel=1e-12)
    assert summary["k_value_psi"].iloc[0] == 4000 and summary["k_value_bound"].iloc[0] == "at_least"
    # the cost table keeps its look; the K-value is a column of cost.csv as of cases.csv
    cost = pd.read_csv(rep.tables["cost"])
    assert cost["k_value_psi"].iloc[0] == 4000 and cost["k_value_bound"].iloc[0] == "at_least"


def test_run_report_fines_figure(run_dir):
    rep = write_report(run_dir, paraview=False)
    fig = run_dir / "report" / "figures" / "fines_fraction_vs_stress.png"
    assert fig in rep.figures
    assert sorted(p.name for p in rep.figures) == sorted(STANDARD_FIGURES + [fig.name])
    _check_png(fig)
    md = rep.markdown.read_text()
    assert "](figures/fines_fraction_vs_stress.png)" in md
    assert md.index("fines_fraction_vs_stress.png") < md.index("stress_vs_time.png")   # beside the others
    page = rep.html.read_text()
    imgs = re.findall(r'<img src="data:image/png;base64,([^"]+)"', page)
    assert len(imgs) == len(rep.figures)
    assert base64.b64decode(imgs[[p.name for p in rep.figures].index(fig.name)]) == fig.read_bytes()
    assert "<td>≥ 4000</td>" in page and "<td>20.3 †</td>" in page


def test_run_without_breakage_has_no_fines(tmp_path):
    src = FIXTURE / "study" / "cases" / PLAIN_RUN
    run = _with_parquet(shutil.copytree(src, tmp_path / "plain"))
    assert json.loads((run / "scene.json").read_text())["scene"].get("breakage", {}).get("enabled") is not True
    rep = write_report(run, paraview=False)
    md = rep.markdown.read_text()
    assert sorted(p.name for p in rep.figures) == STANDARD_FIGURES
    assert not (run / "report" / "figures" / "fines_fraction_vs_stress.png").exists()
    assert re.findall(r"^## (.+)$", md, flags=re.MULTILINE)[0] == (
        "The answer: porosity and conductivity at each closure stress")
    assert "fines" not in md.lower().replace("no fines", "") and "K-value" not in md and LOWER_BOUND not in md
    # it says that crushing was off, and what that makes of the conductivity (issue 27.7)
    assert "Crushing was off in this run" in md and "conductivity is an upper bound" in md
    cost = pd.read_csv(rep.tables["cost"])
    assert math.isnan(cost["k_value_psi"].iloc[0]) and cost["k_value_bound"].isna().all()


def test_collect_carries_the_k_value_and_the_breakage_columns(study_dir):
    from demdeck.products.response import COLUMNS as RESPONSE_COLUMNS

    # a case whose response table is from before breakage: collected as a run without it
    old = study_dir / "cases" / PLAIN_RUN / "response.parquet"
    pd.read_parquet(old).drop(columns=["fines_fraction", "crushed_grains", "crushed_grains_total"]).to_parquet(old)
    col = collect(study_dir)
    cases = col.cases.set_index("case_id")
    assert list(col.cases.columns[-2:]) == ["k_value_psi", "k_value_bound"]
    for cid, (proppant, crushing) in STUDY_CASES.items():
        result = json.loads((study_dir / "cases" / cid / "result.json").read_text())
        if crushing:
            assert cases.loc[cid, "k_value_psi"] == result["k_value_psi"]
            assert cases.loc[cid, "k_value_bound"] == result["k_value"]["bound"] == "at_least"
        else:
            assert "k_value" not in result
            assert math.isnan(cases.loc[cid, "k_value_psi"]) and pd.isna(cases.loc[cid, "k_value_bound"])
    assert cases.loc["2c877222b37d0ad1-liggghts", "k_value_psi"] == 4000
    assert cases.loc["d9b53dba169dc502-liggghts", "k_value_psi"] == 8000
    on_disk = pd.read_csv(col.cases_csv).set_index("case_id")
    assert on_disk.loc["d9b53dba169dc502-liggghts", "k_value_bound"] == "at_least"
    assert pd.isna(on_disk.loc[PLAIN_RUN, "k_value_bound"]) and math.isnan(on_disk.loc[PLAIN_RUN, "k_value_psi"])

    resp = pd.read_parquet(col.response_parquet)
    assert set(RESPONSE_COLUMNS) <= set(resp.columns)
    for cid, (_, crushing) in STUDY_CASES.items():
        mine = resp[resp["case_id"] == cid]
        own = pd.read_csv(study_dir / "cases" / cid / "response.csv")
        assert len(mine) == len(own) == 2
        if crushing:
            pd.testing.assert_series_equal(mine["fines_fraction"].reset_index(drop=True), own["fines_fraction"],
                                           check_names=False)
            assert list(mine["crushed_grains_total"]) == list(own["crushed_grains_total"])
            assert mine["crushed_grains_total"].iloc[-1] > 0
        else:
            assert mine["fines_fraction"].isna().all()
            assert (mine["crushed_grains"] == 0).all() and (mine["crushed_grains_total"] == 0).all()
    stats = pd.read_csv(col.stats_csv)
    assert {"fines_fraction", "crushed_grains", "crushed_grains_total"} <= set(stats["quantity"])


def test_study_report_with_and_without_crushing(study_dir):
    rep = write_report(study_dir, paraview=False)
    md = rep.markdown.read_text()
    names = sorted(p.name for p in rep.figures)
    assert names == sorted(STANDARD_FIGURES + ["fines_fraction_vs_stress.png",
                                               "conductivity_md_ft_crushing_vs_stress.png"])
    for p in rep.figures:
        if p.name in ("fines_fraction_vs_stress.png", "conductivity_md_ft_crushing_vs_stress.png"):
            _check_png(p)
    assert "needs a case with" not in md             # the study has its pairs
    assert "Crushing was off in 2 of the 4 answered cases" in md and "conductivity is an upper bound" in md
    answer = _answer(md)
    assert list(answer.columns[:3]) == ["proppant", "diameter mm", "breakage.enabled"]
    rows = {(r["proppant"], r["breakage.enabled"]): r for _, r in answer.iterrows()}
    assert set(rows) == {("silica_sand", "True"), ("silica_sand", "False"), ("ceramic", "True"), ("ceramic", "False")}
    for proppant in ("silica_sand", "ceramic"):
        off = rows[(proppant, "False")]
        assert off["fines % at 4000 psi"] == off["fines % at 8000 psi"] == off["K-value psi"] == ""
    assert rows[("silica_sand", "True")]["K-value psi"] == "≥ 4000"
    assert rows[("silica_sand", "True")]["fines % at 8000 psi"] == "20.3 †"
    assert rows[("ceramic", "True")]["K-value psi"] == "≥ 8000"
    assert rows[("ceramic", "True")]["fines % at 8000 psi"] == "0"        # its crush loop finished
    # the unsettled stage (silica sand without crushing at 8000 psi) is no answer, here as elsewhere
    assert rows[("silica_sand", "False")]["conductivity md·ft at 8000 psi"] == "unsettled"
    inp = _study_inputs(study_dir)
    crush = _crushing(inp)
    assert crush.cases == {c for c, (_, on) in STUDY_CASES.items() if on}
    assert crush.unfinished == {("2c877222b37d0ad1-liggghts", "load_8000psi")}
    pairs, keys = _crushing_pairs(inp.response, inp.params, crush)
    assert "breakage.enabled" not in keys and pairs["settled"].all()
    assert len(pairs) == 7          # 4 cases x 2 stages, less the unsettled one
    assert set(pairs.groupby("proppant")["crushing"].nunique()) == {2}


def test_study_without_a_case_without_crushing_says_what_it_needs(study_dir):
    data = json.loads((study_dir / "study.json").read_text())
    data["cases"] = [c for c in data["cases"] if STUDY_CASES[c["case_id"]][1]]
    data["axes"] = {"material.proppant": data["axes"]["material.proppant"]}
    for c in data["cases"]:
        del c["params"]["breakage.enabled"]
    (study_dir / "study.json").write_text(json.dumps(data))
    rep = write_report(study_dir, paraview=False)
    md = rep.markdown.read_text()
    assert "conductivity_md_ft_crushing_vs_stress.png" not in md
    assert "fines_fraction_vs_stress.png" in md
    assert len(re.findall("needs a case with `breakage.enabled = false`", md)) == 1


@pytest.mark.parametrize("stress, fines, text", [
    ([4000, 8000], [0.0, 0.2], "≥ 4000"),          # 8000 is not the next 1000 psi step
    ([4000, 5000], [0.05, 0.2], "4000"),           # exact: 5000 psi crushed past the limit
    ([4000, 5000], [0.15, 0.2], "< 4000"),         # even the first stress made more than 10 %
    ([4000, 5000], [0.01, 0.02], "≥ 5000"),
])
def test_k_value_cells(stress, fines, text):
    assert _k_text(k_value(stress, fines)) == text


def test_study_with_one_pair_names_the_case_without_one(study_dir):
    data = json.loads((study_dir / "study.json").read_text())
    data["cases"] = [c for c in data["cases"] if c["case_id"] != PLAIN_RUN]      # ceramic: crushing only
    (study_dir / "study.json").write_text(json.dumps(data))
    md = write_report(study_dir, paraview=False).markdown.read_text()
    assert "conductivity_md_ft_crushing_vs_stress.png" in md                     # the silica sand pair
    assert "Conductivity without crushing is in no figure for ceramic 0.4 mm: it needs a case with" in md


@pytest.mark.parametrize("value, name", [(True, "crushing"), ("True", "crushing"), (False, "no crushing"),
                                         ("False", "no crushing")])
def test_figure_lines_name_crushing_in_words(value, name):
    assert _line_label({"proppant": "ceramic", "breakage.enabled": value}, ["proppant", "breakage.enabled"]) \
        == f"ceramic, {name}"


def _kept_figures(monkeypatch, folder):
    """write_report's figures, kept open (pyplot.close does nothing) to read what they drew."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.close("all")
    monkeypatch.setattr(plt, "close", lambda *a, **k: None)
    write_report(folder, paraview=False)
    figs = [plt.figure(n) for n in plt.get_fignums()]
    monkeypatch.undo()
    return plt, figs


def test_one_colour_per_proppant_in_every_figure(study_dir, monkeypatch):
    """Issue 27.7: the crush report's colours mean one thing across its figures: a proppant has one
    colour in the response, fines, with/without crushing and stress-time figures (crushing or not is the
    line style)."""
    from matplotlib.colors import to_hex

    plt, figs = _kept_figures(monkeypatch, study_dir)
    seen: dict[str, set[str]] = {}
    try:
        assert len(figs) == 6
        for fig in figs:
            legend = fig.legends[0]
            handles = getattr(legend, "legend_handles", None) or legend.legendHandles
            for h, t in zip(handles, legend.get_texts()):
                proppant = t.get_text().split(",")[0]
                if proppant in ("silica_sand", "ceramic"):
                    seen.setdefault(proppant, set()).add(to_hex(h.get_color()))
    finally:
        plt.close("all")
    assert set(seen) == {"silica_sand", "ceramic"}
    assert all(len(c) == 1 for c in seen.values()), seen
    assert seen["silica_sand"] != seen["ceramic"]


def test_log_conductivity_axes_have_plain_number_ticks(study_dir, monkeypatch):
    """Issue 27.7: the log-scale conductivity axis is ticked in plain numbers (1000, 2000, 5000), not 10^3
    with unlabelled minor ticks."""
    plt, figs = _kept_figures(monkeypatch, study_dir)
    try:
        logs = [ax for fig in figs for ax in fig.axes if ax.get_yscale() == "log"]
        assert len(logs) >= 2
        for ax in logs:
            ax.figure.canvas.draw()
            lo, hi = ax.get_ylim()
            shown = [(t.get_position()[1], t.get_text()) for t in ax.get_yticklabels(which="both")
                     if t.get_text() and lo <= t.get_position()[1] <= hi]
            assert len(shown) >= 2, shown
            for y, text in shown:
                assert re.fullmatch(r"\d+(\.\d+)?", text), shown     # no 10^3, no mathtext
                assert float(text) == pytest.approx(y, rel=1e-9)
    finally:
        plt.close("all")


def test_a_crush_stage_still_crushing_is_no_answer_for_the_lab(study_dir):
    """lab.compare.stage_answers, the rule of the lab comparison and of the fit, leaves out a stage whose crush
    loop stopped at breakage.max_rounds still crushing (its fines a lower bound, no value to hold against the
    lab's or to fit), with the reason; the sweep's own tables keep it as an answer, marked a lower bound by the
    report (above)."""
    from demdeck.lab.compare import STILL_CRUSHING, stage_answers

    resp, left_out = stage_answers(study_dir)
    case, stage = "2c877222b37d0ad1-liggghts", "load_8000psi"
    row = resp[(resp["case_id"] == case) & (resp["stage"] == stage)]
    assert len(row) == 1 and bool(row["settled"].iloc[0]) and not bool(row["answer"].iloc[0])
    assert left_out[case] == ([stage], f"{stage}: {STILL_CRUSHING}")
    finished = resp[(resp["case_id"] == "d9b53dba169dc502-liggghts")]       # ceramic: its loops finished
    assert len(finished) == 2 and finished["answer"].all()
    collected = pd.read_csv(study_dir / "response.csv")
    assert collected.loc[(collected["case_id"] == case) & (collected["stage"] == stage), "answer"].iloc[0]
