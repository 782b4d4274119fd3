"""The benchmarks: ``studies/`` write ``reports/`` (what the learners achieve), ``speed/``
writes ``results/`` (how fast and how large), and ``common.py`` holds what both use.

Not part of the installed package: each script puts the repository root on ``sys.path``
itself, so ``python benchmarks/speed/run.py`` works from a checkout. Nothing in
``common.py`` imports from ``studies/`` or ``speed/``, and no study imports a speed script
or the other way round.
"""
