"""Benchmarks: ``python -m tools.bench [NAME ...]`` runs them (``make bench`` all)."""
