"""nuScenes tables -> sample index -> radar frames -> batches, and the synthetic dataset generator.

This package never imports :mod:`radet.modules`.
"""
