import jax

# Catch silent broadcasting bugs (rlax's convention).
jax.config.update("jax_numpy_rank_promotion", "raise")
