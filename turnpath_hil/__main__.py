"""``python -m turnpath_hil ...``: the ``turnpath-hil`` command (:func:`turnpath_hil.cli.main`)."""

import sys

from turnpath_hil.cli import main

if __name__ == "__main__":
    sys.exit(main())
