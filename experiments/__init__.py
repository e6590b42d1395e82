"""Experiments: studies that answer a question once (their results go to docs/), as opposed to benchmarks/, which
measure speed and memory on every `make bench`."""
