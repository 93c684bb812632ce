# DPVCN: the same encoder built from DPVC blocks (voxel padding, SSC branch + KPConv branch, r = 3.75 m).
defaults:
  - sscn
  - _self_

block: dpvc
block_options:
  kpconv_radius: 3.75
  kpconv_radius_per_stride: false
  num_kernel_points: 15
  max_neighbors: 16
