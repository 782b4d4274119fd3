"""``python -m corerl_jax.stability`` (see :mod:`corerl_jax.stability.cli`).

XLA's C++ log level is set before jax is imported (the package imports none), as the
sweep's launcher does (``corerl_jax.cli.prepare_process``): loading a cached program logs
two harmless lines ("Assume version compatibility", "+prefer-no-gather ... SIGILL"), some
hundred on a warm run. To see the log, set TF_CPP_MIN_LOG_LEVEL=0.
"""

import os
import sys

if "jax" not in sys.modules:
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")

from corerl_jax.stability.cli import main  # after the log level

if __name__ == "__main__":
    main()
