"""ament_flake8 over the whole repository (ROS 2 Jazzy ament_python template)."""

from pathlib import Path

from ament_flake8.main import main_with_errors
import pytest

REPO = Path(__file__).resolve().parent.parent
# ament_flake8.ini plus `docstring-convention = google` and the package's import names.
CONFIG = REPO / 'setup.cfg'
# Folders that a colcon build in the source tree creates; ament_flake8 itself skips
# folders starting with '.' or '_' (.venv, .git, __pycache__).
EXCLUDES = ['build', 'install', 'log']


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    """The code passes ament_flake8 (99 columns, single quotes, Google import order)."""
    monkeypatch.chdir(REPO)
    rc, errors = main_with_errors(argv=['--config', str(CONFIG), '--exclude', *EXCLUDES])
    capsys.readouterr()  # drop the report (source excerpts, file list): errors follow
    assert rc == 0, \
        'Found %d code style errors / warnings:\n' % len(errors) + \
        '\n'.join(errors)
