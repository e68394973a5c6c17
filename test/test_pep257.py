"""ament_pep257 over the whole repository, Google docstring convention."""

import logging
from pathlib import Path

from ament_pep257.main import main
import pytest

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    """The docstrings pass ament_pep257 with the Google convention.

    ``__init__`` and magic methods need no docstring of their own (D105, D107):
    Google style documents the constructor in the class docstring.
    """
    monkeypatch.chdir(REPO)
    logging.disable(logging.INFO)  # pydocstyle logs every file it checks at INFO
    try:
        rc = main(argv=['.', '--convention', 'google', '--add-ignore', 'D105', 'D107',
                        '--exclude', 'build', 'install', 'log'])
    finally:
        logging.disable(logging.NOTSET)
    errors = capsys.readouterr().err  # one line per error; stdout lists the files
    assert rc == 0, f'Found code style errors / warnings:\n{errors}'
