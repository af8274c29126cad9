"""The console script answers --help and --version (the runner commands arrive with their issue)."""

import subprocess
import sys

from typer.testing import CliRunner

from lcons import __version__
from lcons.cli import app

runner = CliRunner()


def test_version():
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.stdout.strip() == f"lcons {__version__}"


def test_help():
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    assert "Lie groups" in result.stdout


def test_installed_console_script_runs():
    # through the interpreter's own entry point, as `lcons --version` would
    out = subprocess.run([sys.executable, "-m", "lcons", "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == f"lcons {__version__}"
