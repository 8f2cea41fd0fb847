"""``histact validate seeds``: every row of the validation table is a test, and the command."""

from __future__ import annotations

import csv
import dataclasses
import itertools
import json

import pytest

from histact.cli import main
from histact.errors import HistactError
from histact.muscle import validation
from histact.muscle.validation import (
    CSV_COLUMNS,
    SEED_APLYSIA,
    SEED_MCGOWAN,
    SEED_SANDERCOCK,
    SEED_VAN_INGEN_SCHENAU,
)


@pytest.fixture(scope="module")
def mcgowan():
    return validation.mcgowan2010_checks()


@pytest.fixture(scope="module")
def van_ingen_schenau():
    return validation.van_ingen_schenau_1988_checks()


@pytest.fixture(scope="module")
def sandercock():
    return validation.sandercock_heckman_1997_checks()


@pytest.fixture(scope="module")
def aplysia():
    return validation.aplysia_i1i3_checks()


@pytest.fixture(scope="module")
def reports(mcgowan, van_ingen_schenau, sandercock, aplysia):
    return [mcgowan, van_ingen_schenau, sandercock, aplysia]


def find(report, words):
    matches = [c for c in report.checks if words in c.check]
    assert len(matches) == 1, f"{words!r} matches {len(matches)} checks"
    return matches[0]


# --------------------------------------------------------------------------- 000 McGowan 2010


def test_mcgowan_depression_is_linear_in_distance(mcgowan):
    check = find(mcgowan, "linearly with shortening distance")
    assert check.passed and check.seed == SEED_MCGOWAN
    assert check.values["r_squared"] >= 0.98
    depression = check.values["depression"]
    assert all(b > a for a, b in itertools.pairwise(depression))
    assert 0.1 < depression[0] < depression[-1] < 0.15 * 22.4  # a few % of F_max, not zero


def test_mcgowan_depression_falls_with_speed(mcgowan):
    check = find(mcgowan, "falls as speed rises")
    depression = check.values["depression"]
    assert check.passed
    assert all(b < a for a, b in itertools.pairwise(depression))
    assert depression[-1] < 0.3 * depression[0]  # 256 mm/s: little work, little depression


def test_mcgowan_depression_equals_c_times_net_work_at_every_step(mcgowan):
    check = find(mcgowan, "c·W_net at every step")
    assert check.passed and check.values["max_deviation"] <= 1e-9


def test_mcgowan_measured_deficit_matches_c_times_net_work(mcgowan):
    check = find(mcgowan, "deficit vs c·W_net")
    assert check.passed
    assert all(0.95 <= r <= 1.05 for r in check.values["ratio"])


def test_mcgowan_knee_extension_reduces_the_isometric_torque_by_3_to_10_percent(mcgowan):
    check = find(mcgowan, "knee extension 100° to 60°")
    assert check.passed and check.seed == SEED_MCGOWAN
    assert 3.0 <= check.values["reduction_percent"] <= 10.0  # seed: 6.0 % (6.5 % measured)
    torque, reference = check.values["steady_torque"], check.values["reference_torque"]
    assert 100.0 * (1.0 - torque / reference) == pytest.approx(check.values["reduction_percent"])
    by_speed = check.values["reduction_by_speed"]
    # Faster extension, less force while shortening, less work, less depression (as Fig. 3B).
    assert by_speed[20.0] > by_speed[60.0] > by_speed[240.0] > 0.0
    # The printed c unscaled: about c × the ~21 mm muscle-tendon shortening, outside the range.
    assert check.values["unscaled_reduction_percent"] > 10.0
    assert f"{check.values['reduction_percent']:.2f} %" in check.obtained
    assert any("scaled_to" in note for note in mcgowan.notes)
    assert "mcgowan2010_knee_extension.png" in mcgowan.figures


def test_knee_extension_c_is_scaled_to_each_quadriceps_fibre_length(mcgowan):
    """c' = 9.43 N/J × 36 mm / l_opt (rect_fem_r 114 mm, vas_int_r 107 mm in default.osim);
    the extension does tens of joules of work, the isometric reference none."""
    values = find(mcgowan, "knee extension 100° to 60°").values
    optimal = {"rect_fem_r": 0.114, "vas_int_r": 0.107}
    assert values["c_fd"] == pytest.approx({k: 9.43 * 0.036 / v for k, v in optimal.items()})
    assert all(work > 1.0 for work in values["net_work_at_end"].values())
    assert values["reference_net_work"] == {"rect_fem_r": 0.0, "vas_int_r": 0.0}


# --------------------------------------------------------------------------- 002 van Ingen Schenau


@pytest.mark.parametrize(
    ("number", "computed", "reproduced"),
    [(1, 3.068, True), (2, 3.348, True), (3, 3.554, False), (4, 3.063, True)],
)
def test_series_element_extension_at_f0(van_ingen_schenau, number, computed, reproduced):
    check = find(van_ingen_schenau, f"extension at F_o, muscle {number}")
    assert check.values["computed"] == pytest.approx(computed, abs=5e-4)
    assert check.values["reproduced"] is reproduced
    assert check.passed  # muscle 3: an explained discrepancy of the paper, shown beside it
    if not reproduced:
        assert "not reproduced" in check.obtained and "1.80 N" in check.obtained
        assert any(f"muscle {number}" in note for note in van_ingen_schenau.notes)


def test_table_1_agrees_with_the_text(van_ingen_schenau):
    check = find(van_ingen_schenau, "agree with the text")
    assert check.passed
    assert check.values["mean_stiffness"] == pytest.approx(8.325e5)
    assert check.values["mean_optimal_length"] == pytest.approx(47.8e-3)


@pytest.mark.parametrize("number", [1, 2, 3, 4])
def test_eccentric_concentric_ramp_at_1_ms(van_ingen_schenau, number):
    check = find(van_ingen_schenau, f"1 ms steps, muscle {number}")
    assert check.passed
    assert max(check.values["max_difference"].values()) <= 1e-4
    assert check.values["peak"] > 1.2  # the eccentric phase is really simulated


# --------------------------------------------------------------------------- 003 Sandercock 1997


@pytest.mark.parametrize("label", ["(linear SE)", "f_el = 0.5 P_o", "f_el = 1 P_o"])
def test_inverse_activation_round_trip(sandercock, label):
    check = find(sandercock, label)
    assert check.seed == SEED_SANDERCOCK and check.passed
    assert check.values["error_rk4"] <= 1e-6
    assert check.values["error_ivp"] <= 1e-6


# --------------------------------------------------------------------------- 004 Aplysia I1/I3


def test_aplysia_steady_force_follows_force_frequency(aplysia):
    check = find(aplysia, "follows u_f")
    assert check.seed == SEED_APLYSIA and check.passed
    assert check.values["correlation"] >= 0.98
    force, drive = check.values["relative_force"], check.values["relative_drive"]
    assert all(b >= a for a, b in itertools.pairwise(force))
    assert abs(force[3] - drive[3]) < 0.1  # 20 Hz


def test_aplysia_force_saturates_from_26_hz(aplysia):
    check = find(aplysia, "saturates")
    assert check.passed and check.values["first_saturated_hz"] == 26.0


def test_aplysia_time_constants(aplysia):
    rise = find(aplysia, "force-rise time constant")
    relax = find(aplysia, "relaxation time constant")
    assert rise.passed and relax.passed
    assert rise.values["tau_rise"] == pytest.approx(0.60, rel=0.05)
    assert relax.values["tau_relax"] == pytest.approx(4.0, rel=0.05)
    assert rise.values["force_63_percent_s"] > 0.6  # the force itself lags τ (threshold, SE)


# --------------------------------------------------------------------------- the command


def test_validate_seeds_writes_table_figures_and_parameters(reports, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("histact.cli.validate.run_checks", lambda only: reports)
    out = tmp_path / "out"
    assert main(["validate", "seeds", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    total = sum(len(r.checks) for r in reports)
    assert f"{total} of {total} checks pass" in printed
    with open(out / "validation.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) == total and {r["pass"] for r in rows} == {"true"}
    assert {r["seed"] for r in rows} == {
        SEED_MCGOWAN,
        SEED_VAN_INGEN_SCHENAU,
        SEED_SANDERCOCK,
        SEED_APLYSIA,
    }
    for report in reports:
        for name in report.figures:
            assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    parameters = json.loads((out / "validation_parameters.json").read_text())
    assert parameters[SEED_APLYSIA]["unit"]["activation_dynamics"]["time_constant"] == 0.60
    assert "knee extension" in (out / "validation_notes.txt").read_text()
    assert parameters[SEED_MCGOWAN]["knee_extension"]["quadriceps"] == ["rect_fem_r", "vas_int_r"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging left behind


def test_write_report_is_all_or_none(reports, tmp_path, monkeypatch):
    """A failure while writing leaves no directory (or the old files) and no staging behind."""
    out = tmp_path / "new"
    real = validation.Path.write_bytes
    calls = []

    def failing(self, data):
        calls.append(self.name)
        if len(calls) == 3:
            raise OSError("disk full")
        return real(self, data)

    monkeypatch.setattr(validation.Path, "write_bytes", failing)
    with pytest.raises(HistactError, match="disk full"):  # one line naming the target
        validation.write_report(reports, out)
    assert not out.exists() and list(tmp_path.iterdir()) == []
    existing = tmp_path / "old"
    existing.mkdir()
    (existing / "validation.csv").write_text("old table")
    calls.clear()
    with pytest.raises(HistactError, match="disk full"):
        validation.write_report(reports, existing)
    assert (existing / "validation.csv").read_text() == "old table"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old"]
    monkeypatch.undo()
    written = validation.write_report(reports, existing)
    assert {p.name for p in existing.iterdir()} == {p.name for p in written}


def test_validate_seeds_exit_code_1_when_a_check_fails(reports, tmp_path, monkeypatch, capsys):
    broken = dataclasses.replace(reports[0], checks=list(reports[0].checks))
    broken.checks[0] = dataclasses.replace(broken.checks[0], passed=False)
    monkeypatch.setattr("histact.cli.validate.run_checks", lambda only: [broken])
    assert main(["validate", "seeds", "--out", str(tmp_path)]) == 1
    assert "FAIL" in capsys.readouterr().out
    assert "false" in (tmp_path / "validation.csv").read_text()


def test_validate_seeds_refuses_a_file_as_output_directory(reports, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("histact.cli.validate.run_checks", lambda only: reports[:1])
    target = tmp_path / "taken"
    target.write_text("not a directory")
    assert main(["validate", "seeds", "--out", str(target)]) == 2
    assert "not a directory" in capsys.readouterr().err
    assert target.read_text() == "not a directory"


def test_validate_seeds_only_runs_the_named_seed_end_to_end(tmp_path, capsys):
    out = tmp_path / "aplysia"
    assert main(["validate", "seeds", "--only", "aplysia", "--out", str(out)]) == 0
    assert "4 of 4 checks pass" in capsys.readouterr().out
    with open(out / "validation.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert {r["seed"] for r in rows} == {SEED_APLYSIA} and len(rows) == 4
    assert (out / "aplysia_i1i3.png").read_bytes()[:4] == b"\x89PNG"


def test_validate_without_target_prints_help(capsys):
    assert main(["validate"]) == 2
    assert "seeds" in capsys.readouterr().out


def test_run_checks_rejects_unknown_seeds():
    with pytest.raises(validation.HistactError, match="unknown seed"):
        validation.run_checks(["kosterina2013"])


def test_validate_seeds_help_documents_the_outputs(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["validate", "seeds", "--help"])
    assert stop.value.code == 0
    text = capsys.readouterr().out
    assert "validation.csv" in text and "--out" in text and "--only" in text
