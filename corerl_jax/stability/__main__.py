"""``python -m corerl_jax.stability`` (see :mod:`corerl_jax.stability.cli`)."""

from corerl_jax.stability.cli import main

if __name__ == "__main__":
    main()
