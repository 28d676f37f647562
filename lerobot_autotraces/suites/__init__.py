"""Benchmark suites (`autotraces-benchmark`): training runs with stock lerobot-train, the paper's claims as
paired intervals, the closed-loop block, and the one owner of the paths a suite writes and removes."""
