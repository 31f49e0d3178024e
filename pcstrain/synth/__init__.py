"""Analytic image synthesis: exact ground truth for tests, benchmarks and the demo."""
