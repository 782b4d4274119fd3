"""``python -m corerl_jax.sweep``: the same launcher as the ``corerl-sweep`` script."""

import sys

from corerl_jax.cli import main

sys.exit(main())
