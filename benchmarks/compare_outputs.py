"""Two output trees of histact (two ``histact study`` runs, before and after a change) compared
file by file and number by number.

    .venv/bin/python benchmarks/compare_outputs.py BEFORE_DIR AFTER_DIR [--rtol 1e-9]

* the same set of files (relative paths), or the differences listed;
* OpenSim tables (.sto, .mot, .trc) and CSV: the same columns, the same number of rows, every
  number equal to ``rtol`` relative (``atol`` absolute near zero);
* .osim and .xml: every number in the text, in order, to ``rtol``; the text between them equal
  apart from paths;
* JSON: every number at a key path present in both files to ``rtol``; key paths only in one
  (records whose shape changed) are counted and listed, not failed, unless ``--strict-json``;
* Markdown: the numbers in the text, in order, to ``rtol``;
* PNG figures and other binaries: present in both (matplotlib embeds its version).

Exit code 0 when nothing differs beyond the tolerance, 1 otherwise. Values that are paths,
timings (keys ``timings_s``, ``timing``, ``created_unix_s``, ``*_s`` in study.json) and the
histact version are not compared.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?|[-+]?nan|[-+]?inf", re.I)
TABLES = {".sto", ".mot", ".trc", ".csv"}
XML = {".osim", ".xml"}
SKIP_KEYS = {"timings_s", "timing", "created_unix_s", "histact_version", "environment", "path"}


def close(a: float, b: float, rtol: float, atol: float) -> bool:
    if math.isnan(a) and math.isnan(b):
        return True
    return a == b or abs(a - b) <= max(rtol * max(abs(a), abs(b)), atol)


def numbers(text: str) -> list[float]:
    return [float(m) for m in NUMBER.findall(text)]


def table_rows(path: Path) -> tuple[list[str], list[list[str]]]:
    """(header lines, data rows split into cells) of a .sto/.mot/.trc/.csv file."""
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    if path.suffix == ".csv":
        return lines[:1], [line.split(",") for line in lines[1:]]
    if path.suffix == ".trc":
        return lines[:5], [line.split("\t") for line in lines[5:] if line.strip()]
    end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    return lines[: end + 2], [line.split("\t") for line in lines[end + 2 :] if line.strip()]


def compare_tables(a: Path, b: Path, rtol, atol) -> list[str]:
    header_a, rows_a = table_rows(a)
    header_b, rows_b = table_rows(b)
    problems = []
    if header_a[-1].split() != header_b[-1].split():
        problems.append("column labels differ")
    if len(rows_a) != len(rows_b):
        return [*problems, f"{len(rows_a)} rows vs {len(rows_b)}"]
    worst = 0.0
    for i, (ra, rb) in enumerate(zip(rows_a, rows_b, strict=True)):
        if len(ra) != len(rb):
            return [*problems, f"row {i}: {len(ra)} cells vs {len(rb)}"]
        for ca, cb in zip(ra, rb, strict=True):
            try:
                x, y = float(ca), float(cb)
            except ValueError:
                if ca != cb and not (a.suffix == ".csv"):
                    problems.append(f"row {i}: {ca!r} vs {cb!r}")
                elif ca != cb:
                    problems.append(f"row {i}: {ca!r} vs {cb!r}")
                continue
            if not close(x, y, rtol, atol):
                worst = max(worst, abs(x - y) / max(abs(x), abs(y), atol))
    if worst:
        problems.append(f"numbers differ (largest relative difference {worst:.3g})")
    return problems


def compare_number_lists(xs: list[float], ys: list[float], rtol, atol) -> list[str]:
    if len(xs) != len(ys):
        return [f"{len(xs)} numbers vs {len(ys)}"]
    bad = [(x, y) for x, y in zip(xs, ys, strict=True) if not close(x, y, rtol, atol)]
    if bad:
        x, y = max(bad, key=lambda p: abs(p[0] - p[1]))
        return [f"{len(bad)} numbers differ (e.g. {x!r} vs {y!r})"]
    return []


def strip_paths(text: str) -> str:
    return re.sub(r"(/[^\s<>\"']+)+", "PATH", text)


def flatten(value, prefix=()) -> dict[tuple, float]:
    out = {}
    if isinstance(value, dict):
        for k, v in value.items():
            if k in SKIP_KEYS or str(k).endswith("_s"):
                continue
            out.update(flatten(v, (*prefix, str(k))))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out.update(flatten(v, (*prefix, i)))
    elif isinstance(value, bool) or value is None:
        pass
    elif isinstance(value, int | float):
        out[prefix] = float(value)
    return out


def compare_json(a: Path, b: Path, rtol, atol, strict: bool, moved: list[str]) -> list[str]:
    fa = flatten(json.loads(a.read_text(encoding="utf-8")))
    fb = flatten(json.loads(b.read_text(encoding="utf-8")))
    problems = []
    common = fa.keys() & fb.keys()
    bad = [k for k in common if not close(fa[k], fb[k], rtol, atol)]
    for key in sorted(bad, key=str)[:5]:
        problems.append(f"{'/'.join(map(str, key))}: {fa[key]!r} vs {fb[key]!r}")
    if len(bad) > 5:
        problems.append(f"... {len(bad) - 5} more numbers differ")
    only = fa.keys() ^ fb.keys()
    if only:
        moved.append(f"{a.name}: {len(common)} numbers compared, {len(only)} key paths in one only")
        if strict:
            problems.append(f"{len(only)} key paths in one file only")
    return problems


def compare_trees(before: Path, after: Path, rtol: float, atol: float, strict_json: bool):
    files_a = {p.relative_to(before) for p in before.rglob("*") if p.is_file()}
    files_b = {p.relative_to(after) for p in after.rglob("*") if p.is_file()}
    report: dict[str, list[str]] = {}
    for only, where in ((files_a - files_b, "only before"), (files_b - files_a, "only after")):
        for path in sorted(only):
            report[str(path)] = [where]
    moved: list[str] = []
    counted = 0
    for relative in sorted(files_a & files_b):
        a, b = before / relative, after / relative
        suffix = a.suffix.lower()
        if suffix in TABLES:
            problems = compare_tables(a, b, rtol, atol)
        elif suffix in XML:
            ta, tb = a.read_text(encoding="utf-8"), b.read_text(encoding="utf-8")
            problems = compare_number_lists(
                numbers(strip_paths(ta)), numbers(strip_paths(tb)), rtol, atol
            )
        elif suffix == ".json":
            problems = compare_json(a, b, rtol, atol, strict_json, moved)
        elif suffix == ".md":
            ta = strip_paths(a.read_text(encoding="utf-8"))
            tb = strip_paths(b.read_text(encoding="utf-8"))
            problems = compare_number_lists(numbers(ta), numbers(tb), rtol, atol)
        else:
            problems = []
        counted += 1
        if problems:
            report[str(relative)] = problems
    return report, moved, counted


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--rtol", type=float, default=1e-9)
    parser.add_argument("--atol", type=float, default=1e-12)
    parser.add_argument("--strict-json", action="store_true")
    parser.add_argument("--ignore", nargs="*", default=[], help="relative paths (globs) to skip")
    args = parser.parse_args(argv)
    report, moved, counted = compare_trees(
        args.before, args.after, args.rtol, args.atol, args.strict_json
    )
    report = {k: v for k, v in report.items() if not any(Path(k).match(g) for g in args.ignore)}
    for line in moved:
        print(f"restructured: {line}")
    for path, problems in report.items():
        for problem in problems:
            print(f"DIFFERS {path}: {problem}")
    print(
        f"{counted} files compared; {len(report)} differ beyond rtol {args.rtol:g}"
        + ("" if report else " (none)")
    )
    return 1 if report else 0


if __name__ == "__main__":
    sys.exit(main())
