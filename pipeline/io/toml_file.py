"""Read a TOML file a user gives (a spec, a map, a session), with errors naming the file."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

from histact.errors import HistactError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib


def read_toml(path: str | os.PathLike[str], what: str) -> dict[str, Any]:
    """The parsed TOML document at ``path``; HistactError naming the file when it is absent
    ("no such file (``what``)") or not valid UTF-8 TOML."""
    path = Path(path)
    if not path.is_file():
        raise HistactError(path, f"no such file ({what})")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise HistactError(path, f"is not valid TOML ({error})") from None
