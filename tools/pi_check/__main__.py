"""``python -m pi_check`` (with ``tools`` on ``PYTHONPATH``): see :mod:`pi_check.run`."""

import sys

from pi_check.run import main

sys.exit(main())
