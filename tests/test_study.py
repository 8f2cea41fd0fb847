"""``histact study``: one synthetic subject (trials shortened to 2 s) through import, EMG,
scale, IK, ID, SO, history and compare to a report; a corrupted C3D fails alone; the config
file; the report written all or none; scaling from the static trial (static_01), and from a
movement's quiet standing when there is none. Incremental and interrupted runs (issues 11,
16): a study killed during a trial's static optimization and resumed, a rerun with nothing
changed, K_hist changed, a trial failing at a stage; Dask on a LocalCluster of two worker
processes, with the process pool's results.

Checks that do not trust the code under test: the RMSEs in results.csv are recomputed here
from the OpenSim files the study wrote (numpy interpolation of emg.sto onto activation.sto's
times); RMSE(EMG − A) cannot exceed the EMG band SO was held to; the scaled model, motion,
activations and loads open in OpenSim 4.6.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from histact.cli import main
from histact.errors import HistactError
from histact.study import (
    DEFAULT_CONFIG,
    StudyConfig,
    SubjectSpec,
    config_from_dict,
    prepare_subject,
    read_config,
    run_study,
)
from histact.subjects.settings import SubjectsSettings
from histact.subjects.synthetic import Timing, generate_subjects

# Short trials (about 2 s) so that a study of one subject runs in seconds.
_MVIC = Timing(0.3, 0.3, 0.4, 0.3, 0.3, 1, 0.3)
SHORT_TIMING = {
    "heel_raise_01": Timing(0.5, 0.6, 0.0, 0.6, 0.3, 1, 0.3),
    "squat_01": Timing(0.5, 0.7, 0.0, 0.7, 0.3, 1, 0.3),
    "mvic_plantarflexion": _MVIC,
    "mvic_dorsiflexion": _MVIC,
    "mvic_knee_extension": _MVIC,
}  # static_01 as generated: 2 s of standing
BAND = 0.10
LOO = "leave-one-out"


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    """``<folder>/S01/<trial>.c3d`` for every movement, plus ``heel_raise_02.c3d``: a copy of
    the heel raise truncated to 3000 bytes (a corrupted file)."""
    folder = tmp_path_factory.mktemp("session") / "raw"
    settings = SubjectsSettings(subjects=1, seed=0, workers=1)
    generate_subjects(folder, settings, trials=("static_01", *SHORT_TIMING), timings=SHORT_TIMING)
    good = (folder / "S01" / "heel_raise_01.c3d").read_bytes()
    (folder / "S01" / "heel_raise_02.c3d").write_bytes(good[:3000])
    return folder


def _config_file(
    path: Path,
    session: Path,
    movements,
    executor="thread",
    static=None,
    workers=2,
    design="none",
    figures=False,
) -> Path:
    """A study of ``session``; ``design``: the evaluation after the trials (none: skipped, as
    most tests do not look at it); ``figures``: the report's figures (most tests do not look
    at them either)."""
    static = static or ["heel_raise_01", "squat_01"]
    path.write_text(
        "\n".join(
            [
                'name = "short"',
                "[subjects]",
                'source = "folder"',
                f"folder = {json.dumps(str(session))}",
                "[trials]",
                f"movements = {json.dumps(movements)}",
                "[scale]",
                f"static_trials = {json.dumps(static)}",
                "time_range = [0.0, 0.4]  # the short trials stand still for 0.5 s",
                "[id]",
                "lowpass_hz = 6.0",
                "[so]",
                'cost = "volume"',
                f"emg_band = {BAND}",
                "[compare]",
                f'design = "{design}"',
                "[report]",
                f"figures = {str(figures).lower()}",
                "[run]",
                f'executor = "{executor}"',
                f"workers = {workers}",
            ]
        )
        + "\n",
        encoding="utf-8",
    )
    return path


@pytest.fixture(scope="module")
def study(session, tmp_path_factory):
    """The study run once through the CLI: two good trials and the corrupted one, evaluated
    under leave-one-out (the report rebuilt after the evaluation)."""
    work = tmp_path_factory.mktemp("study")
    config = _config_file(
        work / "study.toml",
        session,
        ["heel_raise_01", "squat_01", "heel_raise_02"],
        design=LOO,
        figures=True,
    )
    out = work / "out"
    code = main(["study", str(config), "--out", str(out)])
    return code, out


def _read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


#: The elements of an OpenSim setup that name an input file.
_SETUP_INPUTS = re.compile(
    r"<(model_file|marker_file|coordinates_file|coordinate_file|external_loads_file|"
    r"force_set_files|datafile)>([^<]*)</\1>"
)


def test_a_trials_opensim_setups_name_their_files_from_where_they_are(study):
    """The setups a trial's stages write in its staging folder are moved with it: every file
    they name (the subject's scaled model outside the trial's folder included) is there,
    relative to the setup's own folder, as OpenSim reads it."""
    _, out = study
    trial = out / "S01" / "heel_raise_01"
    setups = [trial / "ik_setup.xml", trial / "id_setup.xml", trial / "id_loads.xml",
              trial / "so" / "so_setup.xml", trial / "so" / "so_loads.xml"]  # fmt: skip
    named = {}
    for setup in setups:
        for tag, names in _SETUP_INPUTS.findall(setup.read_text(encoding="utf-8")):
            for name in names.split():
                if name == "Unassigned":  # OpenSim's "none"
                    continue
                named[(setup.relative_to(trial).as_posix(), tag)] = (setup.parent / name).resolve()
    assert {k: p.exists() for k, p in named.items()} == dict.fromkeys(named, True)
    model = (out / "S01" / "model" / "S01.osim").resolve()
    assert named[("ik_setup.xml", "model_file")] == model
    assert named[("so/so_setup.xml", "model_file")] == model
    assert named[("so/so_setup.xml", "coordinates_file")] == (trial / "ik.mot").resolve()


def test_study_runs_end_to_end_and_records_the_corrupted_trial(study):
    code, out = study
    record = json.loads((out / "study.json").read_text(encoding="utf-8"))
    status = {t["trial"]: t for t in record["trials"]}
    assert status["heel_raise_01"]["status"] == "ok", status["heel_raise_01"].get("error")
    assert status["squat_01"]["status"] == "ok", status["squat_01"].get("error")
    assert code == 0  # some trials succeeded: failures are warnings
    failed = status["heel_raise_02"]
    assert failed["status"] == "failed" and failed["stage"] == "import"
    assert "heel_raise_02.c3d" in failed["error"] and "C3D" in failed["error"]
    assert record["counts"] == {"trials": 3, "succeeded": 2, "failed": 1}
    # Every parameter is recorded, defaults included.
    config = record["config"]
    assert config["so"]["cost"] == "volume" and config["so"]["emg_band"] == BAND
    assert config["so"]["exponent"] == 2.0 and config["emg"]["cutoff_hz"] == 3.0  # defaults
    assert config["history"]["resolved_params"]["K_hist"] == 10.0
    assert config["scale"]["time_range"] == [0.0, 0.4]
    # The EMG normalization went on without the corrupted trial, and says so.
    assert any("heel_raise_02" in note for note in record["subjects"]["S01"]["notes"])

    report = out / "report"
    for name in ("report.html", "results.csv", "summary.csv", "failed.csv", "report.md"):
        assert (report / name).is_file(), name
    page = (report / "report.html").read_text(encoding="utf-8")
    for movement in ("heel_raise", "squat"):
        for kind in ("activation", "rmse", "force"):  # from the trials' files
            figure = report / "figures" / f"{kind}_{movement}.svg"
            assert b"<svg" in figure.read_bytes()[:1000]
            assert f'data-figure="{kind}_{movement}"' in page
    assert not list((report / "figures").glob("*.png"))  # [report] png = false: SVG only
    # [history] fit = true by default: the K fit, its curves drawn by the report, linked from
    # evaluation.md.
    assert (report / "k_fit.csv").is_file() and (report / "figures" / "k_curves.svg").is_file()
    assert "![RMSE vs K](figures/k_curves.svg)" in (report / "evaluation.md").read_text()
    assert "heel_raise_02" in page and "S01" in page
    # The evaluation after the trials (compare.design) is in the report rebuilt after it.
    assert "error" not in record["evaluation"], record["evaluation"]
    assert {"stats.csv", "evaluation.csv"} <= set(record["report"]["files"])
    assert "Statistics over subjects" in page and "leave-one-out" in page
    failed_rows = _read_csv(report / "failed.csv")
    assert [(r["trial"], r["stage"]) for r in failed_rows] == [("heel_raise_02", "import")]
    text = (report / "report.md").read_text(encoding="utf-8")
    assert "heel_raise_02" in text and "## Parameters" in text
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no staging left

    results = _read_csv(report / "results.csv")
    pairs = {(r["trial"], r["muscle"], r["side"]) for r in results}
    compared = {"heel_raise_01": ("MedGas", "Sol"), "squat_01": ("TibAnt", "RecFem")}
    assert pairs == {
        (trial, muscle, side)
        for trial, muscles in compared.items()
        for muscle in muscles
        for side in ("r", "l")
    }
    for row in results:
        assert math.isfinite(float(row["rmse_A"])) and math.isfinite(float(row["rmse_Amod"]))
    summary = _read_csv(report / "summary.csv")
    both = [s for s in summary if s["side"] == "both"]
    assert {(s["movement"], s["muscle"]) for s in both} == {
        ("heel_raise", "MedGas"),
        ("heel_raise", "Sol"),
        ("squat", "TibAnt"),
        ("squat", "RecFem"),
    }
    for s in both:
        assert int(s["n"]) == 2 and math.isfinite(float(s["rmse_Amod_std"]))


def test_the_study_report_renders_in_a_headless_browser(study, tmp_path):
    """The real study's report.html in Chromium: its activation, RMSE and force figures drawn,
    nothing requested but the file (tests/test_report.py checks the report's other parts)."""
    from browser import Browser, chromium_path

    if chromium_path() is None:
        pytest.skip("Chromium is not installed (make test installs Debian's chromium)")
    page = study[1] / "report" / "report.html"
    with Browser(chromium_path()) as browser:
        requests = browser.open(page.resolve().as_uri())
        drawn = browser.evaluate(
            "Array.from(document.querySelectorAll('figure')).map(f => [f.dataset.figure,"
            " f.querySelector('svg').getBoundingClientRect().height,"
            " f.querySelectorAll('svg path').length])"
        )
        browser.screenshot(tmp_path / "study_report.png")
    assert requests == [page.resolve().as_uri()]
    names = {name for name, _, _ in drawn}
    assert {
        f"{k}_{m}" for k in ("activation", "rmse", "force") for m in ("heel_raise", "squat")
    } <= names
    assert names == {p.stem for p in (study[1] / "report" / "figures").glob("*.svg")}
    assert all(height > 150 and paths > 20 for _, height, paths in drawn), drawn


def test_rmse_recomputed_from_the_written_files(study):
    """results.csv against an independent computation from emg.sto, so/activation.sto and
    history/activation_mod.sto; and RMSE(EMG − A) within the EMG band of SO."""
    from histact.io.sto import read_sto

    _, out = study
    results = _read_csv(out / "report" / "results.csv")
    for row in results:
        trial = out / row["subject"] / row["trial"]
        emg = read_sto(trial / "emg.sto")
        activation = read_sto(trial / "so" / "activation.sto")
        modified = read_sto(trial / "history" / "activation_mod.sto")
        e = np.interp(activation.time, emg.time, emg.column(row["emg_channel"]))
        a = activation.column(row["model_muscle"])
        a_mod = modified.column(row["model_muscle"])
        assert float(row["rmse_A"]) == pytest.approx(np.sqrt(np.mean((e - a) ** 2)), rel=1e-9)
        assert float(row["rmse_Amod"]) == pytest.approx(
            np.sqrt(np.mean((e - a_mod) ** 2)), rel=1e-9
        )
        # SO held A within [e − band, e + band] ∩ [0, 1] at every frame (files print ~1e-8).
        assert np.max(np.abs(a - e)) <= BAND + 1e-6
        assert 0.0 <= float(row["rmse_A"]) <= BAND + 1e-6
        assert np.all((a_mod >= 0.0) & (a_mod <= 1.0))
        assert int(row["frames"]) == activation.time.size


def test_outputs_open_in_opensim(study):
    import opensim as osim

    osim.Logger.setLevelString("error")
    _, out = study
    model = osim.Model(str(out / "S01" / "model" / "S01.osim"))
    model.initSystem()
    assert model.getMuscles().getSize() == 54
    trial = out / "S01" / "squat_01"
    frames = round(SHORT_TIMING["squat_01"].duration_s * 100)  # 100 Hz markers
    motion = osim.Storage(str(trial / "ik.mot"))
    assert motion.getSize() == frames and motion.isInDegrees()
    assert osim.Storage(str(trial / "so" / "activation.sto")).getSize() == frames
    loads = osim.ExternalLoads(str(trial / "id_loads.xml"), True)
    assert loads.getSize() >= 2
    assert {loads.get(i).get_applied_to_body() for i in range(loads.getSize())} <= {
        "calcn_r",
        "calcn_l",
    }


def test_exit_code_1_when_every_trial_fails(session, tmp_path, capsys):
    bad = ["heel_raise_02"]
    config = _config_file(tmp_path / "bad.toml", session, bad, executor="serial", static=bad)
    code = main(["study", str(config), "--out", str(tmp_path / "out")])
    assert code == 1
    assert "no trial succeeded" in capsys.readouterr().err
    failed = _read_csv(tmp_path / "out" / "report" / "failed.csv")
    assert [(r["trial"], r["stage"]) for r in failed] == [("heel_raise_02", "import")]


def test_default_config_file_states_the_defaults():
    """configs/study_default.toml spells out every key of every section; its values are the
    Settings' defaults except the paper's choices where a stage's default is OpenSim's."""
    import tomllib

    from histact.plugins.base import get_plugin

    text = tomllib.loads(DEFAULT_CONFIG.read_text(encoding="utf-8"))
    from_file = read_config(DEFAULT_CONFIG).record()
    defaults = StudyConfig().record()
    papers = {("id", "lowpass_hz"): 6.0, ("so", "cost"): "volume"}
    for section in defaults:
        if section in ("name", "config_file"):
            continue
        written, default = dict(from_file[section]), dict(defaults[section])
        spelled = set(text.get(section, {}))
        if section == "subjects":  # folder-only keys are shown commented out
            spelled |= {"folder", "mass_kg", "height_m"}
        assert spelled == set(default), section
        if section == "history":  # the file spells out K_hist = 10: the plug-in default
            resolve = get_plugin(default["plugin"]).resolve
            assert resolve(written.pop("params")) == resolve(default.pop("params"))
        for (where, key), value in papers.items():
            if where == section:
                assert written.pop(key) == value and default.pop(key) != value
        assert written == default, section


def test_config_errors_name_the_problem():
    with pytest.raises(HistactError, match=r"unknown key\(s\) in \[so\]: costs"):
        config_from_dict({"so": {"costs": "volume"}})
    with pytest.raises(HistactError, match=r"so\.emg_band must be a number"):
        config_from_dict({"so": {"emg_band": "ten"}})
    with pytest.raises(HistactError, match=r"unknown key\(s\) in \[emg\]: band"):
        config_from_dict({"emg": {"band": 0.1}})
    with pytest.raises(HistactError, match=r"run\.executor must be one of"):
        config_from_dict({"run": {"executor": "cloud"}})
    with pytest.raises(HistactError, match="unknown section"):
        config_from_dict({"models": {}})
    with pytest.raises(HistactError, match=r"scale\.time_ranges\.static_01 must be \[start, end\]"):
        config_from_dict({"scale": {"time_ranges": {"static_01": [1.8, 0.2]}}})
    with pytest.raises(HistactError, match=r"scale\.time_ranges\.static_01 must be \[start, end\]"):
        config_from_dict({"scale": {"time_ranges": {"static_01": [0.2]}}})
    whole = config_from_dict({"scale": {"time_ranges": {"static_01": []}}}).scale
    assert whole.window("static_01") is None and whole.window("squat_01") == (0.0, 0.8)


def test_report_is_written_all_or_none(tmp_path):
    from histact.evaluation.compare import ComparisonRow, MusclePair, TrialSeries, summarize
    from histact.evaluation.report import write_report

    rows = [ComparisonRow("S01", "heel_raise_01", "heel_raise", "Sol", "r", "soleus_r", "R_Sol",
                          3, 0.1, 0.05)]  # fmt: skip
    target = tmp_path / "report"
    files = write_report(target, rows=rows, summary=summarize(rows))
    assert "results.csv" in files and "figures/rmse_heel_raise.svg" in files
    before = (target / "results.csv").read_text(encoding="utf-8")
    # An example whose arrays do not match its time fails inside the figure: nothing changes.
    broken = TrialSeries(
        "S01",
        "heel_raise_01",
        np.arange(3.0),
        (MusclePair("Sol", "r", "soleus_r", "R_Sol"),),
        np.zeros((2, 1)),
        np.zeros((2, 1)),
        np.zeros((2, 1)),
    )
    with pytest.raises(ValueError):
        write_report(
            target, rows=rows[:0], summary=[], examples={"heel_raise": broken}, notes=["new"]
        )
    assert (target / "results.csv").read_text(encoding="utf-8") == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]
    shutil.rmtree(target)


def test_the_commands_write_what_the_study_writes(study, tmp_path):
    """histact ik, id and so on a trial's files give the study's files and provenance records,
    byte for byte (the study and the commands call the same stage run and write)."""
    _, out = study
    trial = out / "S01" / "heel_raise_01"
    model = out / "S01" / "model" / "S01.osim"
    mine = tmp_path / "commands"
    assert main(["ik", "--model", str(model), "--markers", str(trial / "markers.trc"),
                 "--out", str(mine / "ik.mot")]) == 0  # fmt: skip
    for name in ("ik.mot", "ik_marker_errors.sto", "ik.mot.json"):
        assert (mine / name).read_bytes() == (trial / name).read_bytes(), name
    common = ["--model", str(model), "--coordinates", str(trial / "ik.mot"),
              "--grf", str(trial / "grf.mot"), "--lowpass", "6"]  # fmt: skip
    assert main(["id", *common, "--out", str(mine / "id.sto")]) == 0
    for name in ("id.sto", "id.sto.json", "id_loads.xml", "id_loads.mot"):
        assert (mine / name).read_bytes() == (trial / name).read_bytes(), name
    so = ["so", *common, "--emg", str(trial / "emg.sto"), "--cost", "volume", "--emg-band",
          str(BAND), "--out", str(mine / "so")]  # fmt: skip
    assert main(so) == 0
    for name in ("activation.sto", "force.sto", "muscle_states.sto", "reserves.sto",
                 "so_report.json"):  # fmt: skip
        assert (mine / "so" / name).read_bytes() == (trial / "so" / name).read_bytes(), name
    record = json.loads((trial / "so" / "so_report.json").read_text(encoding="utf-8"))
    assert record["stage"] == "so" and record["settings"]["so"]["cost"] == "volume"
    assert record["inputs"]["emg"]["path"] == str((trial / "emg.sto").resolve())


def test_compare_command_reproduces_the_study_rows(study, tmp_path):
    _, out = study
    trial = out / "S01" / "squat_01"
    target = tmp_path / "compare.csv"
    code = main(
        ["compare", "--emg", str(trial / "emg.sto"), "--so", str(trial / "so"), "--history",
         str(trial / "history"), "--movement", "squat", "--out", str(target)]
    )  # fmt: skip
    assert code == 0
    got = {(r["muscle"], r["side"]): r for r in _read_csv(target)}
    expected = [r for r in _read_csv(out / "report" / "results.csv") if r["trial"] == "squat_01"]
    assert len(got) == len(expected) == 4
    for row in expected:
        mine = got[(row["muscle"], row["side"])]
        assert float(mine["rmse_A"]) == pytest.approx(float(row["rmse_A"]), rel=1e-12)
        assert float(mine["rmse_Amod"]) == pytest.approx(float(row["rmse_Amod"]), rel=1e-12)
    # A history directory from another trial has other times: refused, nothing written.
    other = out / "S01" / "heel_raise_01" / "history"
    code = main(
        ["compare", "--emg", str(trial / "emg.sto"), "--so", str(trial / "so"), "--history",
         str(other), "--movement", "squat", "--out", str(tmp_path / "bad.csv")]
    )  # fmt: skip
    assert code == 2 and not (tmp_path / "bad.csv").exists()


def test_find_subjects_takes_the_mass_from_truth_files_or_the_config(tmp_path):
    from histact.study import find_subjects

    (tmp_path / "S01").mkdir()
    (tmp_path / "S01" / "heel_raise_01.c3d").write_bytes(b"")
    truth = {"subject": {"mass_kg": 61.5, "height_m": 1.66}}
    (tmp_path / "S01" / "heel_raise_01.truth.json").write_text(json.dumps(truth))
    (tmp_path / "S02").mkdir()
    (tmp_path / "S02" / "squat_01.c3d").write_bytes(b"")
    (tmp_path / "S02" / "notes.txt").write_text("not a trial")
    (tmp_path / "empty").mkdir()
    config = config_from_dict({"subjects": {"source": "folder", "folder": str(tmp_path)}})
    first, second = find_subjects(tmp_path, config)
    assert (first.id, first.mass_kg, first.height_m) == ("S01", 61.5, 1.66)
    assert first.mass_source.endswith("heel_raise_01.truth.json")
    assert (second.id, second.mass_kg, list(second.trials)) == ("S02", None, ["squat_01"])
    config = config.replace("subjects", mass_kg={"S02": 70.0}, only=("S02",))
    (only,) = find_subjects(tmp_path, config)
    assert (only.id, only.mass_kg, only.mass_source) == ("S02", 70.0, "config")


def test_a_bad_model_stops_the_study_before_it_starts(session, tmp_path, capsys):
    config = _config_file(tmp_path / "study.toml", session, ["heel_raise_01"], executor="serial")
    text = config.read_text(encoding="utf-8") + '[model]\npath = "missing.osim"\n'
    config.write_text(text, encoding="utf-8")
    code = main(["study", str(config), "--out", str(tmp_path / "out")])
    assert code == 2
    assert "missing.osim" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_study_scales_from_the_static_trial(session, tmp_path):
    """With static_01 in the session (and first in scale.static_trials, the default), the model
    is scaled from it over scale.time_ranges.static_01 (default 0.2-1.8 s), recorded in
    study.json and the report; static_01 is not analysed nor part of the EMG normalization.
    OpenSim 4.6: the scaled model, in the placer's static pose, has its markers on the mean
    static_01 markers of that window (the marker placer moved them there) and the subject's
    mass."""
    import opensim as osim

    from histact.io.trc import read_trc

    osim.Logger.setLevelString("error")
    static = ["static_01", "heel_raise_01", "squat_01"]
    config = read_config(
        _config_file(tmp_path / "static.toml", session, ["heel_raise_01"], "serial", static)
    )
    assert config.scale.window("static_01") == (0.2, 1.8)  # the default: not in this file
    out = tmp_path / "out"
    result = run_study(config, out)
    assert [(t["trial"], t["status"]) for t in result.trials] == [("heel_raise_01", "ok")]
    subject = result.record["subjects"]["S01"]
    scale = subject["scale"]
    assert (scale["trial"], scale["kind"], scale["time_range_s"]) == (
        "static_01",
        "static trial",
        [0.2, 1.8],
    )
    assert scale["not_imported"] == [] and subject["static"]["static_01"]["status"] == "ok"
    note = "scaled from static_01 0.2–1.8 s (static trial)"
    assert any(n.startswith(note) for n in subject["notes"])
    assert note in (out / "report" / "report.md").read_text(encoding="utf-8")
    written = json.loads((out / "study.json").read_text(encoding="utf-8"))
    assert written["subjects"]["S01"]["scale"]["trial"] == "static_01"
    assert written["config"]["scale"]["time_ranges"] == {"static_01": [0.2, 1.8]}
    # Imported for scaling only: no EMG, no IK, not in the normalization, not compared.
    static_dir = out / "S01" / "static_01"
    assert (static_dir / "markers.trc").is_file()
    assert not (static_dir / "emg.sto").exists() and not (static_dir / "ik.mot").exists()
    emg = json.loads((out / "S01" / "emg.json").read_text(encoding="utf-8"))
    normalized = emg["parameters"]["normalized_over"]
    assert "static_01" not in normalized and "heel_raise_01" in normalized
    assert {r["trial"] for r in _read_csv(out / "report" / "results.csv")} == {"heel_raise_01"}
    record = json.loads((out / "S01" / "model" / "S01_scale.json").read_text(encoding="utf-8"))
    assert record["inputs"]["static"]["path"] == str((static_dir / "markers.trc").resolve())
    assert record["results"]["marker_placer"]["time_range"] == [0.2, 1.8]
    record = record["results"]

    # OpenSim: the placed markers coincide with the static trial's mean markers in the pose.
    markers = read_trc(static_dir / "markers.trc")
    inside = (markers.time >= 0.2) & (markers.time <= 1.8)
    mean = markers.positions[inside].mean(axis=0)
    model = osim.Model(str(out / "S01" / "model" / "S01.osim"))
    state = model.initSystem()
    assert model.getTotalMass(state) == pytest.approx(result.record["subjects"]["S01"]["mass_kg"])
    pose = record["marker_placer"]["static_pose"]
    coordinates = model.getCoordinateSet()
    for i in range(coordinates.getSize()):
        coordinate = coordinates.get(i)
        coordinate.setValue(state, pose[coordinate.getName()], False)
    model.realizePosition(state)
    marker_set = model.getMarkerSet()
    errors = []
    for label in record["marker_placer"]["moved_markers"]:
        location = marker_set.get(label).getLocationInGround(state)
        measured = mean[markers.labels.index(label)]
        errors.append(np.linalg.norm([location.get(k) - measured[k] for k in range(3)]))
    assert len(errors) == 22 and max(errors) < 1e-6


def test_scaling_falls_back_to_the_quiet_standing_of_a_movement(session, tmp_path):
    """A static_01 that does not import (here a truncated C3D) is noted and the model is
    scaled from heel_raise_01's quiet standing (scale.time_range) instead; the EMG
    normalization is the same as with a good static trial (which is not part of it)."""
    folder = session / "S01"
    config = read_config(_config_file(tmp_path / "c.toml", session, ["heel_raise_01"], "serial"))
    config = config.replace("scale", static_trials=("static_01", "heel_raise_01"))
    trials = {name: str(folder / f"{name}.c3d") for name in ("heel_raise_01", *config.trials.mvic)}
    sizes = json.loads((session / "subjects.json").read_text())["subjects"]["S01"]
    corrupted = dict(trials, static_01=str(folder / "heel_raise_02.c3d"))
    spec = SubjectSpec("S01", corrupted, sizes["mass_kg"], sizes["height_m"], "subjects.json")
    record = prepare_subject(spec, config, str(tmp_path / "bad"))
    assert record["model"] and record["trials"]["heel_raise_01"]["status"] == "ok"
    assert record["trials"]["static_01"]["stage"] == "import"
    assert record["scale"]["trial"] == "heel_raise_01"
    assert record["scale"]["time_range_s"] == [0.0, 0.4]
    assert record["scale"]["not_imported"] == ["static_01"]
    assert any(n.startswith("static trial static_01 failed at import") for n in record["notes"])
    note = "scaled from heel_raise_01 0–0.4 s (quiet standing before the first movement; "
    assert any(n.startswith(note + "static_01 not imported)") for n in record["notes"])
    good = dict(trials, static_01=str(folder / "static_01.c3d"))
    spec = dataclasses.replace(spec, trials=good)
    assert prepare_subject(spec, config, str(tmp_path / "good"))["scale"]["trial"] == "static_01"
    normalization = [
        json.loads((tmp_path / run / "S01" / "emg.json").read_text())["results"]["normalization"]
        for run in ("bad", "good")
    ]
    assert normalization[0] == normalization[1]


# ------------------------------------------------------------------ incremental and interrupted

#: The files of the IK, ID and SO stages of a trial folder, compared by content.
RESULT_FILES = (
    *("ik.mot", "ik_marker_errors.sto", "id.sto", "id_loads.mot", "id_loads.xml"),
    *("so/activation.sto", "so/force.sto", "so/muscle_states.sto", "so/reserves.sto"),
)
TRIALS = ("heel_raise_01", "squat_01")


def resumed_record(out: Path) -> dict:
    return json.loads((out / "study.json").read_text(encoding="utf-8"))


def _hashes(folder: Path, names=None) -> dict[str, str]:
    """{relative path: SHA-256} of the files in ``folder`` (or of ``names`` in it)."""
    paths = [folder / n for n in names] if names else sorted(folder.rglob("*"))
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in paths
        if p.is_file()
    }


def _results(out: Path) -> dict[str, str]:
    return {
        f"{t}/{k}": v for t in TRIALS for k, v in _hashes(out / "S01" / t, RESULT_FILES).items()
    }


def _stages_run(record) -> dict[str, int]:
    """{stage: units run} of a study record (zeros left out)."""
    return {k: v["ran"] for k, v in record["timings_s"]["stages"].items() if v["ran"]}


@pytest.fixture(scope="module")
def resumed(session, tmp_path_factory):
    """A study (process pool, one worker) killed while squat_01's static optimization runs, in
    its own process group (SIGKILL to all: the parent, the fork server and the worker), then
    resumed (evaluated under leave-one-out after the trials): (out, the finished trial's files
    before the kill, the folders after the kill)."""
    work = tmp_path_factory.mktemp("resumed")
    config = _config_file(
        work / "c.toml", session, list(TRIALS), "process", workers=1, design=LOO, figures=True
    )
    out = work / "out"
    command = [sys.executable, "-m", "histact", "study", str(config), "--out", str(out)]
    process = subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)  # fmt: skip
    deadline = time.monotonic() + 900
    during_so = None
    try:
        while during_so is None and process.poll() is None and time.monotonic() < deadline:
            for staging in (out / "S01").glob(".squat_01.*.tmp/new"):
                if (staging / "id.sto").is_file() and not (staging / "so").exists():
                    during_so = staging
            time.sleep(0.02)
        finished = _hashes(out / "S01" / "heel_raise_01")
    finally:
        with contextlib.suppress(ProcessLookupError):  # (the study ended before)
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    assert during_so is not None, f"the study ended ({process.returncode}) before squat_01's SO"
    killed = {
        "squat_01": sorted(p.name for p in (out / "S01" / "squat_01").iterdir()),
        "staging": during_so.parent.exists(),
        "state": json.loads((out / "study.json").read_text(encoding="utf-8"))["state"],
        "heel_raise_01": _hashes(out / "S01" / "heel_raise_01"),
    }
    assert main(["study", "--resume", "--out", str(out)]) == 0
    return out, finished, killed


def test_a_killed_study_resumes_to_the_results_of_an_uninterrupted_run(resumed, study):
    """Issue 16: killed during squat_01's SO, the trial's folder is as before (its import and
    EMG files only, no stages.json: unfinished) and the finished heel_raise_01's files are
    untouched; issue 11: resumed, heel_raise_01 is kept (every stage reused, its files the same)
    and squat_01 redone, ending with the IK/ID/SO files of the uninterrupted (threaded) study."""
    out, finished, killed = resumed
    assert killed["state"] == "running" and killed["staging"]
    assert killed["squat_01"] == sorted(["analog.sto", "emg.npz", "emg.sto", "grf.mot",
                                         "markers.trc", "trial.json"])  # fmt: skip
    assert killed["heel_raise_01"] == finished and "stages.json" in finished
    # The trial's task evaluated it before the kill (its evaluation is part of the finished
    # folder); the resume kept every file.
    assert {"evaluation/inverse_dynamics.npz"} | {
        f"evaluation/{LOO}/{name}" for name in (
            "cycles.csv", "evaluation.json", "k_units.npz", "rows.csv", "solves.npz")
    } <= set(finished)  # fmt: skip
    assert _hashes(out / "S01" / "heel_raise_01") == finished
    record = json.loads((out / "study.json").read_text(encoding="utf-8"))
    assert record["state"] == "finished" and record["resume"] is True
    assert record["counts"] == {"trials": 2, "succeeded": 2, "failed": 0}
    kept, redone = (next(t for t in record["trials"] if t["trial"] == n) for n in TRIALS)
    assert not any(s["ran"] for s in kept["stages"].values())
    analysis = ("ik", "id", "so", "history", "compare")
    assert all(redone["stages"][s]["ran"] for s in analysis)
    assert _stages_run(record) == {"process start-up": 1, **dict.fromkeys(analysis, 1),
                                   "report": 1, "evaluate": 1}  # fmt: skip
    # both evaluated in their tasks (heel_raise_01 before the kill): the evaluation pooled them
    assert {t["status"] for t in record["evaluation"]["trials"]} == {"kept"}
    # where and when the resumed run's one task ran (its worker, seconds from the pool's start)
    (task,) = record["timings_s"]["timeline"]
    assert {k: task[k] for k in ("task", "subject", "trial")} == {
        "task": "trial", "subject": "S01", "trial": "squat_01"}  # fmt: skip
    assert str(task["worker"]) in record["timings_s"]["process_startup"]
    assert 0 <= task["start_s"] <= task["end_s"]
    assert not [p for p in (out / "S01").iterdir() if p.name.startswith(".")]  # no staging
    assert _results(out) == _results(study[1])
    manifest = json.loads((out / "S01" / "squat_01" / "stages.json").read_text(encoding="utf-8"))
    assert manifest["status"] == "finished" and list(manifest["stages"]) == list(analysis)
    # The records name the trial's folder, not the staging folder the stages ran in.
    ik_record = json.loads((out / "S01" / "squat_01" / "ik.mot.json").read_text(encoding="utf-8"))
    assert ik_record["inputs"]["markers"]["path"] == str(
        (out / "S01" / "squat_01" / "markers.trc").resolve()
    )


def _copy(out: Path, target: Path) -> Path:
    shutil.copytree(out, target, copy_function=shutil.copy2)
    return target


def test_a_rerun_with_nothing_changed_runs_no_stage(resumed, tmp_path):
    from histact.study import resume_config

    out = _copy(resumed[0], tmp_path / "out")
    report = _hashes(out / "report")
    result = run_study(resume_config(out), out)  # the config as recorded (process pool)
    assert _stages_run(result.record) == {}
    assert result.record["timings_s"]["process_startup"] == {}  # no task: no worker started
    for trial in result.trials:
        assert {s: v["ran"] for s, v in trial["stages"].items()} == dict.fromkeys(
            ("import", "ik", "id", "so", "history", "compare"), False
        )
    assert _hashes(out / "report") == report and _results(out) == _results(resumed[0])
    assert result.record["evaluation"] == resumed_record(resumed[0])["evaluation"]
    # Two workers: the report (which shows the run's description) alone reruns, its example
    # figures made from the trials' files (their compare stage reused), the evaluation's files
    # in its folder kept (the evaluation reused).
    result = run_study(resume_config(out).replace("run", workers=2), out)
    assert _stages_run(result.record) == {"report": 1}
    assert (out / "report" / "stats.csv").read_bytes() == (
        resumed[0] / "report" / "stats.csv"
    ).read_bytes()
    assert _hashes(out / "report", ["results.csv"]) == _hashes(
        resumed[0] / "report", ["results.csv"]
    )
    assert (out / "report" / "figures" / "activation_squat.svg").stat().st_size > 1000
    page = (out / "report" / "report.html").read_text(encoding="utf-8")
    assert "Statistics over subjects" in page  # rebuilt after the (reused) evaluation


def test_a_k_fit_under_other_costs_reruns_the_evaluation_only(resumed, session, tmp_path):
    """``[history] fit = true, fit_costs = ["uniform"]``: only the evaluation runs again; it
    solves the design once more under the uniform cost per trial (its own folder), and the
    report carries k_fit.csv and k_sensitivity.csv and shows them."""
    out = _copy(resumed[0], tmp_path / "out")
    config = _config_file(tmp_path / "c.toml", session, list(TRIALS), "serial", design=LOO)
    changed = read_config(config).replace("history", fit=True, fit_costs=("uniform", "volume"))
    result = run_study(changed, out)
    assert _stages_run(result.record) == {"report": 1, "evaluate": 1}
    for name in TRIALS:
        variant = out / "S01" / name / "evaluation" / f"{LOO}+so-uniform"
        record = json.loads((variant / "evaluation.json").read_text(encoding="utf-8"))
        assert record["so_options"]["cost"] == "uniform"
        assert not (out / "S01" / name / "evaluation" / f"{LOO}+so-volume").exists()  # [so]'s
    table = _read_csv(out / "report" / "k_sensitivity.csv")
    assert {r["so_cost"] for r in table} == {"volume", "uniform"}
    assert {r["study_cost"] for r in table} == {"volume"}
    files = set(result.record["report"]["files"])
    assert {"k_fit.csv", "k_sensitivity.csv"} <= files
    page = (out / "report" / "report.html").read_text(encoding="utf-8")
    assert "other static-optimization costs" in page
    entry = json.loads((out / "stages.json").read_text(encoding="utf-8"))["stages"]["evaluate"]
    assert any(f"{LOO}+so-uniform" in rel for rel in entry["outputs"])
    # [report] figures = false: no K figure drawn, and evaluation.md links none.
    assert not list((out / "report" / "figures").glob("k_*"))
    assert "![RMSE vs K]" not in (out / "report" / "evaluation.md").read_text()


def test_changing_k_hist_reruns_history_compare_and_the_report_only(resumed, session, tmp_path):
    out = _copy(resumed[0], tmp_path / "out")
    before = {n: _hashes(out / "S01" / n / "history") for n in TRIALS}
    config = _config_file(tmp_path / "c.toml", session, list(TRIALS), "serial", design=LOO)
    result = run_study(read_config(config).replace("history", params={"K_hist": 20.0}), out)
    assert _stages_run(result.record) == {"history": 2, "compare": 2, "report": 1, "evaluate": 1}
    # Each trial evaluated in its own task (its files and model at hand): the study's
    # evaluation finds them evaluated under the new K_hist and only pools them.
    assert {t["status"] for t in result.record["evaluation"]["trials"]} == {"kept"}
    assert all(t["timings_s"]["evaluate"] > 0 for t in result.trials)
    assert result.record["stages"]["evaluate"]["why"] == "changed: settings"
    for trial in result.trials:
        why = trial["stages"]["history"]["why"]
        assert why == "changed: settings", why
        assert trial["stages"]["compare"]["why"] == "changed: activation_mod"
    assert _results(out) == _results(resumed[0])  # IK, ID, SO files identical
    for name in TRIALS:
        assert (
            _hashes(out / "S01" / name / "history")["activation_mod.sto"]
            != (before[name]["activation_mod.sto"])
        )
    rows = {
        (r["trial"], r["muscle"], r["side"]): r for r in _read_csv(out / "report" / "results.csv")
    }
    old = _read_csv(resumed[0] / "report" / "results.csv")
    assert len(rows) == len(old) == 8
    for row in old:
        new = rows[(row["trial"], row["muscle"], row["side"])]
        assert new["rmse_A"] == row["rmse_A"] and new["rmse_Amod"] != row["rmse_Amod"]
    assert result.record["config"]["history"]["resolved_params"]["K_hist"] == 20.0
    # The evaluation's leave-one-out solves do not depend on K_hist: read back, not redone,
    # and the same A as the first run's.
    for name in TRIALS:
        folder = out / "S01" / name / "evaluation" / LOO
        record = json.loads((folder / "evaluation.json").read_text(encoding="utf-8"))
        assert record["solves_reused"] is True and record["params"]["K_hist"] == 20.0
        first = resumed[0] / "S01" / name / "evaluation" / LOO
        assert [r["rmse_A"] for r in _read_csv(folder / "rows.csv")] == [
            r["rmse_A"] for r in _read_csv(first / "rows.csv")
        ]
    # The outputs the evaluation left as they were (its solves) were not hashed again, and
    # every hash recorded is the file's.
    entry = json.loads((out / "stages.json").read_text(encoding="utf-8"))["stages"]["evaluate"]
    assert any(rel.endswith("solves.npz") for rel in entry["outputs"])
    for rel, digest in entry["outputs"].items():
        assert hashlib.sha256((out / rel).read_bytes()).hexdigest() == digest, rel
    # What the tasks wrote (their delays taken from the first run's, the same A and EMG) is
    # what the study's own evaluation writes from the trials' files, every delay searched.
    from histact.evaluation.study_evaluation import evaluate_study, write_study_evaluation

    in_task = {}
    for name in TRIALS:
        folder = out / "S01" / name / "evaluation" / LOO
        in_task[name] = {p.name: p.read_bytes() for p in folder.iterdir()
                         if p.name not in ("solves.npz", "inverse_dynamics.npz")}  # fmt: skip
        for file in in_task[name]:
            (folder / file).unlink()
        (out / "S01" / name / "evaluation" / "delays.json").unlink()  # searched afresh
    stats = (out / "report" / "stats.csv").read_bytes()
    settings = read_config(config).compare.design_settings()
    assert {r["status"] for r in evaluate_study(out, settings)} == {"ok"}
    for name in TRIALS:
        folder = out / "S01" / name / "evaluation" / LOO
        for file, data in in_task[name].items():
            if file == "evaluation.json":  # the same record (solves read back either way)
                assert json.loads((folder / file).read_bytes()) == json.loads(data)
            elif file.endswith(".npz"):  # the same arrays (a zip's entries carry their time)
                with np.load(folder / file) as now, np.load(io.BytesIO(data)) as then:
                    assert now.files == then.files
                    for key in now.files:
                        np.testing.assert_array_equal(now[key], then[key])
            else:
                assert (folder / file).read_bytes() == data, (name, file)
    write_study_evaluation(out, [LOO], fit=False)
    assert (out / "report" / "stats.csv").read_bytes() == stats


def test_a_rerun_from_history_preloads_neither_ik_id_nor_so():
    """The fork server of a rerun whose first task starts at history (a K_hist change)
    imports the history and compare stages and what the evaluation's and the figures' pools
    need, not the modules of IK, ID and SO (scipy.signal, the solvers): measured in a fresh
    interpreter."""
    from histact.study import WORKER_MODULES, worker_modules

    light = worker_modules("history")
    assert worker_modules("compare") == light and set(worker_modules("ik")) >= set(WORKER_MODULES)
    from histact.processes import FIGURE_MODULES

    assert "histact.stages.history" in light and set(FIGURE_MODULES) <= set(light)
    # a first run without an evaluation: the tasks' modules only (its figure workers import
    # matplotlib while the last trials run); with one, the later pools' too
    assert worker_modules("ik", evaluation=False) == WORKER_MODULES
    assert worker_modules("history", evaluation=False) == light
    assert set(FIGURE_MODULES) <= set(worker_modules("ik", evaluation=True))
    code = (
        "import importlib, sys\n"
        f"for name in {list(light)!r}: importlib.import_module(name)\n"
        "print(sorted(m for m in ('scipy.signal', 'histact.algorithms.static_optimization', "
        "'histact.algorithms.inverse_kinematics', 'histact.algorithms.inverse_dynamics') "
        "if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"


def test_fit_k_on_a_study_with_a_report_lets_the_report_draw_the_k_curves(
    resumed, tmp_path, capsys
):
    """``histact fit-k DIR`` on a finished study: the report rebuilt after the fit draws the
    RMSE-vs-K curves (``figures/k_curves.svg``, shown in report.html and linked from
    evaluation.md); no matplotlib PNG of them beside it."""
    out = _copy(resumed[0], tmp_path / "out")
    assert main(["fit-k", str(out), "--bootstrap", "50"]) == 0
    assert "within-cycle: fewer than 2 cycles" in capsys.readouterr().out  # a short session
    report = out / "report"
    assert (report / "figures" / "k_curves.svg").is_file()
    assert not (report / "figures" / "k_fit.png").exists()
    assert "![RMSE vs K](figures/k_curves.svg)" in (report / "evaluation.md").read_text()
    assert 'data-figure="k_curves"' in (report / "report.html").read_text(encoding="utf-8")


def test_k_curves_that_cannot_be_drawn_ahead_are_drawn_by_the_rebuilt_report(
    resumed, session, tmp_path, monkeypatch
):
    """FiguresAhead.add_k_curves failing (here made to) costs the study nothing: a warning,
    and the report rebuilt after the evaluation draws the curves itself."""
    from histact.evaluation import report

    def broken(self, curves_file):
        raise RuntimeError("no pool for it")

    monkeypatch.setattr(report.FiguresAhead, "add_k_curves", broken)
    out = _copy(resumed[0], tmp_path / "out")
    (out / "report" / "figures" / "k_curves.svg").unlink()
    config = _config_file(tmp_path / "c.toml", session, list(TRIALS), "process", workers=2,
                          design=LOO, figures=True)  # fmt: skip
    result = run_study(read_config(config).replace("history", params={"K_hist": 20.0}), out)
    assert result.exit_code == 0
    log = (out / "study.log").read_text(encoding="utf-8")
    assert "K curves not drawn ahead: no pool for it" in log
    assert (out / "report" / "figures" / "k_curves.svg").is_file()


def test_figures_drawn_while_the_evaluation_runs_are_those_the_report_draws(
    resumed, session, tmp_path
):
    """A K_hist rerun on a process pool draws the changed figures on two processes while the
    evaluation runs (report.draw_figures_ahead); the report rebuilt after it links them in:
    the same files, byte for byte, and the same figures in the HTML, as a report rebuilt alone
    that draws every figure itself."""
    from histact.evaluation.report import refresh_report

    out = _copy(resumed[0], tmp_path / "out")
    config = _config_file(tmp_path / "c.toml", session, list(TRIALS), "process", workers=2,
                          design=LOO, figures=True)  # fmt: skip
    # The RMSE-vs-K curves do not depend on K_hist; without their file they are drawn again,
    # by the same pool once the evaluation wrote them (FiguresAhead.add_k_curves).
    (out / "report" / "figures" / "k_curves.svg").unlink()
    run_study(read_config(config).replace("history", params={"K_hist": 20.0}), out)
    figures = out / "report" / "figures"
    names = sorted(p.name for p in figures.glob("*.svg"))
    assert len(names) >= 4 and "k_curves.svg" in names  # [history] fit = true by default
    log = (out / "study.log").read_text(encoding="utf-8")
    assert f"report: {len(names)} figure(s) drawn while the evaluation ran" in log
    assert not list(figures.glob(".ahead-*"))  # the staging folder is gone
    alone = _copy(out, tmp_path / "alone")
    shutil.rmtree(alone / "report" / "figures")
    refresh_report(alone)  # the study's title, from study.json, as the study's own rebuild
    for path in sorted(figures.iterdir()):
        assert path.read_bytes() == (alone / "report" / "figures" / path.name).read_bytes(), path
    shown = re.findall(r"<figure.*?</figure>", (out / "report" / "report.html").read_text(
        encoding="utf-8"), flags=re.S)  # fmt: skip
    assert len(shown) == len(names)  # (the timings table differs: the study's own seconds)
    assert shown == re.findall(r"<figure.*?</figure>", (alone / "report" / "report.html")
                               .read_text(encoding="utf-8"), flags=re.S)  # fmt: skip


def test_a_trial_failing_at_a_stage_is_marked_and_never_reused(resumed, session, tmp_path):
    """A stage that fails (here SO, given a reserve file that does not exist) leaves the trial
    folder with the stages before it, a FAILED file and status failed; its files are gone, so
    the next run reruns SO and what follows, reusing IK and ID."""
    out = _copy(resumed[0], tmp_path / "out")
    config = read_config(_config_file(tmp_path / "c.toml", session, list(TRIALS), "serial"))
    result = run_study(config.replace("so", reserves=str(tmp_path / "missing.xml")), out)
    assert result.exit_code == 1 and [t["stage"] for t in result.trials] == ["so", "so"]
    folder = out / "S01" / "squat_01"
    assert "missing.xml" in (folder / "FAILED").read_text(encoding="utf-8")
    manifest = json.loads((folder / "stages.json").read_text(encoding="utf-8"))
    assert manifest["status"] == "failed" and list(manifest["stages"]) == ["ik", "id"]
    assert manifest["failed"]["stage"] == "so"
    assert not (folder / "so").exists() and not (folder / "history").exists()
    assert (folder / "ik.mot").is_file()
    result = run_study(config, out)
    assert result.exit_code == 0 and not (folder / "FAILED").exists()
    assert _stages_run(result.record) == {"so": 2, "history": 2, "compare": 2, "report": 1}
    assert _results(out) == _results(resumed[0])


def test_dask_local_cluster_gives_the_process_pools_results(resumed, session, tmp_path):
    """Two Dask worker processes on a LocalCluster: the IK, ID and SO files of the process
    pool's run, to the byte (--force ik: the trials' stages from IK on run on the workers, the
    subject's preparation is reused)."""
    pytest.importorskip("dask.distributed")
    out = _copy(resumed[0], tmp_path / "out")
    for name in TRIALS:
        for path in RESULT_FILES:
            (out / "S01" / name / path).unlink()
    config = read_config(_config_file(tmp_path / "c.toml", session, list(TRIALS), "dask"))
    result = run_study(config.replace("run", dask_processes=True, workers=2), out, force="ik")
    assert [t["status"] for t in result.trials] == ["ok", "ok"], result.failed
    assert _stages_run(result.record).get("scale") is None and result.record["force"] == [
        "compare", "evaluate", "history", "id", "ik", "report", "so"]  # fmt: skip
    description = result.record["config"]["run"]["description"]
    assert description == "Dask LocalCluster, 2 worker(s) (processes)"
    assert 1 <= len(result.record["timings_s"]["process_startup"]) <= 2  # workers that ran tasks
    assert _results(out) == _results(resumed[0])


def test_forcing_a_stage_forces_what_is_downstream_of_it():
    from histact.incremental import forced_stages

    assert forced_stages(None) == frozenset()
    assert forced_stages("all") == forced_stages(True) == forced_stages(["report", "all"])
    assert forced_stages(["history"]) == {"history", "compare", "report", "evaluate"}
    assert forced_stages("report") == {"report"}
    assert forced_stages("emg") == {"emg", "so", "history", "compare", "report", "evaluate"}
    assert forced_stages("scale") == {"scale", "ik", "id", "so", "history", "compare", "report",
                                      "evaluate"}  # fmt: skip
    with pytest.raises(HistactError, match="unknown stage"):
        forced_stages("ikk")


def test_a_key_is_the_same_for_a_value_and_its_record():
    """NaN (a comparison row's on_bound where no frame is bounded) is null in the records a
    reused stage is read back from: the report's key must not change on that."""
    from histact.incremental import Hashes, stage_key
    from histact.provenance import json_text

    rows = {"rows": [{"rmse_A": 0.1, "on_bound": math.nan, "pairs": ("TibAnt", "RecFem")}]}
    read_back = json.loads(json_text(rows))
    assert read_back["rows"][0]["on_bound"] is None
    key = stage_key("report", {}, {}, Hashes(), rows).key
    assert stage_key("report", {}, {}, Hashes(), read_back).key == key
    assert stage_key("report", {}, {}, Hashes(), {"rows": []}).key != key


def test_resume_needs_a_study_and_takes_its_config(tmp_path, session, capsys):
    assert main(["study", "--resume", "--out", str(tmp_path / "none")]) == 2
    assert "no study to resume" in capsys.readouterr().err
    config = read_config(_config_file(tmp_path / "c.toml", session, list(TRIALS), "serial"))
    from histact.study import config_from_record

    again = config_from_record(config.record(), config.base)
    assert again.record() == config.record() and again.base == config.base
    assert again.resolve("x.xml") == config.resolve("x.xml")


def test_a_batch_of_20_trials_with_3_corrupted_files_finishes_the_other_17(
    study, session, tmp_path
):
    """Issue 16: 20 movement trials of one subject (copies of the session's heel raise and
    squat under new names), 3 of them corrupted in different ways: the other 17 finish with the
    files of a clean run (the ``study`` fixture's heel_raise_01 and squat_01: same inputs, and
    the EMG normalization's extremes are the same over copies), and the report names the 3
    with their reasons."""
    folder = tmp_path / "batch" / "S01"
    folder.mkdir(parents=True)
    source = session / "S01"
    shutil.copy(session / "subjects.json", folder.parent)  # the subject's mass
    for path in source.glob("*.c3d"):
        if not path.stem.startswith(("heel_raise", "squat")):
            shutil.copy(path, folder / path.name)
    kinds = {"heel_raise": "heel_raise_01", "squat": "squat_01"}
    trials = [f"{kind}_{n:02d}" for kind in kinds for n in range(1, 11)]
    for trial in trials:
        shutil.copy(source / f"{kinds[trial.rsplit('_', 1)[0]]}.c3d", folder / f"{trial}.c3d")
    good = (source / "heel_raise_01.c3d").read_bytes()
    (folder / "heel_raise_04.c3d").write_bytes(good[:3000])  # truncated
    (folder / "squat_07.c3d").write_bytes(b"not a C3D file\n" * 200)  # another format
    broken = bytearray((source / "squat_01.c3d").read_bytes())
    broken[512 : 512 + 4] = b"\xff\xff\xff\xff"  # the parameter section's header overwritten
    (folder / "heel_raise_09.c3d").write_bytes(bytes(broken))
    corrupted = {"heel_raise_04", "squat_07", "heel_raise_09"}
    config = _config_file(tmp_path / "batch.toml", folder.parent, trials)  # as `study`
    out = tmp_path / "out"
    assert main(["study", str(config), "--out", str(out)]) == 0

    record = json.loads((out / "study.json").read_text(encoding="utf-8"))
    status = {t["trial"]: t for t in record["trials"]}
    assert record["counts"] == {"trials": 20, "succeeded": 17, "failed": 3}
    assert {t for t, s in status.items() if s["status"] == "failed"} == corrupted
    clean = study[1] / "S01"
    data = ("ik.mot", "id.sto", "so/activation.sto", "so/force.sto", "history/activation_mod.sto")
    for trial in set(trials) - corrupted:
        twin = kinds[trial.rsplit("_", 1)[0]]
        assert _hashes(out / "S01" / trial, data) == _hashes(clean / twin, data), trial
    failed = {r["trial"]: r for r in _read_csv(out / "report" / "failed.csv")}
    assert set(failed) == corrupted
    for trial, row in failed.items():
        assert row["stage"] == "import" and f"{trial}.c3d" in row["error"], row
    page = (out / "report" / "report.html").read_text(encoding="utf-8")
    assert all(trial in page for trial in corrupted)


def test_a_model_without_the_maps_muscles_is_named_before_the_study_runs(
    session, tmp_path, capsys, reference_dir
):
    """arm26 has none of the default map's muscles: one warning line before the study starts
    names the map, what it lacks and the model (a study without EMG needs no map, so it is
    not refused); the trials then fail, recorded, as any model that does not fit the session."""
    config = _config_file(tmp_path / "study.toml", session, ["heel_raise_01"], executor="serial")
    model = reference_dir / "models" / "arm26.osim"
    config.write_text(
        config.read_text(encoding="utf-8") + f'[model]\npath = "{model}"\n', encoding="utf-8"
    )
    code = main(["study", str(config), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    (line,) = [x for x in err.splitlines() if "not muscles of the model" in x]
    assert "muscle_map.toml" in line and "'arm26'" in line
    assert "med_gas_r/gasmed_r/gastroc_r (MedGas_r)" in line
    assert code != 0 and (tmp_path / "out" / "study.json").is_file()


def test_the_reports_summary_says_it_is_design_paper_and_shows_its_diagnostics(study):
    """The study's own comparison bounds each compared A by the EMG it is compared with: its
    rows are design 'paper', with the sign agreement and the share of frames on the EMG bound
    (recomputed here from the trial's files), kept through the report's rebuild after the
    evaluation (results.csv used to come back without them), and the Summary says so, naming
    the evaluation's statistics as the test."""
    from histact.io.sto import read_sto

    _, out = study
    report = out / "report"
    rows = _read_csv(report / "results.csv")
    assert rows and {r["design"] for r in rows} == {"paper"}
    row = next(r for r in rows if r["trial"] == "squat_01" and r["model_muscle"] == "tib_ant_r")
    trial = out / "S01" / "squat_01"
    a_table = read_sto(trial / "so" / "activation.sto")
    m_table = read_sto(trial / "history" / "activation_mod.sto")
    emg = read_sto(trial / "emg.sto")
    a = a_table.column("tib_ant_r")
    a_mod = m_table.column("tib_ant_r")
    e = np.interp(a_table.time, emg.time, emg.column(row["emg_channel"]))
    lower, upper = np.clip(e - 0.10, 0, 1), np.clip(e + 0.10, 0, 1)
    on_bound = np.mean((a <= lower + 1e-6) | (a >= upper - 1e-6))
    assert float(row["on_bound"]) == pytest.approx(on_bound, abs=1e-12)
    moved = np.abs(a_mod - a) > 1e-12
    use = moved & (e != a)
    agreement = np.mean(np.sign(e - a)[use] == np.sign(a_mod - a)[use])
    assert float(row["sign_agreement"]) == pytest.approx(agreement, abs=1e-12)
    assert np.isfinite(float(row["delay_s"]))
    summary = _read_csv(report / "summary.csv")
    assert {s["design"] for s in summary} == {"paper"}
    assert all(np.isfinite(float(s["sign_agreement_mean"])) for s in summary)
    text = (report / "report.md").read_text(encoding="utf-8")
    note = text.split("## Summary", 1)[1].split("|", 1)[0]
    assert "Design 'paper'" in note and "circular" in note
    assert "The statistics below are the test" in note
    assert "| sign agreement | A on a bound |" in text
    assert 'class="warn">Design &#x27;paper&#x27;' in (report / "report.html").read_text("utf-8")


#: The synthetic EMG labels and a lab's for the same channels: Noraxon's names, a Vicon Nexus
#: device prefix, Delsys channel numbers, as acquisition systems write them into a C3D.
LAB_LABELS = {
    "R_MedGas": "RT MED. GASTRO",
    "L_MedGas": "Voltage.L_MG",
    "R_Sol": "R SOLEUS: EMG 3",
    "L_Sol": "LT SOLEUS",
    "R_TibAnt": "RT TIB.ANT.",
    "L_TibAnt": "Voltage.L TA",
    "R_RecFem": "RT RECTUS FEM.",
    "L_RecFem": "L RECTUS FEMORIS: EMG 8",
}


def test_a_session_labelled_as_labs_label_emg_runs_as_the_synthetic_one(session, tmp_path):
    """The session's C3D files with their EMG channels relabelled as Noraxon, Vicon Nexus and
    Delsys label them: the study maps every channel to the same muscle and gets the same
    RMSEs as with the synthetic labels (the channel names aside)."""
    import ezc3d

    lab = tmp_path / "lab"
    (lab / "S01").mkdir(parents=True)
    for source in (session / "S01").glob("*.c3d"):
        if source.name == "heel_raise_02.c3d":  # the corrupted copy
            continue
        c3d = ezc3d.c3d(str(source))
        labels = c3d["parameters"]["ANALOG"]["LABELS"]["value"]
        c3d["parameters"]["ANALOG"]["LABELS"]["value"] = [LAB_LABELS.get(x, x) for x in labels]
        c3d.write(str(lab / "S01" / source.name))
    (lab / "subjects.json").write_bytes((session / "subjects.json").read_bytes())  # masses
    runs = {}
    for name, folder in (("synthetic", session), ("lab", lab)):
        config = _config_file(tmp_path / f"{name}.toml", folder, ["heel_raise_01"], "serial")
        result = run_study(read_config(config), tmp_path / f"out_{name}")
        assert [t["status"] for t in result.trials] == ["ok"], result.trials
        runs[name] = {(r.paper, r.side): r for r in result.rows}
    assert (
        runs["lab"].keys()
        == runs["synthetic"].keys()
        == {("MedGas", "r"), ("MedGas", "l"), ("Sol", "r"), ("Sol", "l")}
    )
    for key, row in runs["lab"].items():
        synthetic = runs["synthetic"][key]
        assert row.channel == LAB_LABELS[synthetic.channel]
        assert row.muscle == synthetic.muscle
        assert row.rmse_A == synthetic.rmse_A and row.rmse_Amod == synthetic.rmse_Amod
    # emg.sto holds the labels with their spaces (version 3, as analog.sto), and OpenSim
    # 4.6 reads them whole (a version-1 file could not be written: Storage splits at spaces)
    import opensim as osim

    emg = tmp_path / "out_lab" / "S01" / "heel_raise_01" / "emg.sto"
    assert "version=3" in emg.read_text(encoding="utf-8").split("endheader")[0]
    labels = list(osim.TimeSeriesTable(str(emg)).getColumnLabels())
    assert set(LAB_LABELS.values()) <= set(labels)


def test_a_trial_without_an_emg_channel_leaves_it_out_there_not_the_subjects_emg(session, tmp_path):
    """The soleus sensor off in the plantarflexion MVIC (its channel relabelled, as a lab's
    spare channel): the study still runs, the heel raise compares Sol with the EMG normalized
    over the trials that have it, and emg.json says the MVIC was not one of them."""
    import ezc3d

    lab = tmp_path / "lab"
    (lab / "S01").mkdir(parents=True)
    for source in (session / "S01").glob("*.c3d"):
        if source.name == "heel_raise_02.c3d":
            continue
        c3d = ezc3d.c3d(str(source))
        if source.name == "mvic_plantarflexion.c3d":
            labels = c3d["parameters"]["ANALOG"]["LABELS"]["value"]
            c3d["parameters"]["ANALOG"]["LABELS"]["value"] = [
                "Spare" if x == "R_Sol" else x for x in labels
            ]
        c3d.write(str(lab / "S01" / source.name))
    (lab / "subjects.json").write_bytes((session / "subjects.json").read_bytes())
    config = _config_file(tmp_path / "lab.toml", lab, ["heel_raise_01"], "serial")
    result = run_study(read_config(config), tmp_path / "out")
    assert [t["status"] for t in result.trials] == ["ok"], result.trials
    assert {(r.paper, r.side) for r in result.rows} == {
        ("MedGas", "r"),
        ("MedGas", "l"),
        ("Sol", "r"),
        ("Sol", "l"),
    }
    record = json.loads((tmp_path / "out" / "S01" / "emg.json").read_text(encoding="utf-8"))
    normalization = record["results"]["normalization"]["R_Sol"]
    assert "mvic_plantarflexion" not in (normalization["min_trial"], normalization["max_trial"])
    assert normalization["max_trial"] in ("mvic_dorsiflexion", "mvic_knee_extension",
                                          "heel_raise_01")  # fmt: skip
