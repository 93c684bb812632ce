"""Benchmarks: ``python -m radet.bench <name> [args]``. Each prints ratios against a baseline
measured in the same run, and the device it ran on."""
