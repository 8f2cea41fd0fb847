"""`histact history --opensim-so`: on real OpenSim 4.6 StaticOptimization + MuscleAnalysis runs.

The module fixture runs OpenSim's AnalyzeTool (StaticOptimization and MuscleAnalysis in one
run, as a user would) on arm26 with arm26_motion.mot over 0-0.3 s, twice: on the model as
distributed, and on a copy whose tendons are (almost) rigid and whose default activation is 1,
the case where MuscleAnalysis's active fiber force must equal the f_lv reconstructed from the
static-optimization force; and once more on the whole 1 s trial, where OpenSim's fiber
equilibrium fails at one frame.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from histact.cli import main
from histact.errors import HistactError
from histact.history import read_opensim_so
from histact.io.sto import read_sto, write_sto
from histact.tables import TimeSeriesTable

FINAL_TIME = 0.3
ARM26_MUSCLES = ("TRIlong", "TRIlat", "TRImed", "BIClong", "BICshort", "BRA")
RIGID_TENDON_STRAIN = 1e-6  # Thelen2003 FmaxTendonStrain: tendon stretch at F_max (a ratio)


def run_static_optimization_and_muscle_analysis(
    opensim, model_file, motion_file, results_dir, final_time=FINAL_TIME
):
    """OpenSim's AnalyzeTool with a StaticOptimization and a MuscleAnalysis, as in the GUI."""
    tool = opensim.AnalyzeTool()
    tool.setName("arm26")
    tool.setModelFilename(str(model_file))
    tool.setCoordinatesFileName(str(motion_file))
    tool.setLowpassCutoffFrequency(6.0)
    tool.setInitialTime(0.0)
    tool.setFinalTime(final_time)
    tool.setResultsDir(str(results_dir))
    tool.setSolveForEquilibrium(True)  # MuscleAnalysis fiber states follow the motion
    static_optimization = opensim.StaticOptimization()
    static_optimization.setStartTime(0.0)
    static_optimization.setEndTime(final_time)
    static_optimization.setUseModelForceSet(True)
    static_optimization.setActivationExponent(2.0)
    tool.getAnalysisSet().cloneAndAppend(static_optimization)
    muscle_analysis = opensim.MuscleAnalysis()
    muscle_analysis.setStartTime(0.0)
    muscle_analysis.setEndTime(final_time)
    muscle_analysis.setComputeMoments(False)
    tool.getAnalysisSet().cloneAndAppend(muscle_analysis)
    setup = results_dir / "analyze_setup.xml"
    results_dir.mkdir(parents=True, exist_ok=True)
    tool.printToXML(str(setup))
    opensim.AnalyzeTool(str(setup)).run()
    return results_dir


@pytest.fixture(scope="module")
def opensim_runs(reference_dir, tmp_path_factory):
    opensim = pytest.importorskip("opensim")
    opensim.Logger.removeFileSink()  # no opensim.log in the working directory
    level = opensim.Logger.getLevelString()
    opensim.Logger.setLevelString("error")
    root = tmp_path_factory.mktemp("opensim_so")
    model = reference_dir / "models" / "arm26.osim"
    motion = reference_dir / "models" / "arm26_motion.mot"
    try:
        as_given = run_static_optimization_and_muscle_analysis(
            opensim, model, motion, root / "arm26"
        )
        rigid_model = opensim.Model(str(model))
        for index in range(rigid_model.getMuscles().getSize()):
            muscle = opensim.Thelen2003Muscle.safeDownCast(rigid_model.getMuscles().get(index))
            muscle.set_FmaxTendonStrain(RIGID_TENDON_STRAIN)  # Thelen2003 has no rigid mode
            muscle.setDefaultActivation(1.0)  # the activation MuscleAnalysis analyses
        rigid_file = root / "arm26_rigid_tendon.osim"
        rigid_model.printToXML(str(rigid_file))
        rigid = run_static_optimization_and_muscle_analysis(
            opensim, rigid_file, motion, root / "rigid"
        )
        whole = run_static_optimization_and_muscle_analysis(
            opensim, model, motion, root / "whole", final_time=1.0
        )
    finally:
        opensim.Logger.setLevelString(level)
    return {"as_given": as_given, "rigid": rigid, "whole": whole}


def test_opensim_writes_the_files_the_reader_expects(opensim_runs):
    names = {p.name for p in opensim_runs["as_given"].iterdir()}
    for suffix in (
        "StaticOptimization_activation",
        "StaticOptimization_force",
        "MuscleAnalysis_FiberLength",
        "MuscleAnalysis_FiberVelocity",
        "MuscleAnalysis_PennationAngle",
        "MuscleAnalysis_Length",
        "MuscleAnalysis_ActiveFiberForce",
        "MuscleAnalysis_PassiveFiberForce",
    ):
        assert f"arm26_{suffix}.sto" in names


def test_table_reproduces_the_static_optimization_force(opensim_runs):
    run = opensim_runs["as_given"]
    table = read_opensim_so(run / "arm26", run).table
    force = read_sto(run / "arm26_StaticOptimization_force.sto")
    assert table.muscles == ARM26_MUSCLES and table.n_frames == force.time.size > 30
    np.testing.assert_array_equal(table.time, force.time)
    # OpenSim SO: F* = A * (rigid-tendon active fiber force along the tendon at A = 1).
    rebuilt = table.activation * table.f_lv * table.cos_alpha + table.passive_force
    np.testing.assert_allclose(rebuilt, table.force, rtol=1e-12)
    assert np.all(table.passive_force == 0.0)
    assert np.all((table.cos_alpha > 0.9) & (table.cos_alpha <= 1.0))
    np.testing.assert_array_equal(
        table.fiber_length, read_sto(run / "arm26_MuscleAnalysis_FiberLength.sto").data
    )
    np.testing.assert_allclose(table.mt_velocity, np.gradient(table.mt_length, table.time, axis=0))
    # f_lv is F_max*f_L*f_V: below 1.3*F_max for these slow movements, and positive.
    f_max = np.array([798.52, 624.3, 624.3, 624.3, 435.56, 987.26])
    assert np.all(table.f_lv > 0.3 * f_max) and np.all(table.f_lv < 1.3 * f_max)


def test_f_lv_matches_opensim_active_fiber_force_with_a_rigid_tendon(opensim_runs):
    """With a (nearly) rigid tendon and analysed activation 1, MuscleAnalysis's
    ActiveFiberForce is F_max*f_L*f_V at the rigid-tendon fiber state static optimization
    used, so it must equal the reconstructed f_lv; the tolerance 1e-5 covers the residual
    tendon strain (1e-6 at F_max; the relative difference, about 3e-6 here, scales with it)."""
    run = opensim_runs["rigid"]
    table = read_opensim_so(run / "arm26", run).table
    active = read_sto(run / "arm26_MuscleAnalysis_ActiveFiberForce.sto")
    along_tendon = read_sto(run / "arm26_MuscleAnalysis_ActiveFiberForceAlongTendon.sto")
    assert active.labels == along_tendon.labels == table.muscles
    relative = np.abs(table.f_lv - active.data) / active.data
    assert relative.max() < 1e-5
    relative = np.abs(table.f_lv * table.cos_alpha - along_tendon.data) / along_tendon.data
    assert relative.max() < 1e-5


def test_history_on_opensim_results_is_sane(opensim_runs, tmp_path, capsys):
    run = opensim_runs["as_given"]
    table = read_opensim_so(run / "arm26", run).table
    out = tmp_path / "kosterina"
    assert (
        main(
            [
                "history",
                "--opensim-so",
                str(run / "arm26"),
                "--muscle-analysis",
                str(run),
                "--plugin",
                "kosterina2013",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    capsys.readouterr()
    outputs = {
        name: read_sto(out / f"{name}.sto")
        for name in ("activation_mod", "dF_mod", "work", "force_total")
    }
    for sto in outputs.values():
        assert sto.labels == ARM26_MUSCLES
        np.testing.assert_array_equal(sto.time, table.time)
        assert np.all(np.isfinite(sto.data))
    activation_mod = outputs["activation_mod"].data
    assert np.all((activation_mod >= 0) & (activation_mod <= 1))
    np.testing.assert_array_equal(outputs["force_total"].data, table.force)  # c = 1
    work = outputs["work"].data
    assert np.all(work[0] == 0.0)
    # The elbow flexes: the triceps lengthen (work done on them, enhancement, less
    # activation needed), the biceps and brachialis shorten (depression, more activation).
    stretched = np.array([m.startswith("TRI") for m in ARM26_MUSCLES])
    assert np.all(work[-1, stretched] > 0) and np.all(work[-1, ~stretched] < 0)
    assert np.all(activation_mod[-1, stretched] < table.activation[-1, stretched])
    assert np.all(activation_mod[-1, ~stretched] > table.activation[-1, ~stretched])
    record = json.loads((out / "plugin.json").read_text())
    assert record["inputs"]["kind"] == "OpenSim StaticOptimization + MuscleAnalysis"
    assert record["inputs"]["files"]["pennation_angle"].endswith(
        "arm26_MuscleAnalysis_PennationAngle.sto"
    )

    out = tmp_path / "mcgowan"
    assert (
        main(
            [
                "history",
                "--opensim-so",
                str(run / "arm26"),
                "--muscle-analysis",
                str(run / "arm26"),
                "--plugin",
                "mcgowan2010",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    dF = read_sto(out / "dF_mod.sto").data
    assert np.all(dF <= 0.0)  # depression only
    biceps = ARM26_MUSCLES.index("BIClong")  # shortening and active (A > 0.05) late in the trial
    assert dF[-1, biceps] < -1.0
    assert np.all(dF[:, [ARM26_MUSCLES.index(m) for m in ("TRIlong", "TRIlat", "TRImed")]] == 0)


def copy_run(opensim_runs, tmp_path):
    return shutil.copytree(opensim_runs["as_given"], tmp_path / "run")


def test_pennation_in_degrees_is_converted(opensim_runs, tmp_path):
    run = copy_run(opensim_runs, tmp_path)
    path = run / "arm26_MuscleAnalysis_PennationAngle.sto"
    radians = read_sto(path)
    reference = read_opensim_so(run / "arm26", run).table
    write_sto(
        path,
        TimeSeriesTable(
            time=radians.time, labels=radians.labels, data=np.rad2deg(radians.data), in_degrees=True
        ),
    )
    np.testing.assert_allclose(
        read_opensim_so(run / "arm26", run).table.cos_alpha, reference.cos_alpha, rtol=1e-14
    )
    write_sto(
        path,
        TimeSeriesTable(
            time=radians.time,
            labels=radians.labels,
            data=np.rad2deg(radians.data),
            in_degrees=False,
        ),
    )
    with pytest.raises(HistactError) as raised:
        read_opensim_so(run / "arm26", run)
    assert raised.value.source == str(path) and "are they degrees" in raised.value.message


def drop_column(path, label):
    table = read_sto(path)
    keep = [i for i, name in enumerate(table.labels) if name != label]
    write_sto(
        path,
        TimeSeriesTable(
            time=table.time,
            labels=tuple(table.labels[i] for i in keep),
            data=table.data[:, keep],
            in_degrees=table.in_degrees,
        ),
    )


def shift_time(path, shift):
    table = read_sto(path)
    write_sto(
        path,
        TimeSeriesTable(
            time=table.time + shift,
            labels=table.labels,
            data=table.data,
            in_degrees=table.in_degrees,
        ),
    )


def freeze_fibers(path):
    table = read_sto(path)
    write_sto(
        path,
        TimeSeriesTable(time=table.time, labels=table.labels, data=np.full_like(table.data, 0.1)),
    )


@pytest.mark.parametrize(
    ("damage", "bad_file", "says"),
    [
        (
            lambda run: (run / "arm26_MuscleAnalysis_FiberVelocity.sto").unlink(),
            "arm26_MuscleAnalysis_FiberVelocity.sto",
            "no such file",
        ),
        (
            lambda run: drop_column(run / "arm26_MuscleAnalysis_Length.sto", "BRA"),
            "arm26_MuscleAnalysis_Length.sto",
            "muscles differ from arm26_MuscleAnalysis_FiberLength",
        ),
        (
            lambda run: drop_column(run / "arm26_StaticOptimization_force.sto", "BICshort"),
            "arm26_StaticOptimization_force.sto",
            "no column for muscle(s) BICshort",
        ),
        (
            lambda run: shift_time(run / "arm26_MuscleAnalysis_Length.sto", 0.01),
            "arm26_MuscleAnalysis_Length.sto",
            "times differ from",
        ),
        (
            lambda run: freeze_fibers(run / "arm26_MuscleAnalysis_FiberLength.sto"),
            "arm26_MuscleAnalysis_FiberLength.sto",
            "solve_for_equilibrium_for_auxiliary_states",
        ),
    ],
)
def test_bad_opensim_input_is_an_error_naming_the_file(
    opensim_runs, tmp_path, capsys, damage, bad_file, says
):
    run = copy_run(opensim_runs, tmp_path)
    damage(run)
    out = tmp_path / "out"
    assert (
        main(
            [
                "history",
                "--opensim-so",
                str(run / "arm26"),
                "--muscle-analysis",
                str(run),
                "--plugin",
                "kosterina2013",
                "--out",
                str(out),
            ]
        )
        == 2
    )
    error = capsys.readouterr().err
    assert error.startswith(f"error: {run / bad_file}: ") and says in error
    assert not out.exists()


def test_several_muscle_analysis_runs_in_one_directory_need_a_prefix(opensim_runs, tmp_path):
    run = copy_run(opensim_runs, tmp_path)
    shutil.copy(
        run / "arm26_MuscleAnalysis_FiberLength.sto", run / "other_MuscleAnalysis_FiberLength.sto"
    )
    with pytest.raises(HistactError, match="several MuscleAnalysis runs"):
        read_opensim_so(run / "arm26", run)
    assert read_opensim_so(run / "arm26", run / "arm26").table.muscles == ARM26_MUSCLES


def test_failed_muscle_analysis_frames_are_refused_or_repaired(opensim_runs, tmp_path, capsys):
    """OpenSim 4.6's MuscleAnalysis on the whole arm26 trial loses BIClong's fiber equilibrium
    at t = 0.6917 s (fiber length 0.1 m = the default, velocity 155 m/s)."""
    run = opensim_runs["whole"]
    velocity_file = run / "arm26_MuscleAnalysis_FiberVelocity.sto"
    with pytest.raises(HistactError) as raised:
        read_opensim_so(run / "arm26", run)
    assert raised.value.source == str(velocity_file)
    assert "BIClong at t = 0.69166619 s" in raised.value.message
    trial = read_opensim_so(run / "arm26", run, repair=True)
    table = trial.table
    raw = read_sto(velocity_file).data
    frame = int(np.argmin(np.abs(table.time - 0.69166619)))
    biceps = table.muscles.index("BIClong")
    assert raw[frame, biceps] > 100.0  # the failure is in OpenSim's file ...
    neighbours = table.fiber_velocity[[frame - 1, frame + 1], biceps]
    assert neighbours.min() <= table.fiber_velocity[frame, biceps] <= neighbours.max()
    assert np.abs(table.fiber_velocity).max() < 1.0  # ... and gone from the table
    assert any("repaired by interpolation" in note for note in trial.notes)
    np.testing.assert_allclose(
        table.activation * table.f_lv * table.cos_alpha, table.force, rtol=1e-12
    )
    out = tmp_path / "out"
    assert (
        main(
            [
                "history",
                "--opensim-so",
                str(run / "arm26"),
                "--muscle-analysis",
                str(run),
                "--plugin",
                "kosterina2013",
                "--repair-muscle-analysis",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    record = json.loads((out / "plugin.json").read_text())
    assert any("BIClong at t = 0.69166619 s" in note for note in record["inputs"]["notes"])
    # Unrepaired, the one bad frame alone would add 155 m/s * F * dt of "stretch" work and
    # turn the biceps' shortening (W < 0, depression) into net lengthening (W > 0).
    work = read_sto(out / "work.sto").data[:, biceps]
    assert work[-1] < 0 and np.all(np.diff(work) <= 0)
    assert record["results"]["clip_count"]["BIClong"] == 0


def test_plugin_on_opensim_results_equals_the_plugin_on_histact_results(
    opensim_runs, reference_dir, tmp_path, capsys
):
    """The same trial through both static optimizations, then kosterina2013 on each: the two
    A_mod agree as closely as the two SO activations do (issue 6, OpenSim mode). The rigid-
    tendon copy of arm26 is used so that MuscleAnalysis's fiber kinematics are the rigid-tendon
    ones histact's SO computes; OpenSim had no reserve actuators, so neither has histact."""
    run = opensim_runs["rigid"]
    model = run.parent / "arm26_rigid_tendon.osim"
    motion = reference_dir / "models" / "arm26_motion.mot"
    ours = tmp_path / "histact_so"
    common = ["--plugin", "kosterina2013", "--param", "K_hist=10"]
    so = ["so", "--model", str(model), "--coordinates", str(motion), "--lowpass", "6"]
    so += ["--reserves", "none", "--time", "0", str(FINAL_TIME), "--out", str(ours)]
    assert main(so) == 0
    assert main(["history", "--so", str(ours), *common, "--out", str(tmp_path / "h")]) == 0
    theirs = ["history", "--opensim-so", str(run / "arm26"), "--muscle-analysis", str(run)]
    assert main([*theirs, *common, "--out", str(tmp_path / "o")]) == 0
    capsys.readouterr()

    histact_table = read_histact_so_table(ours)
    opensim_table = read_opensim_so(run / "arm26", run).table
    assert histact_table.muscles == opensim_table.muscles == ARM26_MUSCLES
    # histact evaluates on the coordinate file's frames; OpenSim on its own within [0, 0.3].
    time = opensim_table.time
    inside = (time >= histact_table.time[0]) & (time <= histact_table.time[-1])

    def on_opensim_times(values):
        return np.column_stack([np.interp(time[inside], histact_table.time, v) for v in values.T])

    so_difference = np.abs(
        on_opensim_times(histact_table.activation) - opensim_table.activation[inside]
    ).max()
    assert so_difference < 0.01  # the two static optimizations agree
    mod_histact = on_opensim_times(read_sto(tmp_path / "h" / "activation_mod.sto").data)
    mod_opensim = read_sto(tmp_path / "o" / "activation_mod.sto").data[inside]
    # The work integrates F·l̇ from the first frame; both start at the same time.
    # Measured: SO max difference 0.0032, A_mod max difference 0.0032.
    assert np.abs(mod_histact - mod_opensim).max() <= 1.1 * so_difference + 1e-4
    work_histact = on_opensim_times(read_sto(tmp_path / "h" / "work.sto").data)
    work_opensim = read_sto(tmp_path / "o" / "work.sto").data[inside]
    scale = np.abs(work_opensim).max()
    assert np.abs(work_histact - work_opensim).max() < 0.01 * scale  # measured 0.5%


def read_histact_so_table(directory):
    from histact.history import read_histact_so

    return read_histact_so(directory).table
