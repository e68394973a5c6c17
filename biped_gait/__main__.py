"""``python -m biped_gait``: the ``biped-gait`` command line (see :mod:`biped_gait.cli`)."""

import sys

from biped_gait.cli import main

if __name__ == '__main__':
    sys.exit(main())
