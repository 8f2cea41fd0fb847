"""The study report: report.html is one self-contained file whose every figure renders in a real
headless browser (Debian's Chromium, which ``make test`` installs when it is missing) and which
fetches nothing; each figure is written as SVG and, with ``png``, as a 300 dpi PNG (none by
default); the evaluation's tables and
K curves, the truth, the failures and the pilot conditions appear when the data has them; the
report can be rebuilt from a finished study's files, keeping the evaluation's.

The report's data here is made up (series with known shapes), so the checks are about what the
report shows, not about a study's numbers (tests/test_study.py runs a real one).
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import re
import struct
import xml.etree.ElementTree as ElementTree
import zlib
from pathlib import Path

import numpy as np
import pytest
from browser import Browser, chromium_path

from histact.evaluation.compare import ComparisonRow, MusclePair, TrialSeries
from histact.evaluation.report import (
    CONDITIONS,
    EVALUATION_FILES,
    TrialForces,
    read_k_curves,
    read_results,
    subject_means,
    write_k_curves_csv,
    write_report,
)

PAIRS = {
    "heel_raise": ("MedGas", "med_gas"),
    "squat": ("TibAnt", "tib_ant"),
}


def _series(movement: str, subject: str = "S01", shift: float = 0.0) -> TrialSeries:
    paper, muscle = PAIRS.get(movement, PAIRS["squat"])
    time = np.linspace(0.0, 3.0, 301)
    pairs = tuple(
        MusclePair(paper, side, f"{muscle}_{side}", f"{side.upper()}_{paper}")
        for side in ("r", "l")
    )
    base = 0.3 + 0.25 * np.sin(2 * np.pi * (time / 3.0 + shift))[:, None] * np.ones((1, 2))
    return TrialSeries(
        subject,
        f"{movement}_01",
        time,
        pairs,
        base + 0.05,
        base,
        base - 1e-3 * np.sin(np.pi * time / 3.0)[:, None],
    )


def _rows() -> list[ComparisonRow]:
    rows = []
    for s, subject in enumerate(("S01", "S02", "S03")):
        for movement, (paper, muscle) in PAIRS.items():
            for side in ("r", "l"):
                a = 0.08 + 0.01 * s
                rows.append(
                    ComparisonRow(
                        subject,
                        f"{movement}_01",
                        movement,
                        paper,
                        side,
                        f"{muscle}_{side}",
                        f"{side.upper()}_{paper}",
                        301,
                        a,
                        a - 2e-4 * (s + 1),
                    )
                )
    return rows


class _Fit:  # what k_fit.KFit offers write_k_curves_csv
    def __init__(self, movement, muscle, minimum):
        self.movement, self.muscle = movement, muscle
        self.grid = np.concatenate(([0.0], np.logspace(-1, np.log10(300.0), 31)))
        self.rmse = 0.08 + 1e-4 * (np.log10(self.grid + 0.1) - np.log10(minimum)) ** 2
        self.rmse_band = np.vstack(
            [self.rmse - self.rmse[0] - 1e-5, self.rmse - self.rmse[0] + 1e-5]
        )


@pytest.fixture(scope="module")
def report_arguments(tmp_path_factory) -> dict:
    """What :func:`write_report` is given for a report with every kind of figure, the
    evaluation's tables, truth and a failure."""
    work = tmp_path_factory.mktemp("report")
    evaluation = work / "evaluation"
    evaluation.mkdir()
    (evaluation / "stats.csv").write_text(
        "movement,muscle,design,n_subjects,mean_diff,ci_low,ci_high,p_wilcoxon,p_ttest,p_holm,"
        "sign_agreement\nheel_raise,MedGas,leave-one-out,3,0.0004,0.0002,0.0006,0.25,0.01,"
        "0.02,0.91\n",
        encoding="utf-8",
    )
    (evaluation / "k_fit.csv").write_text(
        "movement,muscle,k_hat,ci_low,ci_high,k_regression,n,n_subjects,frames,rmse_at_0,"
        "rmse_at_k_hat,at_grid_end\nheel_raise,MedGas,9.8,7.1,13.0,10.2,18,3,5400,0.081,0.0805,"
        "False\n",
        encoding="utf-8",
    )
    (evaluation / "k_sensitivity.csv").write_text(
        "movement,muscle,so_cost,study_cost,k_hat,ci_low,ci_high,k_within,k_within_ci_low,"
        "k_within_ci_high,p_within,within_subjects,k_within_ratio\nheel_raise,MedGas,volume,"
        "volume,9.8,7.1,13.0,11.0,4.0,18.0,0.01,3,1.0\nheel_raise,MedGas,uniform,volume,6.5,"
        "3.0,9.0,7.7,1.0,14.0,0.04,3,0.7\n",
        encoding="utf-8",
    )
    write_k_curves_csv(
        evaluation / "k_curves.csv",
        [_Fit("heel_raise", "MedGas", 10.0), _Fit("heel_raise", "Sol", 20.0)],
    )
    examples = {m: _series(m) for m in PAIRS}
    examples.update({m: _series(m, "S08", shift=0.1 * i) for i, m in enumerate(CONDITIONS)})
    time = examples["squat"].time
    forces = {
        "squat": TrialForces(
            "S01",
            "squat_01",
            time,
            ("TibAnt_r", "TibAnt_l"),
            ("tib_ant_r", "tib_ant_l"),
            400 * examples["squat"].activation,
            -5 * np.ones((time.size, 2)),
            0.9 + 0.1 * examples["squat"].activation,
        )
    }
    return dict(
        rows=_rows(),
        examples=examples,
        forces=forces,
        failures=[
            {
                "subject": "S02",
                "trial": "squat_02",
                "stage": "ik",
                "error": "markers.trc: no marker LASI",
            }
        ],
        parameters={"name": "made-up", "so": {"emg_band": 0.1, "cost": "volume"}},
        notes=[
            "S02: scaled from static_01",
            "S01: scaled from static_01",
            "general note",
            "bounded to EMG ± 0.1 (Kosterina et al. 2013, section 2.3)",
        ],
        title="a made-up study",
        truth={
            "line": "truth history: seed 001 Eqs. 4-7; K_hist = 10 1/m, c = 1",
            "k_hist_per_muscle_1_per_m": {"med_gas_r": 10.0, "soleus_r": 10.0},
            "c": 1.0,
        },
        keep=evaluation,
        png=True,  # every file kind (the default, SVG only: test_svg_only_by_default)
    )


@pytest.fixture(scope="module")
def report(report_arguments, tmp_path_factory) -> Path:
    """The report of ``report_arguments``, its figures drawn by two processes."""
    directory = tmp_path_factory.mktemp("report") / "report"
    files = write_report(directory, **report_arguments, workers=2)
    assert "report.html" in files
    return directory


def test_figures_drawn_by_a_pool_are_those_drawn_alone(report, report_arguments, tmp_path):
    alone = tmp_path / "report"
    write_report(alone, **report_arguments, workers=1)
    names = sorted(p.name for p in (report / "figures").iterdir())
    assert len(names) >= 10 and names == sorted(p.name for p in (alone / "figures").iterdir())
    for name in names:
        assert (alone / "figures" / name).read_bytes() == (report / "figures" / name).read_bytes()
    html = (report / "report.html").read_text(encoding="utf-8")
    assert html == (alone / "report.html").read_text(encoding="utf-8")


def _png_dpi(path: Path) -> float:
    """The PNG's pHYs resolution in dots per inch (its pixels per metre × 0.0254)."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    position = 8
    while position < len(data):
        length, kind = struct.unpack(">I4s", data[position : position + 8])
        body = data[position + 8 : position + 8 + length]
        assert zlib.crc32(kind + body) == struct.unpack(">I", data[position + 8 + length :][:4])[0]
        if kind == b"pHYs":
            x, _, unit = struct.unpack(">IIB", body)
            assert unit == 1  # per metre
            return x * 0.0254
        position += 12 + length
    raise AssertionError(f"{path}: no pHYs chunk")


def test_every_figure_as_svg_and_300_dpi_png(report):
    names = {p.stem for p in (report / "figures").glob("*.svg")}
    assert names == {
        "activation_heel_raise",
        "activation_squat",
        "rmse_heel_raise",
        "rmse_squat",
        "force_squat",
        "conditions",
        "k_curves",
    }
    for name in names:
        ElementTree.parse(report / "figures" / f"{name}.svg")  # well-formed
        assert _png_dpi(report / "figures" / f"{name}.png") == pytest.approx(300, abs=0.1)
    svg = (report / "figures" / "rmse_heel_raise.svg").read_text(encoding="utf-8")
    # Axis labels with units, the paired differences' axis, no internal words.
    assert "RMSE (activation units, 0–1)" in svg
    assert "RMSE(EMG − A) − RMSE(EMG − A_mod) (1)" in svg
    activation = (report / "figures" / "activation_squat.svg").read_text(encoding="utf-8")
    assert "A_mod − A (1)" in activation and "time (s)" in activation
    force = (report / "figures" / "force_squat.svg").read_text(encoding="utf-8")
    assert "muscle force (N)" in force and "l / l_opt (1)" in force


def test_html_holds_the_tables_truth_failures_and_nothing_internal(report):
    text = (report / "report.html").read_text(encoding="utf-8")
    assert not re.search(r"<(img|script|link|iframe|object|embed)\b", text)
    assert not re.search(r"\b(src|srcset)=", text)
    assert "url(http" not in text and "@import" not in text
    assert text.count("<svg") == len(list((report / "figures").glob("*.svg")))
    assert "no marker LASI" in text and "squat_02" in text  # the failure and its reason
    assert "Kosterina et al. 2013 Eqs. 4-7; K_hist = 10 1/m" in text  # the truth, cited
    assert "leave-one-out" in text and "9.8" in text  # stats.csv and k_fit.csv
    assert "other static-optimization costs" in text and "uniform" in text  # k_sensitivity
    assert "Kosterina et al. 2013" in text
    for word in ("seed 00", "section 2.", "issue "):
        assert word not in text
    # Notes by subject, general ones first.
    assert text.index("general note") < text.index("S01: scaled") < text.index("S02: scaled")
    for name in EVALUATION_FILES:
        if name != "evaluation.csv" and name != "evaluation.md":
            assert (report / name).is_file(), name
    assert "@media print" in text


def test_csv_files_beside_it(report):
    rows = read_results(report / "results.csv")
    assert len(rows) == 12
    assert rows[0].delta == pytest.approx(2e-4)
    subjects = (report / "subjects.csv").read_text(encoding="utf-8").splitlines()
    means = subject_means(rows)
    assert len(subjects) == 1 + len(means) == 1 + 3 * 2
    assert [m.delta for m in means if m.movement == "squat"] == pytest.approx([2e-4, 4e-4, 6e-4])
    curves = read_k_curves(report / "k_curves.csv")
    assert [c.muscle for c in curves] == ["MedGas", "Sol"]
    assert float(curves[0].k[np.argmin(curves[0].rmse)]) == pytest.approx(10.0, rel=0.3)
    failed = (report / "failed.csv").read_text(encoding="utf-8")
    assert "no marker LASI" in failed


def test_report_renders_in_a_headless_browser(report, tmp_path):
    """Chromium opens report.html: every figure is drawn (a box of its size, with marks in
    it), nothing outside the file is requested, the print layout keeps every figure; a
    screenshot is saved in the test's temporary directory."""
    executable = chromium_path()
    if executable is None:
        pytest.skip(
            "Chromium is not installed: `make test` installs Debian's chromium with "
            "apt-get; it could not be installed here"
        )
    url = (report / "report.html").resolve().as_uri()
    with Browser(executable) as browser:
        requests = browser.open(url)
        figures = browser.evaluate(
            "Array.from(document.querySelectorAll('figure')).map(f => {"
            "  const s = f.querySelector('svg'); const r = s.getBoundingClientRect();"
            "  const marks = s.querySelectorAll('path, use, text').length;"
            "  let drawn = 0; for (const p of s.querySelectorAll('path')) {"
            "    const b = p.getBBox(); if (b.width > 0 || b.height > 0) drawn++; }"
            "  return {name: f.dataset.figure, width: r.width, height: r.height,"
            "          marks: marks, drawn: drawn}; })"
        )
        resources = browser.evaluate("performance.getEntriesByType('resource').map(e => e.name)")
        shot = browser.screenshot(tmp_path / "report.png")
        browser.page("Emulation.setEmulatedMedia", {"media": "print"})
        printed = browser.evaluate(
            "Array.from(document.querySelectorAll('figure svg'))"
            ".filter(s => s.getBoundingClientRect().height > 0).length"
        )
    assert requests == [url], requests  # the document itself, nothing else
    assert resources == []
    names = {p.stem for p in (report / "figures").glob("*.svg")}
    assert {f["name"] for f in figures} == names
    for figure in figures:
        assert figure["width"] > 300 and figure["height"] > 150, figure
        assert figure["marks"] > 20 and figure["drawn"] > 10, figure
    assert printed == len(names)
    assert shot.stat().st_size > 50_000
    print(f"screenshot: {shot}")


def test_refresh_keeps_the_evaluation(report, tmp_path):
    """A finished study's report rebuilt from study.json and its files (histact report DIR)
    keeps stats.csv, k_fit.csv and k_curves.csv and still shows them."""
    study = tmp_path / "study"
    (study / "report").mkdir(parents=True)
    for name in ("results.csv", "failed.csv", "stats.csv", "k_fit.csv", "k_curves.csv"):
        (study / "report" / name).write_bytes((report / name).read_bytes())
    record = {
        "config": {"name": "made-up"},
        "trials": [],
        "subjects": {"S01": {"notes": ["a note"]}},  # an older study.json: no report notes
        "subjects_source": {"truth": {"line": "plain law"}},
    }
    (study / "study.json").write_text(json.dumps(record), encoding="utf-8")
    from histact.cli import main

    assert main(["report", str(study), "--png"]) == 0
    assert main(["report", str(tmp_path / "nothing")]) == 2
    files = tuple(
        str(p.relative_to(study / "report")) for p in (study / "report").rglob("*") if p.is_file()
    )
    assert {
        "stats.csv",
        "k_fit.csv",
        "k_curves.csv",
        "report.html",
        "figures/k_curves.svg",
        "figures/rmse_squat.png",
    } <= set(files)
    text = (study / "report" / "report.html").read_text(encoding="utf-8")
    assert "plain law" in text and "leave-one-out" in text and "S01: a note" in text
    assert not math.isnan(read_results(study / "report" / "results.csv")[0].rmse_A)


def test_svg_only_by_default(report_arguments, tmp_path, monkeypatch):
    """Without ``png`` (``[report] png``'s default) every figure is an SVG and nothing else:
    no PNG file, no PNG link in report.html, report.md showing the SVGs, no PNG hash in
    figures.json. Asking for PNGs later draws each figure again, with the same SVG bytes;
    dropping them again links the SVGs in (nothing drawn) and removes the PNGs."""
    from histact.evaluation import report as module

    drawn: list[str] = []
    draw = module._draw
    monkeypatch.setattr(module, "_draw", lambda task: (drawn.append(task[3]), draw(task))[1])
    arguments = dict(report_arguments, keep=None, png=False)
    directory = tmp_path / "report"
    write_report(directory, **arguments)
    names = sorted(p.name for p in (directory / "figures").iterdir())
    assert len(drawn) == 6 and len(names) == 7 and "figures.json" in names
    assert all(name.endswith(".svg") for name in names if name != "figures.json")
    html = (directory / "report.html").read_text(encoding="utf-8")
    assert ".png" not in html and html.count('.svg">SVG</a>.</figcaption>') == 6
    markdown = (directory / "report.md").read_text(encoding="utf-8")
    assert markdown.count("(figures/") == markdown.count(".svg)") == 6
    keys = json.loads((directory / "figures" / "figures.json").read_text(encoding="utf-8"))
    assert all(entry["png"] is None and len(entry["svg"]) == 64 for entry in keys.values())
    svgs = {n: (directory / "figures" / n).read_bytes() for n in names if n.endswith(".svg")}

    drawn.clear()
    write_report(directory, **dict(arguments, png=True))
    assert len(drawn) == 6
    for name, data in svgs.items():
        assert (directory / "figures" / name).read_bytes() == data
        png = directory / "figures" / name.replace(".svg", ".png")
        assert _png_dpi(png) == pytest.approx(300, abs=0.1)
    assert (directory / "report.html").read_text(encoding="utf-8").count("PNG, 300 dpi") == 6

    drawn.clear()
    write_report(directory, **arguments)
    assert drawn == [] and not list((directory / "figures").glob("*.png"))
    for name, data in svgs.items():
        assert (directory / "figures" / name).read_bytes() == data
    assert (directory / "report.html").read_text(encoding="utf-8") == html


def test_a_figure_is_drawn_again_only_when_its_data_or_files_changed(
    report_arguments, tmp_path, monkeypatch
):
    """figures/figures.json keys every figure by its data: a report rebuilt from the same data
    links the figures in and draws none; a changed series redraws its figure only; a wrong key
    or a changed file redraws that figure; the HTML shows the figures either way."""
    import dataclasses

    from histact.evaluation import report as module

    drawn: list[str] = []
    draw = module._draw
    monkeypatch.setattr(module, "_draw", lambda task: (drawn.append(task[3]), draw(task))[1])
    arguments = dict(report_arguments, keep=None)  # no K curves: six figures
    directory = tmp_path / "report"
    write_report(directory, **arguments)
    first = {p.name: p.read_bytes() for p in (directory / "figures").iterdir()}
    html = (directory / "report.html").read_text(encoding="utf-8")
    assert len(drawn) == 6 and len(first) == 13  # SVG and PNG each, and figures.json

    drawn.clear()
    write_report(directory, **arguments)
    assert drawn == []
    assert {p.name: p.read_bytes() for p in (directory / "figures").iterdir()} == first
    assert (directory / "report.html").read_text(encoding="utf-8") == html

    squat = arguments["examples"]["squat"]
    changed = dataclasses.replace(squat, activation_mod=squat.activation_mod + 1e-3)
    keys = json.loads((directory / "figures" / "figures.json").read_text(encoding="utf-8"))
    keys["rmse_squat"]["key"] = "0" * 64  # a wrong key
    (directory / "figures" / "figures.json").write_text(json.dumps(keys), encoding="utf-8")
    png = directory / "figures" / "rmse_heel_raise.png"
    png.write_bytes(png.read_bytes()[:-10])  # a file cut short
    drawn.clear()
    write_report(directory, **dict(arguments, examples={**arguments["examples"], "squat": changed}))
    assert sorted(drawn) == ["activation_squat", "rmse_heel_raise", "rmse_squat"]
    assert png.read_bytes() == first["rmse_heel_raise.png"]  # drawn again: the same bytes
    assert (directory / "figures" / "activation_squat.svg").read_bytes() != first[
        "activation_squat.svg"
    ]
    text = (directory / "report.html").read_text(encoding="utf-8")
    assert text.count("<svg ") == html.count("<svg ") == 6
    assert 'aria-label="squat, S01 squat_01' in text


@pytest.mark.parametrize("kind", ["rmse", "activation", "k_curves"])
def test_the_figures_are_those_matplotlib_draws(report_arguments, tmp_path, kind):
    """save_figure computes each axis's ticks once per state, checks the report's grid layout
    (nothing to widen here: drawn once), and draws the PNG with no layout engine (no extra
    dry draw), packed at zlib level 1 as RGB: the same SVG as matplotlib's own savefig, and
    the same pixels as with its placeholder engine and its default compression (a figure of
    two panels, one of four sharing x, and the K curves: one panel per movement, ticks at 0
    and the decades)."""
    import io

    import matplotlib

    from histact.evaluation import report as module

    means = subject_means(report_arguments["rows"])
    series = report_arguments["examples"]["squat"]
    curves = read_k_curves(report_arguments["keep"] / "k_curves.csv")

    def make():
        if kind == "rmse":
            return module.rmse_figure(means, "squat")
        if kind == "k_curves":
            return module.k_curves_figure(curves, 10.0)
        return module.activation_figure(series, "squat")

    with module._style():
        module.save_figure(make(), tmp_path, kind, "caption")
        figure = make()
        svg = io.StringIO()
        with matplotlib.rc_context({"svg.hashsalt": kind, "svg.fonttype": "none"}):
            figure.savefig(svg, format="svg", metadata={"Date": None})
        figure.set_layout_engine("none")
        figure.savefig(tmp_path / "old.png", dpi=300, metadata={"Software": None})
    assert len(figure.axes) == {"rmse": 2, "activation": 4, "k_curves": 1}[kind]
    if kind == "k_curves":  # plain ticks at 0 and the decades up to the grid's end, no minor
        axis = figure.axes[0].xaxis
        k_max = max(float(c.k.max()) for c in curves)
        decades = [0.0] + [10.0**p for p in range(-1, int(np.log10(k_max)) + 1)]
        np.testing.assert_allclose(axis.get_ticklocs(), decades)
        assert [t.get_text() for t in axis.get_ticklabels()] == [f"{d:g}" for d in decades]
        assert len(axis.get_minorticklocs()) == 0
    assert (tmp_path / f"{kind}.svg").read_text(encoding="utf-8") == svg.getvalue()
    from PIL import Image

    new, old = Image.open(tmp_path / f"{kind}.png"), Image.open(tmp_path / "old.png")
    assert new.size == old.size and new.info["dpi"] == pytest.approx(old.info["dpi"])
    # the same pixels, less packed, stored as RGB: matplotlib's alpha is 255 everywhere
    assert new.mode == "RGB" and old.mode == "RGBA" and "Software" not in new.info
    rgba = np.asarray(old)
    assert np.all(rgba[..., 3] == 255) and np.array_equal(np.asarray(new), rgba[..., :3])


def test_a_figure_grid_widens_where_its_texts_need_room(report_arguments, tmp_path):
    """The report's grid layout measures nothing to place the axes; where a drawing's text
    would leave the figure or run into other axes (the tick labels of forces near a million newtons,
    a title longer than its column), save_figure widens that margin or gap and draws again,
    until nothing needs room: the widened figure's own check finds nothing more."""
    from histact.evaluation import report as module

    forces = report_arguments["forces"]["squat"]
    long = "tibialis anterior of the right side, with a very long model name"  # 4 in at 8 pt
    wide = dataclasses.replace(forces, force=forces.force * 2000 + 1e5, labels=(long, "TA l"))
    with module._style():
        figure = module.force_figure(wide, "squat")
        grid = figure._histact_grid
        margins, column_gap = dict(grid.margins), grid.column_gap
        module.save_figure(figure, tmp_path, "force", "caption", png=False)
        assert grid.margins["left"] > margins["left"]  # the force tick labels
        assert grid.column_gap > column_gap + 0.2  # the left column's title
        outcome = {"changed": True}
        with module._widened_in_draw(figure, outcome):
            figure.savefig(io.StringIO(), format="svg")
        assert outcome == {"changed": False}
        plain = module.force_figure(forces, "squat")
        module.save_figure(plain, tmp_path, "plain", "caption", png=False)
        assert plain._histact_grid.margins == module.MARGINS  # the usual figure: as laid out


def test_a_figure_pool_draws_the_costly_figures_first():
    """The RMSE bar charts (the cheapest figures) go to a pool last, the others in their
    order: the pool's processes end about together."""
    from histact.evaluation import report as module

    tasks = [(module.activation_figure, "a"), (module.rmse_figure, "b"),
             (module.force_figure, "c"), (module.rmse_figure, "d"),
             (module.conditions_figure, "e")]  # fmt: skip
    assert [t[1] for t in module._costly_first(tasks)] == ["a", "c", "e", "b", "d"]


@pytest.mark.parametrize(
    ("summary_design", "stats_designs", "expected"),
    [
        ("paper", ["leave-one-out", "leave-one-out+within-cycle"], "The statistics below"),
        ("paper", ["paper", "paper+within-cycle"], "No evaluation under another design"),
        ("paper", None, "No evaluation under another design"),
        ("", ["leave-one-out"], None),
    ],
)
def test_the_summary_names_its_design_and_what_tests_it(summary_design, stats_designs, expected):
    """The Summary's note: there where its rows are design 'paper', naming the statistics as
    the test only where they hold a design other than 'paper'."""
    import math

    from histact.evaluation.compare import SummaryRow
    from histact.evaluation.report import PAPER_SUMMARY_NOTE, _Content

    nan = math.nan
    summary = [SummaryRow("squat", "TibAnt", "both", 2, nan, nan, nan, nan, nan, nan, 1,
                          design=summary_design)]  # fmt: skip
    evaluation = {}
    if stats_designs is not None:
        columns = ("movement", "muscle", "design")
        evaluation["stats.csv"] = (columns, [("squat", "TibAnt", d) for d in stats_designs])
    content = _Content("t", [], summary, [], {}, [], {}, None, [], [], evaluation)
    note = content.design_note()
    if expected is None:
        assert note == ""
    else:
        assert note.startswith(PAPER_SUMMARY_NOTE) and expected in note
