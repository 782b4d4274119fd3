"""What a sweep leaves for people to read: its tables, their statistics and its figures.

* :mod:`.results`: ``results.csv`` (the schema, the exact writer, a reader, a summary);
* :mod:`.stats`: ``summary.csv``, bootstrap intervals over seeds per grid cell, and the
  recommended λ;
* :mod:`.plot` (``python -m corerl_jax.outputs.plot DIR``), :mod:`.plot_axes`,
  :mod:`.plot_style`: the paper's figures and those of a grid axis;
* :mod:`.variance`: the empirical check of Theorem 1 from ``probes.npz``.

Host-side NumPy and matplotlib on the files of a sweep's folder. Nothing here traces or
runs a learner or knows the sweep's loop: the sweep calls these, never the other way
round, and a finished folder is redrawn from its files alone. Importing this package
imports none of its modules.
"""
