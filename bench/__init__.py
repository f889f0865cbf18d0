"""Benchmarks of the DRHC fleet: the per-step controller QP against a reference solver, and the
simulated-time runner's throughput. Run with ``make bench`` (``python -m bench``); ``--quick``
runs a reduced version. See ``bench/README.md`` for how to read the tables."""
