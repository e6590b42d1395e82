"""Benchmarks: `make bench` runs them all and writes JSON under benchmarks/results/."""
