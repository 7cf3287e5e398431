"""Benchmarks: runnable scripts printing a table (medians, ratios against an in-run baseline)."""
