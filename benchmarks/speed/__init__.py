"""The speed measurements: throughput, FLOPs, memory, compile and start-up seconds, against
peers where there are any, written to ``benchmarks/results/``. ``benchlib.py`` holds their
shared timing and peer-process machinery; ``run.py`` runs the headline set."""
