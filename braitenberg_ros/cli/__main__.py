# SPDX-License-Identifier: Apache-2.0
"""``python -m braitenberg_ros.cli``: the ``braitenberg`` command."""

import sys

from . import main

sys.exit(main())
