"""The synthetic subjects stage: a cohort with a known truth (:mod:`histact.subjects.synthetic`).

``run(SubjectsInputs(), SubjectsSettings(...))`` makes the cohort (C3D trials, the truth beside
them, ``subjects.json``, ``study.toml``) in a scratch folder; ``Result.write(directory)`` puts it
into ``directory`` all or none (one rename on the same file system). The cohort is hundreds of
megabytes, so it is made on disk, not held in memory; ``subjects.json`` is its provenance record
(the generator, histact's version, every setting that changes a byte, the truth).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from histact.stages.base import PathLike
from histact.subjects.settings import SubjectsSettings


@dataclass(frozen=True)
class SubjectsInputs:
    """``trials`` (names of the protocol, None: all) and ``timings`` (other phase lengths for
    some trials, :class:`histact.subjects.synthetic.Timing`) are for tests and quick looks;
    ``scratch``: where the cohort is made before :meth:`SubjectsResult.write` moves it (a folder
    on the target's file system makes that one rename; default: the system's temporary
    folder)."""

    trials: tuple[str, ...] | None = None
    timings: dict[str, Any] | None = None
    scratch: PathLike | None = None


@dataclass(frozen=True)
class SubjectsResult:
    """The cohort in ``directory`` (the scratch folder until written): ``files`` relative to
    it, the ``manifest`` (``subjects.json``), ``seconds`` per subject and in total."""

    directory: Path
    files: tuple[str, ...]
    manifest: dict[str, Any]
    seconds: dict[str, float]
    settings: SubjectsSettings

    @property
    def c3d_files(self) -> tuple[Path, ...]:
        return tuple(self.directory / f for f in self.files if f.endswith(".c3d"))

    @property
    def paths(self) -> tuple[Path, ...]:
        return tuple(self.directory / f for f in self.files)

    def write(self, directory: PathLike) -> SubjectsResult:
        """Move the cohort into ``directory`` (all or none: entries it already holds are
        replaced only once every new one is in place); the result there."""
        from histact.io.atomic import staged_directory

        directory = Path(directory)
        with staged_directory(directory) as staging:
            for entry in sorted(os.listdir(self.directory)):
                shutil.move(os.fspath(self.directory / entry), os.fspath(staging / entry))
        shutil.rmtree(self.directory, ignore_errors=True)
        return replace(self, directory=directory)


def run(
    inputs: SubjectsInputs = SubjectsInputs(), settings: SubjectsSettings = SubjectsSettings()
) -> SubjectsResult:
    """Make the cohort (see :mod:`histact.subjects.synthetic`) in a scratch folder."""
    from histact.subjects.synthetic import make_cohort

    if inputs.scratch is not None:
        Path(inputs.scratch).mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=".histact-subjects-", dir=inputs.scratch))
    try:
        manifest, files, seconds = make_cohort(
            scratch, settings, trials=inputs.trials, timings=inputs.timings
        )
    except BaseException:
        shutil.rmtree(scratch, ignore_errors=True)
        raise
    return SubjectsResult(scratch, tuple(files), manifest, seconds, settings)


__all__ = ["SubjectsInputs", "SubjectsResult", "SubjectsSettings", "run"]
