"""Throughput benchmarks (``locobench perf``), apart from the results data path."""
