"""Benchmarks run as a study: ``python -m studies.bench NAME``; timings are printed and written as JSON, never asserted."""
