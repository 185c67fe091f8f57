"""``python -m hics_jax.cli``: the same as the ``hics`` command."""

import sys

from ._app import main

sys.exit(main())
