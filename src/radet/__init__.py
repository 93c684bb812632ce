"""radet: sparse radar object detection on nuScenes (SKPP renderers, DPVCN backbones).

Pipeline: radar sweeps -> point cloud in the reference ego frame -> sparse BEV grid -> sparse
backbone -> sparse centre heads -> oriented boxes -> nuScenes detection metrics.
"""

__version__ = "0.1.0"
