"""Subject data in the C3D: Vicon's PROCESSING:Bodymass (kg) and Height (mm), read by
read_c3d, recorded by import in trial.json and read back (C3Ds made here with ezc3d)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from c3d_builder import SUBFRAMES, write_c3d

from histact.cli import main
from histact.errors import HistactError
from histact.importer import imported_subject_data
from histact.io.c3d import read_c3d, read_subject_data

FRAMES = 4


def _trial(tmp_path, processing, name="trial.c3d"):
    return write_c3d(
        tmp_path / name,
        [],
        frames=FRAMES,
        extra_labels=["EMG1"],
        extra_units=["V"],
        extra_values=np.zeros((FRAMES * SUBFRAMES, 1)),
        processing=processing,
    )


def test_body_mass_and_height_are_read_recorded_and_read_back(tmp_path):
    path = _trial(tmp_path, {"Bodymass": 71.5, "Height": 1783.0, "LLegLength": 910.0})
    subject = read_c3d(path).subject
    assert subject.mass_kg == pytest.approx(71.5, rel=1e-7)  # float32 in the file
    assert subject.height_m == pytest.approx(1.783, rel=1e-7)
    assert read_subject_data(path) == subject
    assert main(["import", str(path), "--out", str(tmp_path / "out")]) == 0
    record = json.loads((tmp_path / "out" / "trial.json").read_text(encoding="utf-8"))
    assert record["subject"]["mass_kg"] == subject.mass_kg
    assert record["subject"]["height_m"] == subject.height_m
    assert "PROCESSING:Bodymass" in record["subject"]["source"]
    assert imported_subject_data(tmp_path / "out") == subject


def test_absent_or_unset_measurements_are_none(tmp_path):
    assert read_subject_data(_trial(tmp_path, None, "none.c3d")).mass_kg is None
    unset = read_subject_data(_trial(tmp_path, {"Bodymass": 0.0, "Height": 1650.0}, "zero.c3d"))
    assert unset.mass_kg is None and unset.height_m == pytest.approx(1.65, rel=1e-7)
    with pytest.raises(HistactError, match="no such file"):
        imported_subject_data(tmp_path / "nowhere")
    with pytest.raises(HistactError, match="not a C3D file"):
        (tmp_path / "text.c3d").write_text("not a c3d at all" * 100)
        read_subject_data(tmp_path / "text.c3d")


def test_walking5_states_no_subject_data(reference_dir):
    subject = read_subject_data(reference_dir / "c3d" / "walking5.c3d")
    assert subject.mass_kg is None and subject.height_m is None


def _relabelled(path, labels):
    """``path`` with its POINT:LABELS replaced (ezc3d, in place)."""
    import ezc3d

    c3d = ezc3d.c3d(str(path))
    c3d["parameters"]["POINT"]["LABELS"]["value"] = list(labels)
    c3d.write(str(path))
    return path


def test_vicon_subject_prefixes_are_removed_from_marker_labels(tmp_path):
    """Vicon Nexus writes 'Subject01:HEEL': read as HEEL, with a note saying so; the import's
    markers.trc holds the same marker, values unchanged."""
    plain = _trial(tmp_path, {}, "plain.c3d")
    prefixed = _relabelled(_trial(tmp_path, {}, "prefixed.c3d"), ["Subject01:HEEL"])
    a, b = read_c3d(plain), read_c3d(prefixed)
    assert b.markers.labels == a.markers.labels == ("HEEL",)
    np.testing.assert_array_equal(b.markers.positions, a.markers.positions)
    (note,) = [w for w in b.warnings if "prefix" in w]
    assert "'Subject01:' removed" in note
    assert not [w for w in a.warnings if "prefix" in w]
    assert main(["import", str(prefixed), "--out", str(tmp_path / "out")]) == 0
    trc = (tmp_path / "out" / "markers.trc").read_text(encoding="utf-8")
    assert "HEEL" in trc and "Subject01" not in trc


def test_two_subjects_prefixes_are_kept():
    from histact.io.c3d import without_subject_prefix

    assert without_subject_prefix(["A:LASI", "B:LASI"]) == (("A:LASI", "B:LASI"), "")
    assert without_subject_prefix(["A:LASI", "LASI"]) == (("A:LASI", "LASI"), "")  # collide
    assert without_subject_prefix(["A:LASI", "*12"]) == (("LASI", "*12"), "A:")
    assert without_subject_prefix(["LASI", "RASI"]) == (("LASI", "RASI"), "")


def test_a_sessions_marker_renames_of_prefixed_labels_still_apply():
    """A session written for the prefixed labels ('Subject01:LKNE' = 'RKNE') renames the
    marker the import now reads without the prefix; a rename of the bare label wins."""
    from histact.session import _renamed, _unprefixed

    renames = _unprefixed({"Subject01:LKNE": "RKNE", "Subject01:HEEL": "X", "HEEL": "RHEE"})
    assert _renamed(("LKNE", "HEEL", "LASI"), renames) == ("RKNE", "RHEE", "LASI")
    assert _renamed(("Subject01:LKNE",), renames) == ("RKNE",)
