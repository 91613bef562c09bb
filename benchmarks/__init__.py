"""Benchmark scripts (run as ``python benchmarks/<name>.py``); ``problems`` and ``peers`` are also
importable as ``benchmarks.problems`` / ``benchmarks.peers`` (``tests/test_ipddp.py``)."""
