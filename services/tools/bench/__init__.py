"""Benchmarks (`carmi bench ...`): each prints one JSON object on stdout."""
