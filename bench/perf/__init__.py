"""Benchmarks behind `reconbench perf`."""
