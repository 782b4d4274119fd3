"""``python -m corerl_jax.stability`` (:mod:`corerl_jax.stability.cli`), with XLA's C++ log
level set before jax starts, as ``corerl_jax.cli.prepare_process`` does: each cached program
it loads logs harmless lines (TF_CPP_MIN_LOG_LEVEL=0 shows them).
"""

import os
import sys

if "jax" not in sys.modules:
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")

from corerl_jax.stability.cli import main  # after the log level

if __name__ == "__main__":
    main()
