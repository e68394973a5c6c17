"""``python -m biped_gait``: the ``biped-gait`` command line (:mod:`biped_gait.analysis.cli`)."""

import sys

from biped_gait.analysis.cli import main

if __name__ == '__main__':
    sys.exit(main())
