"""What a sweep leaves for people to read: ``results.csv`` (:mod:`.results`), ``summary.csv``
with bootstrap intervals and the recommended λ (:mod:`.stats`), the figures (:mod:`.plot`,
``python -m corerl_jax.outputs.plot DIR``) and the Theorem 1 check (:mod:`.variance`).

Host-side NumPy and matplotlib on a sweep folder's files: nothing here traces a learner or
knows the sweep's loop (the sweep calls these, never the reverse), so a finished folder is
redrawn from its files alone. Importing this package imports none of its modules.
"""
