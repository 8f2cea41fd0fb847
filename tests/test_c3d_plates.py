"""Force plates of types 1-4 in the units their C3D declares, against ezc3d's own platform data
and against the wrench the test put on the plate (C3D files made here with ezc3d)."""

from __future__ import annotations

import numpy as np
import pytest
from c3d_builder import SUBFRAMES, PlateSpec, plate_axes, stance_wrench, type2_channels, write_c3d

from histact.errors import HistactError
from histact.importer import import_trial
from histact.io.c3d import read_c3d

FRAMES = 12
SAMPLES = FRAMES * SUBFRAMES
MM = 1e-3


def _ezc3d_platforms(path):
    import ezc3d

    return ezc3d.c3d(str(path), extract_forceplat_data=True)["data"]["platform"]


def _designed():
    force, cop_mm, free_nmm = stance_wrench(SAMPLES)
    corners = PlateSpec(2, np.zeros((1, 6)), []).corners_mm
    return force, cop_mm, free_nmm, corners


def _calibration() -> np.ndarray:
    """A non-trivial AMTI-like sensitivity inverse: N or N·mm per volt, with cross-talk."""
    rng = np.random.default_rng(7)
    gains = np.diag([520.0, 515.0, 1310.0, 380_000.0, 300_000.0, 150_000.0])
    return gains @ (np.eye(6) + rng.normal(scale=0.02, size=(6, 6)))


def _assert_wrench(plate, force, cop_mm, free_nmm, loaded, rtol=1e-5):
    peak = np.abs(force).max()
    np.testing.assert_allclose(plate.force, force, atol=rtol * peak)
    np.testing.assert_allclose(plate.centre_of_pressure[loaded], cop_mm[loaded] * MM, atol=1e-6)
    np.testing.assert_allclose(
        plate.free_moment[loaded], free_nmm[loaded] * MM, atol=rtol * np.abs(free_nmm).max() * MM
    )


def _assert_equals_ezc3d(plate, platform, loaded, moment_sign=1.0):
    np.testing.assert_allclose(plate.force, platform["force"].T, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        plate.moment, moment_sign * platform["moment"].T * MM, rtol=1e-12, atol=1e-12
    )
    np.testing.assert_allclose(
        plate.centre_of_pressure[loaded], platform["center_of_pressure"].T[loaded] * MM, rtol=1e-12
    )
    np.testing.assert_allclose(
        plate.free_moment[loaded], platform["Tz"].T[loaded] * MM, rtol=1e-12, atol=1e-12
    )


def _wrench_identity(plate):
    loaded = plate.loaded
    rebuilt = plate.free_moment[loaded] + np.cross(
        plate.centre_of_pressure[loaded] - plate.centre, plate.force[loaded]
    )
    np.testing.assert_allclose(
        rebuilt, plate.moment[loaded], atol=1e-9 * np.abs(plate.moment).max()
    )


def test_type4_plate_in_volts_equals_ezc3d_and_the_wrench_put_on_it(tmp_path):
    force, cop, free, corners = _designed()
    calibration = _calibration()
    channels = type2_channels(corners, (0.5, -1.0, -41.0), force, cop, free)
    volts = np.linalg.solve(calibration, channels.T).T
    assert 0.05 < np.abs(volts).max() < 10.0  # amplifier range: volts, not newtons
    path = write_c3d(
        tmp_path / "vicon_type4.c3d",
        [PlateSpec(4, volts, ["V"] * 6, origin_mm=(0.5, -1.0, -41.0), calibration=calibration)],
        frames=FRAMES,
    )
    trial = read_c3d(path, frame="lab")
    (plate,) = trial.plates
    (platform,) = _ezc3d_platforms(path)
    assert plate.type == 4 and plate.channel_units == ("V",) * 6
    np.testing.assert_allclose(plate.calibration_matrix, calibration, rtol=1e-6)  # float32 file
    loaded = plate.loaded
    assert 0.6 < loaded.mean() < 0.85
    _assert_equals_ezc3d(plate, platform, loaded)
    _assert_wrench(plate, force, cop, free, loaded)
    _wrench_identity(plate)
    # import writes it: grf.mot holds the same numbers; trial.json says how it was calibrated
    imported = import_trial(read_c3d(path))
    summary = imported.record["plates"][0]
    assert summary["calibrated_by"] == "FORCE_PLATFORM:CAL_MATRIX"
    assert summary["channel_units"] == ["V"] * 6
    column = imported.grf.labels.index("1_ground_force_vy")  # model frame: lab z is y
    np.testing.assert_allclose(imported.grf.data[:, column], plate.force[:, 2])


def test_type2_plate_equals_ezc3d_and_converts_moment_units(tmp_path):
    force, cop, free, corners = _designed()
    channels = type2_channels(corners, (0.0, 0.0, -40.0), force, cop, free)
    nmm = read_c3d(
        write_c3d(tmp_path / "nmm.c3d", [PlateSpec(2, channels, ["N"] * 3 + ["N.mm"] * 3)],
                  frames=FRAMES),
        frame="lab",
    ).plates[0]  # fmt: skip
    (platform,) = _ezc3d_platforms(tmp_path / "nmm.c3d")
    _assert_equals_ezc3d(nmm, platform, nmm.loaded)
    _assert_wrench(nmm, force, cop, free, nmm.loaded)
    # The same plate with its moments in N·m and its forces in kN: the same wrench in SI.
    scaled = channels * np.array([1e-3] * 3 + [1e-3] * 3)
    other = read_c3d(
        write_c3d(tmp_path / "knm.c3d", [PlateSpec(2, scaled, ["kN"] * 3 + ["N m"] * 3)],
                  frames=FRAMES),
        frame="lab",
    ).plates[0]  # fmt: skip
    np.testing.assert_array_equal(other.loaded, nmm.loaded)
    for name in ("force", "moment", "centre_of_pressure", "free_moment"):
        reference = getattr(nmm, name)
        np.testing.assert_allclose(
            getattr(other, name), reference, atol=1e-6 * np.abs(reference).max(), err_msg=name
        )
    _wrench_identity(other)


def test_type1_plate_equals_ezc3d_with_the_moment_from_its_centre_of_pressure(tmp_path):
    force, cop, free, corners = _designed()
    axes = plate_axes(corners)
    centre = corners.mean(axis=0)
    force_raw = force @ axes
    cop_raw = (cop - centre) @ axes  # plate axes, about the surface centre
    tz_raw = free @ axes
    channels = np.column_stack([force_raw, cop_raw[:, :2], tz_raw[:, 2]])
    path = write_c3d(
        tmp_path / "type1.c3d",
        [PlateSpec(1, channels, ["N", "N", "N", "mm", "mm", "Nmm"])],
        frames=FRAMES,
    )
    (plate,) = read_c3d(path, frame="lab").plates
    (platform,) = _ezc3d_platforms(path)
    loaded = plate.loaded
    # ezc3d 1.7's type-1 moment is −(r × F + T); its force, CoP and Tz are the plate's.
    _assert_equals_ezc3d(plate, platform, loaded, moment_sign=-1.0)
    _assert_wrench(plate, force, cop, free, loaded)
    _wrench_identity(plate)


def test_type3_kistler_plate_equals_ezc3d(tmp_path):
    rng = np.random.default_rng(3)
    t = np.linspace(0, 1, SAMPLES)[:, None]
    vertical = 180.0 * np.sin(np.pi * t) * np.array([[1.0, 1.2, 0.8, 1.1]])
    shear = 10.0 * np.sin(np.pi * t) * rng.normal(size=(1, 4))
    # fx12 fx34 fy14 fy23 fz1..fz4 (N); Kistler's z points down: a load gives negative fz
    channels = np.hstack([shear, -vertical])
    path = write_c3d(
        tmp_path / "type3.c3d",
        [PlateSpec(3, channels, ["N"] * 8, origin_mm=(120.0, 200.0, -45.0))],
        frames=FRAMES,
    )
    (plate,) = read_c3d(path, frame="lab").plates
    (platform,) = _ezc3d_platforms(path)
    assert plate.type == 3 and len(plate.channels) == 8
    assert plate.loaded.mean() > 0.5
    _assert_equals_ezc3d(plate, platform, plate.loaded)
    _wrench_identity(plate)
    # the vertical force is the sum of the four vertical sensors
    np.testing.assert_allclose(plate.force[:, 2], vertical.sum(axis=1), rtol=1e-6)


@pytest.mark.parametrize(
    ("plate", "message"),
    [
        (PlateSpec(4, np.ones((SAMPLES, 6)), ["V"] * 6), "type 4 but FORCE_PLATFORM:CAL_MATRIX"),
        (PlateSpec(2, np.ones((SAMPLES, 6)), ["V"] * 6), "needs its calibration matrix"),
        (PlateSpec(1, np.ones((SAMPLES, 6)), ["N"] * 3 + ["mV"] * 3), "needs its calibration"),
        (PlateSpec(2, np.ones((SAMPLES, 6)), ["N"] * 3 + ["furlong"] * 3), "not a moment unit"),
        (PlateSpec(2, np.ones((SAMPLES, 6)), ["N", "kN", "N"] + ["Nmm"] * 3), "different units"),
        (PlateSpec(5, np.ones((SAMPLES, 6)), ["N"] * 6), "of type 5; histact reads types 1"),
        (PlateSpec(3, np.ones((SAMPLES, 6)), ["N"] * 6), r"type 3 \(8 channels\)"),
    ],
)
def test_unreadable_plates_fail_naming_the_file_and_plate(tmp_path, plate, message):
    if plate.type == 4:  # a type-4 plate without a CAL_MATRIX entry for it
        second = PlateSpec(2, np.ones((SAMPLES, 6)), ["N"] * 3 + ["Nmm"] * 3, calibration=np.eye(6))
        plates, number = [second, plate], 2
    else:
        plates, number = [plate], 1
    path = write_c3d(tmp_path / "bad.c3d", plates, frames=FRAMES)
    if plate.type == 4:
        import ezc3d

        c3d = ezc3d.c3d(str(path))
        c3d["parameters"]["FORCE_PLATFORM"]["CAL_MATRIX"]["value"] = np.eye(6)[:, :, None]
        c3d.write(str(path))
    with pytest.raises(HistactError, match=message) as caught:
        read_c3d(path)
    assert caught.value.source == str(path)
    assert f"force plate {number}" in caught.value.message


def test_import_and_inspect_accept_a_vicon_type4_session_in_volts(tmp_path, capsys):
    from histact.cli import main
    from histact.io.sto import read_sto

    force, cop, free, corners = _designed()
    calibration = _calibration()
    volts = np.linalg.solve(calibration, type2_channels(corners, (0, 0, -40), force, cop, free).T)
    spec = PlateSpec(4, volts.T, ["V"] * 6, calibration=calibration)
    path = write_c3d(tmp_path / "session.c3d", [spec, spec], frames=FRAMES)
    assert main(["inspect", str(path)]) == 0
    assert "force plates:  1 (type 4), 2 (type 4)" in capsys.readouterr().out
    assert main(["import", str(path), "--out", str(tmp_path / "out"), "--frame", "lab"]) == 0
    grf = read_sto(tmp_path / "out" / "grf.mot")
    for number in (1, 2):
        columns = [grf.labels.index(f"{number}_ground_force_v{a}") for a in "xyz"]
        np.testing.assert_allclose(grf.data[:, columns], force, atol=1e-5 * np.abs(force).max())
