"""Lab sessions (``FOLDER/session.toml``, :mod:`histact.session`) through ``histact study
--input FOLDER``: the issue's minimal form, schema errors (one line naming the file and the
key, exit 2), the body mass read from the C3D, EMG of one side only (that side compared), and
walking5.c3d without EMG end to end (the report's residual, reserve and muscle rows).

Checks that do not trust the code under test: the pelvis residual force in residuals.csv is
recomputed from id.sto's pelvis translation columns (the generalized forces of the ground-axis
translations are the residual force's components) and the body weight; the muscle rows from
the so/ and history/ .sto files; the one-side comparison's RMSE from emg.sto and
activation.sto.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from c3d_builder import SUBFRAMES, write_c3d
from test_study import SHORT_TIMING

from histact.cli import main
from histact.errors import HistactError
from histact.io.sto import read_sto
from histact.resources import DEFAULT_MUSCLE_MAP, DEFAULT_SCALE_SETUP
from histact.session import (
    GRAVITY,
    compared_muscles,
    read_session,
    session_subjects,
    subject_config,
)
from histact.study import read_config

MINIMAL = """schema = 1
[subjects.P07]
mass_kg = 71.5                          # optional where the C3D holds the body mass
static = "Cal01"                        # trial file stem
movements = { Squat02 = "squat", HR01 = "heel_raise" }  # trial stem -> movement kind
"""


def _read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def _c3d(path: Path, processing=None) -> Path:
    """A tiny C3D (one marker, one analog channel) with Vicon's PROCESSING group if given."""
    values = np.zeros((4 * SUBFRAMES, 1))
    return write_c3d(path, [], frames=4, extra_labels=["EMG1"], extra_units=["V"],
                     extra_values=values, processing=processing)  # fmt: skip


def _folder(
    tmp_path: Path, text: str, subject="P07", trials=("Cal01", "Squat02", "HR01"), c3d=None
):
    folder = tmp_path / "lab"
    (folder / subject).mkdir(parents=True)
    (folder / "session.toml").write_text(text, encoding="utf-8")
    for trial in trials:
        target = folder / subject / f"{trial}.c3d"
        _c3d(target)
    return folder


def test_the_minimal_form_gives_each_trial_its_kind_and_the_static_trial(tmp_path):
    folder = _folder(tmp_path, MINIMAL)
    session = read_session(folder / "session.toml")
    (subject,) = session.subjects
    assert (subject.id, subject.static, subject.mass_kg) == ("P07", "Cal01", 71.5)
    assert [(m.trial, m.kind, m.time_range) for m in subject.movements] == [
        ("Squat02", "squat", None),
        ("HR01", "heel_raise", None),
    ]
    assert subject.mvic == () and subject.emg.present == "auto" and subject.sides == ()
    (spec,) = session_subjects(session, read_config())
    assert spec.mass_kg == 71.5 and spec.mass_source == "session.toml"
    assert set(spec.trials) == {"Cal01", "Squat02", "HR01"}
    assert Path(spec.trials["HR01"]) == folder / "P07" / "HR01.c3d"
    config = spec.config
    assert config.trials.movements == ("Squat02", "HR01")
    assert config.trials.kinds == {"Squat02": "squat", "HR01": "heel_raise"}
    assert config.trials.mvic == () and config.trials.optional == ()
    assert config.scale.static_trials == ("Cal01",)
    assert config.scale.window("Cal01") is None  # the whole static trial
    assert config.compare.sides == ("r", "l")  # defaulted: both
    # The session's kinds select the compared muscles of the study config's pairs.
    assert config.compare.pairs["squat"] == ("TibAnt", "RecFem")


def test_mass_and_height_are_read_from_the_c3d_where_the_session_omits_them(tmp_path):
    folder = tmp_path / "lab"
    (folder / "P01").mkdir(parents=True)
    for trial in ("Static", "Walk"):
        _c3d(folder / "P01" / f"{trial}.c3d", {"Bodymass": 64.2, "Height": 1702.0})
    (folder / "session.toml").write_text(
        'schema = 1\n[subjects.P01]\nstatic = "Static"\nmovements = { Walk = "walking" }\n',
        encoding="utf-8",
    )
    (spec,) = session_subjects(read_session(folder / "session.toml"), read_config())
    assert spec.mass_kg == pytest.approx(64.2, rel=1e-6)
    assert spec.height_m == pytest.approx(1.702, rel=1e-6)
    assert spec.mass_source == "Static.c3d PROCESSING:Bodymass"


@pytest.mark.parametrize(
    ("text", "key", "message"),
    [
        (MINIMAL.replace("schema = 1", "schema = 2"), "schema", "2 is not supported"),
        (MINIMAL.replace("schema = 1\n", ""), "schema", "is missing"),
        (MINIMAL + "colour = 'red'\n", "subjects.P07.colour", "unknown key"),
        (MINIMAL.replace('static = "Cal01"', ""), "subjects.P07.static", "is missing"),
        (MINIMAL.replace("71.5", "-3"), "subjects.P07.mass_kg", "positive number"),
        (MINIMAL.replace("mass_kg = 71.5", ""), "subjects.P07.mass_kg", "PROCESSING:Bodymass"),
        (
            MINIMAL.replace(
                'HR01 = "heel_raise"', "HR01 = { kind = 'heel_raise', time_range = [2.0, 1.0] }"
            ),
            "subjects.P07.movements.HR01.time_range",
            "start < end",
        ),
        (
            MINIMAL.replace('HR01 = "heel_raise"', 'HR09 = "heel_raise"'),
            "subjects.P07.movements.HR09",
            "no file P07/HR09.c3d",
        ),
        (MINIMAL + 'sides = ["up"]\n', "subjects.P07.sides", "'up' is not one of"),
        ("schema = 1\nsides = []\n" + MINIMAL[11:], "sides", "names no side"),
        (
            "schema = 1\n[[loads]]\nname = 'strap'\nbody = 'pelvis'\n" + MINIMAL[11:],
            "loads[0].channels",
            "is missing",
        ),
        ("schema = 1\n[emg]\npresent = 'maybe'\n" + MINIMAL[11:], "emg.present", "auto, yes"),
    ],
)
def test_schema_errors_name_the_file_and_the_key_and_exit_2(tmp_path, capsys, text, key, message):
    folder = _folder(tmp_path, text)
    code = main(["study", "--input", str(folder), "--out", str(tmp_path / "out")])
    assert code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"error: {folder / 'session.toml'}: {key}: "), lines[0]
    assert message in lines[0]
    assert not (tmp_path / "out").exists()  # stopped before anything was written


def test_compared_muscles_keep_the_sides_with_emg():
    from histact.emg_bounds import load_muscle_map
    from histact.stages.compare import CompareSettings

    muscle_map = load_muscle_map(DEFAULT_MUSCLE_MAP)
    right = ["R_MedGas", "R_Sol", "R_TibAnt", "R_RecFem", "Fz1"]
    settings = CompareSettings()
    assert compared_muscles(right, muscle_map, settings, "heel_raise") == (
        ("MedGas", "Sol"),
        ("r",),
    )
    both = [*right, "L_MedGas", "L_Sol"]
    assert compared_muscles(both, muscle_map, settings, "heel_raise")[1] == ("r", "l")
    # A kind without pairs: every paper muscle with a channel (on a side that has them all).
    assert compared_muscles(["R_TibAnt", "L_TibAnt", "R_Sol"], muscle_map, settings, "walk") == (
        ("Sol", "TibAnt"),
        ("r",),
    )
    with pytest.raises(HistactError, match="no side of r, l has EMG"):
        compared_muscles(["R_MedGas"], muscle_map, settings, "heel_raise")


@pytest.fixture(scope="module")
def one_side(tmp_path_factory):
    """One synthetic subject (static, a short heel raise, one MVIC) as a session whose EMG
    channels are the right side's only, run through ``histact study --input``."""
    from histact.subjects.settings import SubjectsSettings
    from histact.subjects.synthetic import generate_subjects

    work = tmp_path_factory.mktemp("one_side")
    raw = work / "raw"
    timing = {name: SHORT_TIMING[name] for name in ("heel_raise_01", "mvic_plantarflexion")}
    generate_subjects(
        raw,
        SubjectsSettings(subjects=1, seed=0, workers=1),
        trials=("static_01", *timing),
        timings=timing,
    )
    mass = json.loads((raw / "subjects.json").read_text(encoding="utf-8"))["subjects"]["S01"]
    (raw / "study.toml").write_text("[so]\nemg_band = 0.12\n", encoding="utf-8")
    (raw / "session.toml").write_text(
        "\n".join(
            [
                "schema = 1",
                'config = "study.toml"',
                "[emg]",
                'channels = ["R_MedGas", "R_Sol", "R_TibAnt", "R_RecFem"]',
                "[subjects.S01]",
                f"mass_kg = {mass['mass_kg']}",
                'static = "static_01"',
                "static_time_range = [0.2, 1.8]",
                'movements = { heel_raise_01 = "heel_raise" }',
                'mvic = ["mvic_plantarflexion"]',
            ]
        )
        + "\n",
        encoding="utf-8",
    )
    out = work / "out"
    code = main(["study", "--input", str(raw), "--out", str(out), "--executor", "serial"])
    return code, out, mass["mass_kg"]


def test_emg_of_one_side_compares_that_side(one_side):
    code, out, mass = one_side
    assert code == 0
    record = json.loads((out / "study.json").read_text(encoding="utf-8"))
    (trial,) = record["trials"]
    assert trial["status"] == "ok", trial.get("error")
    assert trial["compared_sides"] == ["r"] and trial["movement"] == "heel_raise"
    assert record["subjects"]["S01"]["emg"] is True
    rows = _read_csv(out / "report" / "results.csv")
    assert sorted((r["muscle"], r["side"]) for r in rows) == [("MedGas", "r"), ("Sol", "r")]
    trial_dir = out / "S01" / "heel_raise_01"
    emg = read_sto(trial_dir / "emg.sto")
    assert set(emg.labels) == {"R_MedGas", "R_Sol", "R_TibAnt", "R_RecFem"}
    activation = read_sto(trial_dir / "so" / "activation.sto")
    for row in rows:
        muscle, channel = row["model_muscle"], row["emg_channel"]
        e = np.interp(activation.time, emg.time, emg.data[:, emg.labels.index(channel)])
        a = activation.data[:, activation.labels.index(muscle)]
        assert row["window"] == "trial"  # the study's own comparison: the whole trial
        assert float(row["rmse_A"]) == pytest.approx(np.sqrt(np.mean((e - a) ** 2)), abs=1e-6)
        assert float(row["rmse_A"]) <= 0.12 + 1e-6  # bounded by its own EMG ± band
    # Static optimization held the right side's muscles to their EMG and left the left free.
    so_record = json.loads((trial_dir / "so" / "so_report.json").read_text(encoding="utf-8"))
    bounded = so_record["results"]["emg_bounded_muscles"]
    assert sorted(bounded) == ["med_gas_r", "rect_fem_r", "soleus_r", "tib_ant_r"]
    assert record["config"]["so"]["emg_band"] == 0.12  # the session's config file
    # The study's evaluation (leave-one-out, the default design) compares the same side.
    evaluated = _read_csv(out / "report" / "evaluation.csv")
    assert sorted((r["muscle"], r["side"]) for r in evaluated) == [("MedGas", "r"), ("Sol", "r")]
    residuals = _read_csv(out / "report" / "residuals.csv")
    assert [r["trial"] for r in residuals] == ["heel_raise_01"]
    assert float(residuals[0]["body_weight_n"]) == pytest.approx(mass * GRAVITY)


def _walking5_setup(path: Path) -> Path:
    """The default Plug-in-Gait scale setup without its shoulder (torso width) measurement:
    walking5's marker set has no shoulder markers."""
    text = DEFAULT_SCALE_SETUP.read_text(encoding="utf-8")
    head, *blocks = text.split("[[measurement]]")
    kept = [block for block in blocks if "SHO" not in block]
    assert len(kept) == len(blocks) - 1
    path.write_text(head + "".join("[[measurement]]" + b for b in kept), encoding="utf-8")
    return path


WALKING5_SESSION = """schema = 1
name = "walking5"
scale_setup = "scale.toml"
sides = ["right", "left"]

[markers]   # the lab's landmarks under the names of the default model's Plug-in-Gait markers
LLFC = "LKNE"
RLFC = "RKNE"
LLMAL = "LANK"
RLMAL = "RANK"
LCAL = "LHEE"
RCAL = "RHEE"
LMT2 = "LTOE"
RMT2 = "RTOE"

[subjects.walker]
mass_kg = 72.0     # walking5.c3d states none (assumed)
height_m = 1.75
static = "walking5"             # no static trial: a window of the walk itself
static_time_range = [2.1, 2.2]
# 2.1-2.8 s: every foot contact on the two plates (plate 1 loaded 1.97-2.47 s, plate 2
# 2.38-2.97 s), all markers present (1.85-3.65 s)
movements = { walking5 = { kind = "walking", time_range = [2.1, 2.8] } }
"""


@pytest.fixture(scope="module")
def walking5(reference_dir, tmp_path_factory):
    folder = tmp_path_factory.mktemp("walking5") / "lab"
    (folder / "walker").mkdir(parents=True)
    (folder / "walker" / "walking5.c3d").symlink_to(reference_dir / "c3d" / "walking5.c3d")
    _walking5_setup(folder / "scale.toml")
    (folder / "session.toml").write_text(WALKING5_SESSION, encoding="utf-8")
    out = folder.parent / "out"
    code = main(["study", "--input", str(folder), "--out", str(out), "--executor", "serial"])
    return code, out


def test_walking5_without_emg_runs_end_to_end(walking5):
    code, out = walking5
    assert code == 0
    record = json.loads((out / "study.json").read_text(encoding="utf-8"))
    assert record["config"]["name"] == "walking5"
    assert record["subjects_source"]["source"] == "session"
    (trial,) = record["trials"]
    assert trial["status"] == "ok", trial.get("error")
    assert trial["comparison"] == "no EMG" and trial["movement"] == "walking"
    assert record["subjects"]["walker"]["emg"] is False
    scale = record["subjects"]["walker"]["scale"]
    assert scale["time_range_s"] == [2.1, 2.2] and scale["trial"] == "walking5"
    assert scale["kind"] == "a stated window of a movement trial"
    # Every marker is present in 2.1-2.2 s (gaps elsewhere in the trial are not noted).
    notes = record["subjects"]["walker"]["notes"]
    assert not [note for note in notes if "missing in some static frames" in note], notes
    trial_dir = out / "walker" / "walking5"
    assert not (trial_dir / "emg.sto").exists()
    ik = read_sto(trial_dir / "ik.mot")
    assert ik.time[0] == pytest.approx(2.1, abs=0.005) and ik.time[-1] == pytest.approx(
        2.8, abs=0.005
    )
    assert trial["frames"] == ik.time.size
    assert trial["ik_marker_error_rms_max_m"] < 0.05
    # No RMSE: results.csv has no rows, the report says why.
    assert _read_csv(out / "report" / "results.csv") == []
    report = (out / "report" / "report.md").read_text(encoding="utf-8")
    assert "## Inverse-dynamics residuals and reserves" in report
    assert "No trial had EMG" in report and "no RMSE" in report


def test_walking5_residuals_against_body_weight(walking5):
    _, out = walking5
    (row,) = _read_csv(out / "report" / "residuals.csv")
    weight = 72.0 * GRAVITY
    assert float(row["body_weight_n"]) == pytest.approx(weight)
    ids = read_sto(out / "walker" / "walking5" / "id.sto")
    force = np.linalg.norm(
        ids.data[:, [ids.labels.index(f"pelvis_t{a}_force") for a in "xyz"]], axis=1
    )
    assert float(row["residual_force_peak_n"]) == pytest.approx(force.max(), rel=1e-6)
    assert float(row["residual_force_peak_bw"]) == pytest.approx(force.max() / weight, rel=1e-6)
    assert float(row["residual_force_rms_bw"]) == pytest.approx(
        np.sqrt(np.mean(force**2)) / weight, rel=1e-6
    )
    moment_bwh = float(row["residual_moment_peak_bwh"])
    assert moment_bwh == pytest.approx(float(row["residual_moment_peak_nm"]) / (weight * 1.75))
    (shown,) = _read_csv(out / "report" / "diagnostics.csv")  # report.html's trial table
    assert float(shown["id_residual_force_peak_pct_BW"]) == pytest.approx(
        100 * float(row["residual_force_peak_bw"]), abs=0.01
    )
    # Inverse dynamics of a real walk without residual reduction: large residuals, warned.
    assert float(row["residual_force_peak_bw"]) > 0.05
    assert "of body weight (above 5 %)" in row["warnings"]
    reserve = row["largest_reserve"]
    assert reserve and not reserve.startswith("pelvis")  # the pelvis's are residuals
    reserves = read_sto(out / "walker" / "walking5" / "so" / "reserves.sto")
    column = [label for label in reserves.labels if label.startswith(reserve)]
    assert len(column) == 1
    peak = np.abs(reserves.data[:, reserves.labels.index(column[0])]).max()
    assert float(row["largest_reserve_peak"]) == pytest.approx(peak, rel=1e-6)


def test_walking5_muscle_rows_without_emg(walking5):
    _, out = walking5
    rows = _read_csv(out / "report" / "muscles.csv")
    trial_dir = out / "walker" / "walking5"
    force = read_sto(trial_dir / "so" / "force.sto")
    activation = read_sto(trial_dir / "so" / "activation.sto")
    tables = {
        name: read_sto(trial_dir / "history" / f"{name}.sto")
        for name in ("activation_mod", "force_total", "dF_mod")
    }
    assert len(rows) == len(activation.labels)
    by_muscle = {row["muscle"]: row for row in rows}
    for muscle in ("soleus_r", "med_gas_l", "tib_ant_r"):
        row = by_muscle[muscle]

        def column(table, name=muscle):
            return table.data[:, table.labels.index(name)]

        assert float(row["A_peak"]) == pytest.approx(column(activation).max(), rel=1e-6)
        assert float(row["A_mod_mean"]) == pytest.approx(
            column(tables["activation_mod"]).mean(), rel=1e-6
        )
        assert float(row["F_peak"]) == pytest.approx(column(force).max(), rel=1e-6)
        assert float(row["F_dF_peak"]) == pytest.approx(
            column(tables["force_total"]).max(), rel=1e-6
        )
        d_f = column(tables["dF_mod"])
        assert float(row["dF_peak"]) == pytest.approx(
            d_f[np.argmax(np.abs(d_f))], rel=1e-6, abs=1e-9
        )
        assert math.isfinite(float(row["dF_mean"]))
    report = (out / "report" / "report.md").read_text(encoding="utf-8")
    assert "## Muscles without EMG" in report
    assert "| walker | walking5 | soleus_r |" in report  # a mapped muscle shown
    assert "| walker | walking5 | glut_max1_r |" not in report  # every muscle in the CSV only


def test_walking5_rerun_reuses_every_stage(walking5):
    """Run again unchanged into the same folder: every stage of the subject, the trial and the
    report is reused, and the session tables are those of the first run."""
    _, out = walking5
    before = {name: (out / "report" / name).read_bytes() for name in ("residuals.csv",
                                                                     "muscles.csv")}  # fmt: skip
    folder = out.parent / "lab"
    code = main(["study", "--input", str(folder), "--out", str(out), "--executor", "serial"])
    assert code == 0
    record = json.loads((out / "study.json").read_text(encoding="utf-8"))
    (trial,) = record["trials"]
    assert trial["stages"] and not any(s["ran"] for s in trial["stages"].values())
    assert not record["stages"]["report"]["ran"]
    assert trial["checks"]["warnings"]  # rebuilt from the stages' summaries
    for name, content in before.items():
        assert (out / "report" / name).read_bytes() == content


def test_subject_config_keeps_the_study_sections(tmp_path):
    folder = _folder(tmp_path, MINIMAL.replace("[subjects.P07]", 'sides = ["l"]\n[subjects.P07]'))
    session = read_session(folder / "session.toml")
    base = read_config()
    config = subject_config(session.subjects[0], base)
    assert config.compare.sides == ("l",)
    assert config.so == base.so and config.history == base.history  # untouched sections
    off = read_session(_folder(tmp_path / "off", MINIMAL + "emg = false\n") / "session.toml")
    assert off.subjects[0].emg.present == "no"


def test_measured_loads_and_renames_reach_the_subject(tmp_path):
    text = MINIMAL.replace(
        "[subjects.P07]",
        "[markers]\nLLFC = 'LKNE'\n[emg]\nside = 'left'\nrename = { 'Sensor 3' = 'TA' }\n"
        "[[loads]]\nname = 'strap'\nbody = 'tibia_r'\nchannels = ['LoadCell']\n"
        "scale = 250.0\ndirection = [0, 0, 1]\nframe = 'body'\npoint = [0.0, -0.3, 0.05]\n"
        "[subjects.P07]\nmarkers = { RLFC = 'RKNE' }",
    )
    folder = _folder(tmp_path, text)
    (spec,) = session_subjects(read_session(folder / "session.toml"), read_config())
    (load,) = spec.loads
    assert (load.name, load.body, load.channels, load.scale) == (
        "strap",
        "tibia_r",
        ("LoadCell",),
        250.0,
    )
    assert load.direction == (0.0, 0.0, 1.0) and load.point == (0.0, -0.3, 0.05)
    assert spec.markers == {"LLFC": "LKNE", "RLFC": "RKNE"}
    assert spec.channels == {"Sensor 3": "TA"} and spec.config.emg.side == "l"


def test_the_import_applies_the_renames_and_the_measured_load(tmp_path):
    """prepare_subject imports with the session's renames and [[loads]]: markers.trc and
    analog.sto carry the new names, grf.mot the load (250 N/V × 0.4 V along the tibia's z) and
    grf.xml its ExternalForce; without EMG the subject skips the EMG stage (then scaling fails
    on a one-marker C3D: recorded, not raised)."""
    from histact.study import prepare_subject

    folder = tmp_path / "lab"
    (folder / "P07").mkdir(parents=True)
    values = np.full((4 * SUBFRAMES, 2), 0.4)
    for trial in ("Cal01", "Walk01"):
        path = folder / "P07" / f"{trial}.c3d"
        write_c3d(path, [], frames=4, extra_labels=["LoadCell", "Sensor 3"],
                  extra_units=["V", "V"], extra_values=values)  # fmt: skip
    (folder / "session.toml").write_text(
        "schema = 1\n[markers]\nHEEL = 'RHEE'\n[emg]\npresent = 'no'\n"
        "rename = { 'Sensor 3' = 'R_TA' }\n"
        "[[loads]]\nname = 'strap'\nbody = 'tibia_r'\nchannels = ['LoadCell']\n"
        "scale = 250.0\ndirection = [0, 0, 1]\nframe = 'body'\npoint = [0.0, -0.3, 0.05]\n"
        "[subjects.P07]\nmass_kg = 70.0\nstatic = 'Cal01'\nmovements = { Walk01 = 'walking' }\n",
        encoding="utf-8",
    )
    (spec,) = session_subjects(read_session(folder / "session.toml"), read_config())
    record = prepare_subject(spec, read_config(), str(tmp_path / "out"))
    assert record["emg"] is False and not (tmp_path / "out" / "P07" / "emg.json").exists()
    assert record["trials"]["Walk01"]["stage"] == "scale"  # got past import and EMG
    trial = tmp_path / "out" / "P07" / "Walk01"
    assert "RHEE" in (trial / "markers.trc").read_text(encoding="utf-8").splitlines()[3]
    assert "R_TA" in read_sto(trial / "analog.sto").labels
    grf = read_sto(trial / "grf.mot")
    force = grf.data[:, [grf.labels.index(f"strap_load_v{a}") for a in "xyz"]]
    assert np.allclose(force, [0.0, 0.0, 100.0])
    assert 'ExternalForce name="strap"' in (trial / "grf.xml").read_text(encoding="utf-8")
