"""The studies: each reruns an experiment (the paper's, or a cross-check against a peer)
and writes its report and figures to ``benchmarks/reports/``. Each has a ``--smoke`` or
tiny-size path that ``tests/test_benchmark_scripts.py`` runs."""
