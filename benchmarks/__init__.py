"""The benchmark suite: ``make bench`` runs ``benchmarks/run.py``; see docs/performance.md."""
