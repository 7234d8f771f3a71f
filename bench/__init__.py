"""Benchmark scripts (``python -m bench.<name>`` from the repository root).

They print figures and never assert: the machines are shared and noisy, so a figure
means something only beside its baseline measured in the same run. Not shipped in the
wheel. ``python -m bench.all`` runs the quick set and prints docs/performance.md's
table.
"""
