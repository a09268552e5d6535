"""Benchmarks and accuracy runs (not part of the default test run): ``python -m bench.accuracy``."""
