"""Inverse kinematics throughput: histact against OpenSim 4.6 in the same process.

The trial (``--frames`` frames at 100 Hz, default 1000): a smooth motion of the default model
(``configs/models/default.osim``, 22 Plug-in-Gait markers; every coordinate a sine of
0.6-1.4 Hz up to 20° or 3 cm about a point inside its range, the pelvis walking forward at up
to 1 m/s inside its ±5 m range; the toes, which no marker sees, at their default), its
markers placed by OpenSim, plus 1 mm Gaussian noise. Every marker weighs 1, no coordinate task.

Cases (OpenSim's accuracy is the tool's default, 1e-5, unless the case says otherwise):

* ``default model (clamped, as shipped)``: every coordinate is clamped, so OpenSim's
  Assembler uses its bounded optimizer, which stops about 1 mm of marker error short of the
  minimum (its angles are then degrees off histact's, which reach the constrained minimum).
* ``default model, unclamped``: the same model with every coordinate unclamped (OpenSim then
  solves unbounded; at accuracy 1e-5 it still stops a few tenths of a degree short).
* ``default model, unclamped, OpenSim accuracy 1e-6``: tight enough for OpenSim to reach the
  minimum: here the joint angles must agree to 0.1° RMS (each coordinate over the trial).
* ``default model (clamped), 1 cm soft-tissue offsets``: as the first case, with each
  marker also moved by a slow sine (0.3-1.5 Hz, 1 cm amplitude per axis) that no pose can
  follow, so the fit leaves about 1 cm RMS of marker error, as real trials do (harder for
  both: large residuals slow Gauss-Newton, and the subtalar angles then have competing
  minima).

The check before timing, in every case: histact's objective (OpenSim's IK objective, the
mean squared marker error) is not above OpenSim's in any frame (histact has found at least as
good a fit); in the last case the angles must also agree. The figures are recorded.

histact: :func:`histact.algorithms.inverse_kinematics.inverse_kinematics` on the marker table
(one call: setup, the whole-trial solve, marker errors; step tolerance as ``histact ik``'s
default). OpenSim: what ``InverseKinematicsTool`` does per trial: build an
``InverseKinematicsSolver`` on a ``MarkersReference`` (the same markers and weights, already in
memory) with the case's accuracy, ``assemble`` the first frame from the default state,
``track`` every following one, reading the coordinates after each frame. Loading the models and
building the marker tables are left out of both sides.

The trials users run, tool against tool on the same files (``--only`` picks groups):

* ``pipeline``: a synthetic subject's session as ``histact study`` makes it (subject S01 of
  seed 0: :func:`histact.subjects.synthetic.generate_subjects` writes its static, heel raise
  and squat C3D files, the import stage their markers; the study's model scaled from the
  static trial over the study's window, markers placed, by the scale stage), each trial on
  that scaled model;
* ``real``: OpenSim's gait2392 example (``../shared/reference/gait2392_pipeline``, skipped
  with a note when absent): the scaled model its Scale setup makes (OpenSim's ScaleTool, run
  once in a copy of the folder), and its walking trial 0.5-2.5 s with the IK setup's marker
  weights and coordinate tasks.

histact: the ``histact ik`` command in-process (model and markers read, solved, ik.mot, its
marker errors and ik.mot.json written; its defaults, :class:`histact.stages.ik.IKSettings`).
OpenSim: ``InverseKinematicsTool`` on the same .osim and .trc (the model loaded inside ``run``,
its default accuracy 1e-5, the setup's tasks for the walking trial), writing its motion and
marker errors. Before timing, the angles of each are compared with a converged OpenSim run (the
same tool on a copy of the model with every coordinate unclamped, accuracy 1e-8, not timed):
histact's must agree within :data:`AGREEMENT_DEG` (max over frames and rotational coordinates,
where histact's solution is not at a bound of a clamped coordinate); the differences from the
timed OpenSim run (which stops short on clamped models) and histact's objective over OpenSim's
are recorded.

Each side runs once to warm up, then ``--repeats`` times, the two sides in turn
(:func:`common.paired_median_times`: both see the same moments of a shared machine whose
speed changes); the medians and the ratio OpenSim / histact are printed and written, with the
agreement figures, the machine and the versions, to ``benchmarks/results/ik.json``.

    .venv/bin/python benchmarks/bench_ik.py [--frames 1000] [--repeats 5] [--only pipeline]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import logging
import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import opensim as osim

ROOT = Path(__file__).resolve().parents[1]

from common import (  # noqa: E402
    RESULTS_DIR,
    comparison_row,
    paired_median_times,
    print_rows,
    write_results,
)

from histact.algorithms.inverse_kinematics import (  # noqa: E402
    inverse_kinematics,
    objective_values,
    read_ik_tasks,
)
from histact.cli import main as histact_main  # noqa: E402
from histact.io.sto import read_sto  # noqa: E402
from histact.io.trc import read_trc  # noqa: E402
from histact.model.kinematics import coordinates_from_table, marker_positions  # noqa: E402
from histact.model.osim import load_model  # noqa: E402
from histact.stages import import_trial, scale  # noqa: E402
from histact.stages.ik import IKSettings  # noqa: E402
from histact.study import read_config  # noqa: E402
from histact.subjects.settings import SubjectsSettings  # noqa: E402
from histact.subjects.synthetic import generate_subjects  # noqa: E402
from histact.tables import MarkerTable  # noqa: E402

DEFAULT_MODEL = ROOT / "configs" / "models" / "default.osim"
RATE = 100.0
#: histact's solver settings in every case: the ``histact ik`` defaults.
STEP_TOLERANCE = IKSettings().step_tolerance
NOISE_M = 0.001
SOFT_TISSUE_M = 0.01
#: The unclamped case must agree to this (deg, RMS over the trial, worst coordinate); the
#: tool cases' angles, to this (deg, max) with a converged OpenSim run.
AGREEMENT_DEG = 0.1
#: The synthetic session of the ``pipeline`` cases (subject 1 of this seed; the static trial
#: first: the model is scaled from it).
SEED, PIPELINE_TRIALS = 0, ("static_01", "heel_raise_01", "squat_01")
REFERENCE = Path(os.environ.get("HISTACT_SHARED", ROOT.parent / "shared")) / "reference"
GAIT2392 = REFERENCE / "gait2392_pipeline"
#: The walking trial's frames, as its IK setup asks (s).
WALK_TIME = (0.5, 2.5)


def smooth_motion(model, frames: int, seed: int = 1):
    """The benchmark motion (module docstring): time (frames,), Q (frames × coordinates)."""
    rng = np.random.default_rng(seed)
    time = np.arange(frames) / RATE
    Q = np.tile(model.default_values, (frames, 1))
    for k, coordinate in enumerate(model.coordinates):
        if coordinate.name.startswith("mtp_angle"):
            continue
        low, high = coordinate.range
        if coordinate.motion_type == "rotational":
            amplitude = min(np.deg2rad(20.0), 0.25 * (high - low))
            centre = np.clip(coordinate.default_value, low + amplitude, high - amplitude)
        else:
            amplitude, centre = 0.03, coordinate.default_value
        frequency, phase = rng.uniform(0.6, 1.4), rng.uniform(0, 2 * np.pi)
        Q[:, k] = centre + amplitude * np.sin(2 * np.pi * frequency * time + phase)
    # Walking forward at up to 1 m/s, inside pelvis_tx's clamped range of ±5 m.
    speed = min(1.0, 8.0 / max(time[-1], 1e-9))
    Q[:, model.coordinate_index("pelvis_tx")] += speed * (time - time[-1] / 2)
    return time, Q


def opensim_markers(model: osim.Model, Q: np.ndarray):
    """OpenSim's markers along Q: names and frames × markers × 3."""
    state = model.initSystem()
    coordinates, markers = model.getCoordinateSet(), model.getMarkerSet()
    names = [markers.get(i).getName() for i in range(markers.getSize())]
    positions = np.empty((len(Q), len(names), 3))
    for f, q in enumerate(Q):
        for k in range(coordinates.getSize()):
            coordinates.get(k).setValue(state, float(q[k]), False)
        model.realizePosition(state)
        for i in range(len(names)):
            positions[f, i] = markers.get(i).getLocationInGround(state).to_numpy()
    return names, positions


class OpenSimIK:
    """OpenSim's per-trial IK on markers already in memory (module docstring)."""

    def __init__(self, path: Path, time, names, positions, accuracy: float, weights=None, tasks=()):
        """``weights``: marker name → weight (default 1 each); ``tasks``: coordinate tasks
        (name, weight, value) held at a constant value."""
        self.model = osim.Model(str(path))
        self.default_state = self.model.initSystem()
        self.time = [float(t) for t in time]
        self.table = osim.TimeSeriesTableVec3()
        self.table.setColumnLabels(list(names))
        for t, frame in zip(self.time, positions, strict=True):
            row = osim.RowVectorVec3(len(names))
            for i, p in enumerate(frame):
                row[i] = osim.Vec3(*map(float, p))
            self.table.appendRow(t, row)
        self.table.addTableMetaDataString("Units", "m")
        self.weights = osim.SetMarkerWeights()
        for name in names:
            weight = 1.0 if weights is None else float(weights[name])
            self.weights.cloneAndAppend(osim.MarkerWeight(name, weight))
        self.tasks = tuple(tasks)
        self.accuracy = accuracy
        self.coordinates = self.model.getCoordinateSet()

    def solve(self) -> np.ndarray:
        state = osim.State(self.default_state)
        reference = osim.MarkersReference(self.table, self.weights)
        references = osim.SimTKArrayCoordinateReference()
        for name, weight, value in self.tasks:
            coordinate_reference = osim.CoordinateReference(name, osim.Constant(value))
            coordinate_reference.setWeight(weight)
            references.push_back(coordinate_reference)
        solver = osim.InverseKinematicsSolver(self.model, reference, references, math.inf)
        solver.setAccuracy(self.accuracy)
        n = self.coordinates.getSize()
        Q = np.empty((len(self.time), n))
        for f, t in enumerate(self.time):
            state.setTime(t)
            solver.assemble(state) if f == 0 else solver.track(state)
            Q[f] = [self.coordinates.get(k).getValue(state) for k in range(n)]
        return Q


def objective(model, Q, positions):
    """OpenSim's IK objective per frame (every marker weight 1, none missing)."""
    return ((marker_positions(model, Q) - positions) ** 2).sum(axis=2).mean(axis=1)


def case(name, path, time, names, positions, accuracy, args, check_angles=False) -> dict:
    model = load_model(path)
    markers = MarkerTable(
        time=time,
        frame_numbers=np.arange(1, len(time) + 1),
        labels=tuple(names),
        positions=positions,
        rate=RATE,
    )
    opensim = OpenSimIK(path, time, names, positions, accuracy)
    ours = inverse_kinematics(model, markers, step_tolerance=STEP_TOLERANCE)
    theirs = opensim.solve()
    rotational = model.rotational
    difference = np.rad2deg(ours.Q[:, rotational] - theirs[:, rotational])
    rms_deg = float(np.sqrt((difference**2).mean(axis=0)).max())
    ratio = objective(model, ours.Q, positions) / objective(model, theirs, positions)
    if not (ratio <= 1 + 1e-6).all():
        raise SystemExit(f"{name}: histact's objective is above OpenSim's; not timing")
    if check_angles and not rms_deg <= AGREEMENT_DEG:
        raise SystemExit(f"{name}: joint angles differ by {rms_deg:.3g}° RMS; not timing")
    histact_s, opensim_s = paired_median_times(
        lambda: inverse_kinematics(model, markers, step_tolerance=STEP_TOLERANCE),
        opensim.solve,
        args.repeats,
    )
    return comparison_row(
        name,
        len(time),
        histact_s,
        opensim_s,
        opensim_accuracy=accuracy,
        worst_coordinate_rms_difference_deg=rms_deg,
        max_abs_difference_deg=float(np.abs(difference).max()),
        objective_ratio_histact_over_opensim={
            "min": float(ratio.min()),
            "median": float(np.median(ratio)),
            "max": float(ratio.max()),
        },
        histact_marker_error_rms_mean_mm=1000 * float(ours.marker_error_rms.mean()),
        histact_iterations_mean=float(ours.iterations.mean()),
        histact_frames_converged=int((ours.status == "converged").sum()),
    )


# ---------------------------------------------------------------------------------------------
# Tool against tool on the trials users run
# ---------------------------------------------------------------------------------------------


@contextlib.contextmanager
def quiet():
    """Silence stdout, also what OpenSim's C++ prints there (the model summary of each run),
    and histact's log messages below warnings (each ``histact ik`` run's "wrote ...")."""
    saved = os.dup(1)
    with open(os.devnull, "w") as null, contextlib.redirect_stdout(io.StringIO()):
        os.dup2(null.fileno(), 1)
        logging.disable(logging.INFO)
        try:
            yield
        finally:
            logging.disable(logging.NOTSET)
            os.dup2(saved, 1)
            os.close(saved)


def pipeline_session(directory: Path) -> tuple[Path, dict[str, Path]]:
    """Subject S01's static, heel raise and squat trials as ``histact study`` prepares them
    (:func:`histact.subjects.synthetic.generate_subjects` writes the C3D files, the import
    stage their markers.trc) and the study's model scaled from the static trial over the
    study's window, markers placed (the scale stage, as ``histact.study`` runs it)."""
    config = read_config()
    made = generate_subjects(
        directory / "raw",
        SubjectsSettings(subjects=1, seed=SEED, workers=1),
        trials=PIPELINE_TRIALS,
    )
    subject, info = next(iter(made.manifest["subjects"].items()))
    trials = {}
    for c3d in made.c3d_files:
        imported = import_trial.run(c3d, config.import_)
        imported.write(directory / c3d.stem)
        trials[c3d.stem] = directory / c3d.stem / "markers.trc"
    static = PIPELINE_TRIALS[0]
    settings = scale.ScaleSettings(
        mass_kg=float(info["mass_kg"]),
        height_m=info["height_m"],
        time_range=config.scale.window(static),
        name=subject,
    )
    model = config.resolve(config.model.path)
    result = scale.run(scale.ScaleInputs(model, trials[static]), settings)
    model_path = directory / "model" / f"{subject}.osim"
    result.write(model_path.parent, model_path.name)
    return model_path, {name: trials[name] for name in PIPELINE_TRIALS}


def gait2392_session(directory: Path) -> tuple[Path, Path, Path] | None:
    """The gait2392 example in a copy of its folder: OpenSim's ScaleTool run on its setup
    (the scaled model ``subject01_simbody.osim`` its IK setup names). Returns the model, the
    walking trial and the IK setup, or None without the reference data."""
    if not GAIT2392.is_dir():
        print(f"note: {GAIT2392} not found: the real trial is skipped (set HISTACT_SHARED)")
        return None
    folder = directory / "gait2392"
    shutil.copytree(GAIT2392, folder)
    here = Path.cwd()
    os.chdir(folder)  # the setup's paths are relative to it
    try:
        with quiet():
            osim.ScaleTool("subject01_Setup_Scale.xml").run()
    finally:
        os.chdir(here)
    return (
        folder / "subject01_simbody.osim",
        folder / "subject01_walk1.trc",
        folder / "subject01_Setup_IK.xml",
    )


def unclamped_copy(path: Path, out: Path) -> Path:
    """The model with every coordinate unclamped, written by OpenSim."""
    model = osim.Model(str(path))
    for k in range(model.getCoordinateSet().getSize()):
        model.getCoordinateSet().get(k).set_clamped(False)
    model.printToXML(str(out))
    return out


def opensim_tool(model_path, trc_path, out: Path, accuracy, setup=None, time_range=None):
    """OpenSim's InverseKinematicsTool on the files (its tasks from ``setup``, if given)."""
    tool = osim.InverseKinematicsTool(str(setup)) if setup else osim.InverseKinematicsTool()
    tool.set_model_file(str(model_path))
    tool.setMarkerDataFileName(str(trc_path))
    tool.setOutputMotionFileName(str(out))
    tool.setResultsDir(str(out.parent))
    tool.set_accuracy(accuracy)
    start, end = time_range if time_range else (-math.inf, math.inf)
    tool.setStartTime(start)
    tool.setEndTime(end)
    with quiet():
        if not tool.run():
            raise SystemExit(f"OpenSim's IK tool failed on {trc_path}")
    return out


def tool_case(name, directory: Path, model_path, trc_path, args, setup=None, time_range=None):
    """``histact ik`` against ``InverseKinematicsTool`` on the same files (module docstring)."""
    stem = f"{Path(trc_path).parent.name}_{Path(trc_path).stem}"  # the trial's folder, its file
    out = directory / f"{stem}_histact" / "ik.mot"
    command = ["ik", "--model", str(model_path), "--markers", str(trc_path), "--out", str(out)]
    if setup:
        command += ["--weights", str(setup)]
    if time_range:
        command += ["--time", *(str(t) for t in time_range)]

    def histact_run() -> None:
        # Each repeat as a fresh `histact ik` process would run it: the SHA-256 of the input
        # files that this process remembers (histact.incremental.file_sha256) forgotten.
        from histact import incremental

        incremental._COMPUTED.clear()
        with quiet():
            if histact_main(command) != 0:
                raise SystemExit(f"{name}: histact ik failed")

    opensim_out = directory / f"{stem}_opensim" / "ik.mot"
    opensim_out.parent.mkdir(parents=True, exist_ok=True)

    def opensim_run() -> None:
        opensim_tool(model_path, trc_path, opensim_out, 1e-5, setup, time_range)

    converged_out = directory / f"{stem}_converged" / "ik.mot"
    converged_out.parent.mkdir(parents=True, exist_ok=True)
    unclamped = unclamped_copy(model_path, directory / f"{stem}_unclamped.osim")
    opensim_tool(unclamped, trc_path, converged_out, 1e-8, setup, time_range)
    histact_run()
    opensim_run()

    model = load_model(model_path)
    ours, theirs, converged = (
        coordinates_from_table(model, read_sto(path)) for path in (out, opensim_out, converged_out)
    )
    rotational = model.rotational
    low, high = model.ranges[:, 0], model.ranges[:, 1]
    clamped = np.array([c.clamped for c in model.coordinates])
    at_bound = clamped & ((ours <= low + 1e-6) | (ours >= high - 1e-6))
    to_converged = np.rad2deg(np.abs(ours - converged))[:, rotational]
    to_converged[at_bound[:, rotational]] = 0.0
    converged_max = float(to_converged.max())
    if not converged_max <= AGREEMENT_DEG:
        raise SystemExit(f"{name}: {converged_max:.3g}° from converged OpenSim; not timing")
    to_tool = np.rad2deg(ours - theirs)[:, rotational]
    tasks = read_ik_tasks(setup) if setup else None
    markers = read_trc(trc_path)
    terms = {
        "weights": tasks.marker_weights if tasks else None,
        "coordinate_tasks": tasks.coordinate_tasks if tasks else (),
        "time_range": time_range,
    }
    ratio = objective_values(model, markers, ours, **terms) / objective_values(
        model, markers, theirs, **terms
    )
    histact_s, opensim_s = paired_median_times(histact_run, opensim_run, args.repeats)
    # The solvers alone, on the model and markers already in memory (as the synthetic cases).
    solver = solver_pair(model, model_path, markers, terms)
    histact_solver_s, opensim_solver_s = paired_median_times(
        solver[0], solver[1].solve, args.repeats
    )
    errors = read_sto(out.with_name("ik_marker_errors.sto")).column("marker_error_RMS")
    return comparison_row(
        name,
        len(ours),
        histact_s,
        opensim_s,
        timed="the tools, files in and files out",
        solver_histact_median_s=histact_solver_s,
        solver_opensim_median_s=opensim_solver_s,
        solver_ratio=opensim_solver_s / histact_solver_s,
        opensim_accuracy=1e-5,
        max_abs_difference_deg=float(np.abs(to_tool).max()),
        worst_coordinate_rms_difference_deg=float(np.sqrt((to_tool**2).mean(axis=0)).max()),
        converged_opensim_max_abs_difference_deg=converged_max,
        converged_opensim_worst_rms_difference_deg=float(
            np.sqrt((to_converged**2).mean(axis=0)).max()
        ),
        objective_ratio_histact_over_opensim={
            "min": float(ratio.min()),
            "median": float(np.median(ratio)),
            "max": float(ratio.max()),
        },
        histact_marker_error_rms_mean_mm=1000 * float(errors.mean()),
    )


def solver_pair(model, model_path, markers: MarkerTable, terms: dict):
    """histact's ``inverse_kinematics`` (a function) and :class:`OpenSimIK` (its markers in
    use, their weights and constant coordinate tasks) on the same in-memory trial."""
    weights, tasks = terms["weights"], terms["coordinate_tasks"]
    frames = np.arange(markers.time.size)
    if terms["time_range"]:
        start, end = terms["time_range"]
        frames = np.flatnonzero((markers.time >= start - 1e-9) & (markers.time <= end + 1e-9))
    labels = list(markers.labels)
    names = [n for n in labels if n in model.marker_names and (weights is None or n in weights)]
    positions = markers.positions[frames][:, [labels.index(n) for n in names]]
    constant = []
    for task in tasks:
        if task.value_type == "from_file":
            raise SystemExit("a from_file coordinate task: not in the solver comparison")
        value = model.coordinate(task.name).default_value
        constant.append(
            (task.name, task.weight, task.value if task.value_type != "default_value" else value)
        )
    opensim = OpenSimIK(model_path, markers.time[frames], names, positions, 1e-5, weights, constant)
    return (
        lambda: inverse_kinematics(model, markers, step_tolerance=STEP_TOLERANCE, **terms)
    ), opensim


def tool_cases(groups, args, directory: Path) -> list[dict]:
    rows = []
    if "pipeline" in groups:
        model_path, trials = pipeline_session(directory)
        for trial, path in trials.items():
            rows.append(tool_case(f"S01 {trial} (scaled model)", directory, model_path, path, args))
    if "real" in groups:
        session = gait2392_session(directory)
        if session:
            model_path, trc_path, setup = session
            rows.append(
                tool_case(
                    "gait2392 example walk1 (scaled, IK setup tasks)",
                    directory,
                    model_path,
                    trc_path,
                    args,
                    setup=setup,
                    time_range=WALK_TIME,
                )
            )
    return rows


GROUPS = ("synthetic", "pipeline", "real")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--only",
        default=",".join(GROUPS),
        help="comma-separated groups: synthetic (the smooth motion of the default model), "
        "pipeline (a synthetic subject's trials), real (the gait2392 example walk); the "
        "results keep the last run's rows of the groups left out",
    )
    args = parser.parse_args()
    groups = set(args.only.split(","))
    osim.Logger.setLevelString("error")
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as directory:
        rows = synthetic_cases(args) if "synthetic" in groups else []
        rows += tool_cases(groups, args, Path(directory))
    print_rows(rows)
    for row in rows:
        print(
            f"{row['case']}: histact vs OpenSim worst-coordinate RMS "
            f"{row['worst_coordinate_rms_difference_deg']:.3g}°, max "
            f"{row['max_abs_difference_deg']:.3g}°; objective ratio histact/OpenSim "
            f"median {row['objective_ratio_histact_over_opensim']['median']:.4g}"
            + (
                f"; vs converged OpenSim max {row['converged_opensim_max_abs_difference_deg']:.3g}°"
                f"; the solvers alone {row['solver_ratio']:.3g}x"
                if "solver_ratio" in row
                else ""
            )
        )
    path = write_results(
        "ik",
        rows + earlier_rows(rows, groups),
        repeats=args.repeats,
        noise_m=NOISE_M,
        soft_tissue_m=SOFT_TISSUE_M,
        rate_hz=RATE,
        load_average_1_5_15_min={"start": load_before, "end": os.getloadavg()},
    )
    print(f"wrote {path}")


def earlier_rows(rows: list[dict], groups: set[str]) -> list[dict]:
    """With ``--only`` some groups, the last results' rows of the cases not run again, each
    with the date and command of the run that measured it (``measured_in``)."""
    path = RESULTS_DIR / "ik.json"
    if groups >= set(GROUPS) or not path.exists():
        return []
    earlier = json.loads(path.read_text(encoding="utf-8"))
    run = {"date": earlier.get("date"), "command": earlier.get("command")}
    names = {row["case"] for row in rows}
    return [
        {**row, "measured_in": row.get("measured_in", run)}
        for row in earlier.get("rows", ())
        if row["case"] not in names
    ]


def synthetic_cases(args) -> list[dict]:
    """The smooth motion of the default model (module docstring), four cases."""
    model = load_model(DEFAULT_MODEL)
    time, Q = smooth_motion(model, args.frames)
    names, positions = opensim_markers(osim.Model(str(DEFAULT_MODEL)), Q)
    rng = np.random.default_rng(7)
    positions = positions + rng.normal(0.0, NOISE_M, positions.shape)
    trial = (time, names, positions)
    shape = (1, *positions.shape[1:])
    frequency, phase = rng.uniform(0.3, 1.5, shape), rng.uniform(0, 2 * np.pi, shape)
    offsets = SOFT_TISSUE_M * np.sin(2 * np.pi * frequency * time[:, None, None] + phase)
    soft_tissue_trial = (time, names, positions + offsets)

    with tempfile.TemporaryDirectory() as directory:
        unclamped = osim.Model(str(DEFAULT_MODEL))
        for k in range(unclamped.getCoordinateSet().getSize()):
            unclamped.getCoordinateSet().get(k).set_clamped(False)
        unclamped_path = Path(directory) / "default_unclamped.osim"
        unclamped.printToXML(str(unclamped_path))
        rows = [
            case("default model (clamped, as shipped)", DEFAULT_MODEL, *trial, 1e-5, args),
            case("default model, unclamped", unclamped_path, *trial, 1e-5, args),
            case(
                "default model, unclamped, OpenSim accuracy 1e-6",
                unclamped_path,
                *trial,
                1e-6,
                args,
                check_angles=True,
            ),
            case(
                "default model (clamped), 1 cm soft-tissue offsets",
                DEFAULT_MODEL,
                *soft_tissue_trial,
                1e-5,
                args,
            ),
        ]
    return rows


if __name__ == "__main__":
    main()
