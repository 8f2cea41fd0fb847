"""The package as a user installs it: a wheel built from the repository, installed (not
editable) into a fresh virtual environment, used from a folder outside the checkout.

The fresh environment takes histact's dependencies (NumPy, SciPy, ezc3d, ...) from the test's
own environment through a ``.pth`` line, so that nothing is downloaded but the build backend;
histact itself comes only from the wheel (the test environment's editable install is not
visible there: its finder is a ``.pth`` file of a directory that is merely on the path).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "pipeline", "plugins", "subjects", "configs")


def _run(command, cwd, check=True, **options):
    done = subprocess.run(command, cwd=cwd, capture_output=True, text=True, **options)
    if check and done.returncode != 0:
        raise AssertionError(f"{command} failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")
    return done


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(python, histact executable, a working folder outside the checkout)."""
    base = tmp_path_factory.mktemp("packaging")
    source = base / "source"
    source.mkdir()
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, source / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(path, source / name)
    wheels = base / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels),
          str(source)], cwd=base, timeout=600)  # fmt: skip
    (wheel,) = wheels.glob("histact-*.whl")
    environment = base / "venv"
    venv.EnvBuilder(with_pip=False).create(environment)
    python = environment / "bin" / "python"
    purelib = Path(
        _run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
             cwd=base).stdout.strip()
    )  # fmt: skip
    # The test environment's packages (dependencies) after the fresh environment's own.
    (purelib / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q",
          str(wheel)], cwd=base, timeout=600)  # fmt: skip
    work = base / "outside"
    work.mkdir()
    return python, environment / "bin" / "histact", work, wheel


def test_the_wheel_holds_one_namespace_and_its_data(installed):
    import zipfile

    *_, wheel = installed
    names = zipfile.ZipFile(wheel).namelist()
    tops = {name.split("/")[0] for name in names if not name.startswith("histact-")}
    assert tops == {"histact"}
    for data in ("histact/configs/models/default.osim", "histact/configs/muscle_map.toml",
                 "histact/configs/scale_plugin_gait.toml", "histact/configs/study_default.toml",
                 "histact/plugins/kosterina2013.py", "histact/subjects/synthetic.py"):  # fmt: skip
        assert data in names


def test_import_histact_works_and_the_old_names_do_not(installed):
    python, _, work, _ = installed
    code = (
        "import histact, importlib.util as u, json; "
        "print(json.dumps({'file': histact.__file__, "
        "'old': [n for n in ('pipeline', 'plugins', 'subjects') if u.find_spec(n)], "
        "'api': callable(histact.inverse_kinematics)}))"
    )
    found = json.loads(_run([str(python), "-c", code], cwd=work).stdout)
    assert "site-packages" in found["file"] and str(ROOT) not in found["file"]
    assert found["old"] == [] and found["api"] is True


def test_model_export_so_and_study_from_outside_the_checkout(installed):
    python, histact, work, _ = installed
    _run([str(histact), "model", "export", "--out", "d.osim"], cwd=work)
    assert (work / "d.osim").stat().st_size > 100_000

    # A small trial: a squat made by the package's own trial builder.
    build = (
        "import numpy as np, histact; from pathlib import Path; "
        "from histact.subjects.model_trials import squat_files; Path('trial').mkdir(); "
        "squat_files(histact.load_model('default'), Path('trial'), np.linspace(0, 0.4, 21))"
    )
    _run([str(python), "-c", build], cwd=work)
    _run([str(histact), "so", "--model", "default", "--coordinates", "trial/squat_ik.mot",
          "--grf", "trial/squat_grf.mot", "--loads", "trial/squat_loads.xml", "--out", "so"],
         cwd=work)  # fmt: skip
    assert (work / "so" / "activation.sto").is_file()

    # A study of one subject made by the package's generator, its trials shortened (as
    # tests/test_study.py's) so that the study takes seconds: every stage, the report included.
    make = (
        "from pathlib import Path; from histact.subjects.settings import SubjectsSettings; "
        "from histact.subjects.synthetic import Timing, generate_subjects; "
        "t = {'heel_raise_01': Timing(0.5, 0.6, 0.0, 0.6, 0.3, 1, 0.3), "
        "**{m: Timing(0.3, 0.3, 0.4, 0.3, 0.3, 1, 0.3) for m in ('mvic_plantarflexion', "
        "'mvic_dorsiflexion', 'mvic_knee_extension')}}; "
        "generate_subjects(Path('raw'), SubjectsSettings(subjects=1, workers=1), "
        "trials=('static_01', *t), timings=t)"
    )
    _run([str(python), "-c", make], cwd=work)
    config = work / "one.toml"
    config.write_text(
        '[subjects]\nsource = "folder"\nfolder = "raw"\n[trials]\nmovements = ["heel_raise_01"]\n'
        '[scale]\ntime_range = [0.0, 0.4]\n[run]\nexecutor = "serial"\n',
        encoding="utf-8",
    )
    done = _run([str(histact), "study", str(config), "--out", "study"], cwd=work,
                timeout=1200)  # fmt: skip
    record = json.loads((work / "study" / "study.json").read_text(encoding="utf-8"))
    assert record["counts"] == {"trials": 1, "succeeded": 1, "failed": 0}, done.stderr
    assert (work / "study" / "report" / "report.md").is_file()
    assert (work / "study" / "study.log").stat().st_size > 0


def test_every_package_folder_is_listed_in_pyproject():
    """A subpackage missing from pyproject's packages list would be left out of the wheel."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]
    listed = set(config["setuptools"]["packages"])
    mapping = config["setuptools"]["package-dir"]
    found = set()
    for package, folder in mapping.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            relative = init.parent.relative_to(ROOT / folder)
            found.add(".".join([package, *relative.parts]))
    assert found <= listed, sorted(found - listed)
    for package in listed - found:  # data-only packages (configs/models): the folder exists
        top = next(p for p in sorted(mapping, key=len, reverse=True) if package.startswith(p))
        folder = ROOT / mapping[top] / Path(*package[len(top) + 1 :].split("."))
        assert folder.is_dir(), package
