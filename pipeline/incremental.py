"""Incremental studies: a stage's outputs are reused while its key is unchanged (issue 11).

A stage's **key** is the SHA-256 of one canonical JSON document::

    {"stage": "ik", "histact_version": "0.1.0",
     "settings": {...},                        # the stage's Settings.to_dict() (and extras)
     "inputs": {"markers": "<sha256>", ...}}   # the content hash of every input file

so the key changes exactly when an input's content, a setting or histact's version does; paths,
times and the executor do not enter it. What a folder's stages produced is recorded in its
**manifest**, ``stages.json`` in the folder itself (the study's output directory is the cache;
there is no other state)::

    {"schema": 1, "status": "finished",
     "stages": {"ik": {"key", "histact_version", "settings_sha256", "inputs": {name: sha256},
                       "outputs": {relative path: sha256}, "stat": {relative path: [bytes,
                       mtime_ns]}, "seconds", "summary"}}}

A stage is a **hit** (:meth:`Manifest.lookup`) when its entry has the same key and every output
it recorded is still there with the recorded content (taken as unchanged while its size and
modification time are those recorded, hashed again otherwise); otherwise the lookup says why
not (never run, a setting, an input, the version, an output missing or changed). ``summary``
holds what the study's record needs of the stage's results (small JSON values), so a skipped
stage is read back from the folder, not recomputed.

Changes propagate through the content hashes: a stage that reruns and writes different files
changes the keys of the stages that read them. Forcing (:func:`forced_stages`) propagates
through :data:`DEPENDS` instead, so ``--force ik`` reruns ``ik`` and every stage downstream of
it even where the rerun writes the same bytes.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from histact import __version__

PathLike = str | os.PathLike[str]
MANIFEST = "stages.json"
SCHEMA = 1
FINISHED, FAILED_STATUS = "finished", "failed"

#: The study's stages and the stages whose outputs each reads (the study's data flow).
DEPENDS: dict[str, tuple[str, ...]] = {
    "subjects": (),
    "import": ("subjects",),
    "emg": ("import",),
    "scale": ("import",),
    "ik": ("import", "scale"),
    "id": ("import", "ik"),
    "so": ("import", "emg", "id"),
    "history": ("so",),
    "compare": ("emg", "history"),
    "report": ("compare",),
    "evaluate": ("emg", "ik", "history", "compare"),
}
STAGES: tuple[str, ...] = tuple(DEPENDS)


#: The stages a rerun after a change of ``[history]`` runs (a fork server started early for
#: a rerun imports what tasks from history on need: :func:`histact.processes.
#: start_rerun_fork_server`; not where a stage before these is forced).
RERUN_STAGES = frozenset({"history", "compare", "report", "evaluate"})


def forced_stages(force: bool | str | Iterable[str] | None) -> frozenset[str]:
    """The stages to recompute whatever their keys: ``True``/``"all"`` every stage; a stage
    name (or several) that stage and every stage downstream of it (:data:`DEPENDS`)."""
    if not force:
        return frozenset()
    names = [force] if isinstance(force, str) else (["all"] if force is True else list(force))
    if "all" in names:
        return frozenset(STAGES)
    unknown = [n for n in names if n not in DEPENDS]
    if unknown:
        from histact.errors import HistactError

        raise HistactError(
            "--force", f"unknown stage(s) {', '.join(unknown)} (all, {', '.join(STAGES)})"
        )
    forced = set(names)
    grew = True
    while grew:
        downstream = {s for s, needs in DEPENDS.items() if forced & set(needs)}
        grew = not downstream <= forced
        forced |= downstream
    return frozenset(forced)


def canonical(value: Any) -> str:
    """The one JSON text of ``value`` a key is hashed from (sorted keys, no spaces, NaN as
    null: a value computed now and the same value read back from a record, where NaN is
    written as null, give one key)."""
    from histact.provenance import plain_json

    return json.dumps(plain_json(value), sort_keys=True, separators=(",", ":"), allow_nan=False)


def sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


#: SHA-256 of the files this process has read, or whose hash a stage's record gave while they
#: have the recorded size and modification time (:meth:`Hashes.seed`), by (device, inode,
#: size, modification time): a file renamed (a staging folder swapped into place) keeps its
#: entry, so it is not read again; every :class:`Hashes` and :func:`file_sha256` share it
#: (the static-optimization sidecar's check of its ``.sto`` files on a rerun after a
#: ``K_hist`` change reads none of them).
_COMPUTED: dict[tuple[int, int, int, int], str] = {}


def _signature(status: os.stat_result) -> tuple[int, int, int, int]:
    return (status.st_dev, status.st_ino, status.st_size, status.st_mtime_ns)


def file_sha256(path: PathLike, status: os.stat_result | None = None) -> str:
    """The SHA-256 of the file ``path`` (``status``: its ``os.stat``), read once per process
    while its device, inode, size and modification time are unchanged."""
    status = status or os.stat(path)
    signature = _signature(status)
    digest = _COMPUTED.get(signature)
    if digest is None:
        hasher = hashlib.sha256()
        with open(path, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                hasher.update(block)
        digest = _COMPUTED[signature] = hasher.hexdigest()
    return digest


class Hashes:
    """SHA-256 of files, each file read once per (file, size, modification time): a file's
    hash is kept while its device, inode, size and modification time are unchanged, also when
    it is renamed (:func:`file_sha256`), or taken as recorded (:meth:`seed`)."""

    def __init__(self) -> None:
        self._known: dict[tuple[int, int, int, int], str] = {}

    def seed(self, path: PathLike, status: os.stat_result, digest: str) -> None:
        """Take ``digest`` as the hash of ``path`` while it has ``status``'s size and time
        (for this process's :func:`file_sha256` too)."""
        self._known[_signature(status)] = digest
        _COMPUTED.setdefault(_signature(status), digest)

    def seed_inputs(self, inputs: Mapping[str, PathLike | None], entry: Mapping[str, Any]):
        """Take the input hashes a stage's manifest ``entry`` recorded for the files
        ``inputs`` ({name: path}) whose size and modification time are still the recorded ones
        (``entry["input_stat"]``): a rerun then reads only the files that changed."""
        self._seed_recorded(inputs, entry.get("inputs"), entry.get("input_stat"))

    def seed_outputs(self, folder: PathLike, entry: Mapping[str, Any]) -> None:
        """Take the output hashes a stage's manifest ``entry`` recorded for its files in
        ``folder`` whose size and modification time are still the recorded ones (as
        :meth:`Manifest.lookup` does): a stage run again that leaves some of its outputs as
        they were (the evaluation's static-optimization solves on a rerun with another
        K_hist) does not read them again to enter them."""
        outputs = entry.get("outputs") or {}
        paths = {relative: Path(folder) / relative for relative in outputs}
        self._seed_recorded(paths, outputs, entry.get("stat"))

    def _seed_recorded(self, paths, digests, stats) -> None:
        """Seed ``digests[name]`` for each file ``paths[name]`` whose [size, modification
        time] is ``stats[name]``."""
        digests, stats = digests or {}, stats or {}
        for name, path in paths.items():
            recorded, digest = stats.get(name), digests.get(name)
            if path is None or not recorded or not digest:
                continue
            try:
                status = os.stat(path)
            except OSError:
                continue
            if list(recorded) == [status.st_size, status.st_mtime_ns]:
                self.seed(path, status, digest)

    def __call__(self, path: PathLike) -> str | None:
        """The content hash of ``path``, or None when there is no such file."""
        try:
            status = os.stat(path)
        except FileNotFoundError:
            return None
        known = self._known.get(_signature(status))
        return known if known is not None else file_sha256(path, status)


@dataclass(frozen=True)
class StageKey:
    """A stage's key and the parts it is made of (kept to say why a stage reruns)."""

    stage: str
    key: str
    settings_sha256: str
    inputs: dict[str, str | None]
    #: [size, modification time in ns] of each input file when it was hashed (not in the key:
    #: what lets a rerun trust a recorded hash, :meth:`Hashes.seed_inputs`).
    input_stat: dict[str, list[int]] = field(default_factory=dict)


def stage_key(
    stage: str,
    inputs: Mapping[str, PathLike | None],
    settings: Any,
    hashes: Hashes,
    values: Mapping[str, Any] | None = None,
) -> StageKey:
    """The key of ``stage`` run with ``settings`` (a Settings, a mapping of them, or plain
    values) on the files ``inputs`` ({name: path or None}); ``values``: inputs that are not
    files (a subject's mass, the trials normalized together), hashed as given."""
    settings_plain = _plain_settings(settings)
    file_hashes = {name: None if path is None else hashes(path) for name, path in inputs.items()}
    missing = [name for name, path in inputs.items() if path is not None and not file_hashes[name]]
    if missing:
        from histact.errors import HistactError

        raise HistactError(inputs[missing[0]], f"{stage}: input {missing[0]} does not exist")
    document = {
        "stage": stage,
        "histact_version": __version__,
        "settings": settings_plain,
        "inputs": file_hashes,
        "values": dict(values or {}),
    }
    input_stat = {}
    for name, path in inputs.items():
        if path is not None:
            status = os.stat(path)
            input_stat[name] = [status.st_size, status.st_mtime_ns]
    return StageKey(
        stage,
        sha256_text(canonical(document)),
        sha256_text(canonical({"settings": settings_plain, "values": dict(values or {})})),
        file_hashes,
        input_stat,
    )


def _plain_settings(settings: Any) -> Any:
    if hasattr(settings, "to_dict"):
        return settings.to_dict()
    if isinstance(settings, Mapping):
        return {k: _plain_settings(v) for k, v in settings.items()}
    return settings


@dataclass
class Manifest:
    """``stages.json`` of a folder: what each stage wrote there, under which key."""

    folder: Path
    stages: dict[str, dict[str, Any]] = field(default_factory=dict)
    status: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def read(cls, folder: PathLike) -> Manifest:
        """The folder's manifest; an empty one when it has none (or an unreadable one: its
        stages then rerun)."""
        folder = Path(folder)
        try:
            data = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return cls(folder)
        if not isinstance(data, dict) or data.get("schema") != SCHEMA:
            return cls(folder)
        stages = data.get("stages")
        extra = {k: v for k, v in data.items() if k not in ("schema", "status", "stages")}
        return cls(folder, dict(stages) if isinstance(stages, dict) else {},
                   str(data.get("status", "")), extra)  # fmt: skip

    def lookup(
        self, name: str, key: StageKey, hashes: Hashes, forced: bool = False
    ) -> tuple[dict[str, Any] | None, str]:
        """(the entry, "") when stage ``name`` can be reused, else (None, why it reruns)."""
        entry = self.stages.get(name)
        if forced:
            return None, "forced"
        if not entry:
            return None, "not run before"
        if entry.get("key") != key.key:
            return None, _why(entry, key)
        stats = entry.get("stat", {})
        for relative, digest in entry.get("outputs", {}).items():
            path = self.folder / relative
            try:
                status = os.stat(path)
            except FileNotFoundError:
                return None, f"output {relative} missing"
            if stats.get(relative) == [status.st_size, status.st_mtime_ns]:
                hashes.seed(path, status, digest)  # as recorded: same size, same time
            elif hashes(path) != digest:
                return None, f"output {relative} changed"
        return entry, ""

    def record(
        self,
        name: str,
        key: StageKey,
        outputs: Iterable[PathLike],
        hashes: Hashes,
        seconds: float,
        summary: Mapping[str, Any] | None = None,
        base: PathLike | None = None,
    ) -> dict[str, Any]:
        """Enter stage ``name``'s outputs (paths under ``base``, default the folder) with
        ``key``; returns the entry."""
        base = Path(base or self.folder)
        files = {Path(path).relative_to(base).as_posix(): Path(path) for path in outputs}
        entry = {
            "key": key.key,
            "histact_version": __version__,
            "settings_sha256": key.settings_sha256,
            "inputs": key.inputs,
            "input_stat": key.input_stat,
            "outputs": {},
            "stat": {},
            "seconds": round(float(seconds), 4),
            "summary": dict(summary or {}),
        }
        self.stages[name] = entry
        self._enter_outputs(entry, files, hashes)
        return entry

    @staticmethod
    def _enter_outputs(entry: dict[str, Any], files: Mapping[str, Path], hashes: Hashes) -> None:
        for relative, path in files.items():
            status = os.stat(path)
            entry["outputs"][relative] = hashes(path)
            entry["stat"][relative] = [status.st_size, status.st_mtime_ns]

    def replace_outputs(
        self, name: str, outputs: Iterable[PathLike], hashes: Hashes, seconds: float = 0.0
    ) -> None:
        """Stage ``name``'s outputs replaced by ``outputs`` (paths in the folder), under the
        key it was entered with, its seconds increased by ``seconds``: a stage whose files
        are rebuilt later in the same run (the study's report, after the evaluation)."""
        entry = self.stages[name]
        entry["outputs"], entry["stat"] = {}, {}
        entry["seconds"] = round(float(entry.get("seconds") or 0.0) + seconds, 4)
        files = {Path(path).relative_to(self.folder).as_posix(): Path(path) for path in outputs}
        self._enter_outputs(entry, files, hashes)

    def rehash(self, names: Iterable[str], hashes: Hashes) -> None:
        """Hash again the outputs of stages ``names`` (files changed after they were entered:
        records relocated from a staging folder)."""
        for name in names:
            if name in self.stages:
                entry = self.stages[name]
                files = {rel: self.folder / rel for rel in entry["outputs"]}
                entry["outputs"], entry["stat"] = {}, {}
                self._enter_outputs(entry, files, hashes)

    def text(self) -> str:
        from histact.provenance import json_text

        record = {"schema": SCHEMA, "status": self.status, **self.extra, "stages": self.stages}
        return json_text(record)

    def write(self, folder: PathLike | None = None) -> Path:
        """Write the manifest atomically into ``folder`` (default: its own)."""
        from histact.io.atomic import atomic_write

        path = Path(folder or self.folder) / MANIFEST
        with atomic_write(path, "w", encoding="utf-8", newline="\n") as handle:
            handle.write(self.text())
        return path


def _why(entry: Mapping[str, Any], key: StageKey) -> str:
    """Why an entry's key differs from ``key``, in words."""
    if entry.get("histact_version") != __version__:
        return f"histact {entry.get('histact_version')} -> {__version__}"
    changed = [
        name
        for name in sorted(set(key.inputs) | set(entry.get("inputs", {})))
        if entry.get("inputs", {}).get(name) != key.inputs.get(name)
    ]
    if entry.get("settings_sha256") != key.settings_sha256:
        changed.insert(0, "settings")
    return "changed: " + (", ".join(changed) if changed else "key")


__all__ = [
    "DEPENDS",
    "MANIFEST",
    "STAGES",
    "Hashes",
    "Manifest",
    "StageKey",
    "canonical",
    "file_sha256",
    "forced_stages",
    "stage_key",
]
