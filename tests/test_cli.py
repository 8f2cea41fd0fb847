import subprocess
import sys

from histact import __version__
from histact.cli import main


def test_version_flag_prints_the_package_version(capsys):
    try:
        main(["--version"])
    except SystemExit as stop:
        assert stop.code == 0
    assert capsys.readouterr().out.strip() == f"histact {__version__}"


def test_console_entry_point_runs_as_a_module():
    done = subprocess.run(
        [sys.executable, "-m", "histact", "--help"], capture_output=True, text=True
    )
    assert done.returncode == 0
    assert "histact" in done.stdout
