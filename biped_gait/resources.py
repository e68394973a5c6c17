"""Where the package's data files (config/, urdf/) are, in a source tree or installed."""

import os
from pathlib import Path
import sys

PACKAGE = 'biped_gait'


def share_dir() -> Path:
    """The directory holding ``config/`` and ``urdf/``.

    Looked up in order: ``$BIPED_GAIT_SHARE``; the source checkout this module was
    imported from; ``<prefix>/share/biped_gait`` for the running interpreter's
    prefix and every ``AMENT_PREFIX_PATH`` entry.
    """
    env = os.environ.get('BIPED_GAIT_SHARE')
    candidates = [Path(env)] if env else []
    candidates.append(Path(__file__).resolve().parent.parent)
    prefixes = [sys.prefix] + os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    candidates += [Path(p) / 'share' / PACKAGE for p in prefixes if p]
    for candidate in candidates:
        if (candidate / 'config' / 'gait.yaml').is_file():
            return candidate
    raise FileNotFoundError(
        f'cannot find the {PACKAGE} data files (config/gait.yaml) in any of: '
        + ', '.join(str(c) for c in candidates))


def config_path(name: str) -> Path:
    """Path of ``config/<name>``."""
    return share_dir() / 'config' / name


def urdf_path(name: str = 'biped.urdf') -> Path:
    """Path of ``urdf/<name>``."""
    return share_dir() / 'urdf' / name
