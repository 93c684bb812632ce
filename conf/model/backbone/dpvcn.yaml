# DPVCN: the same encoder built from DPVC blocks (voxel padding, SSC branch + KPConv branch, r = 3.75 m).
# Choices the paper leaves open are listed with their reasons in docs/paper.md.
defaults:
  - sscn
  - _self_

block:
  _target_: radet.modules.backbones.DPVCBlock
  _partial_: true
  geometry: ${grid}
  kpconv_radius: 3.75  # paper; metres, the same at every stride (see kpconv_radius_per_stride)
  kpconv_radius_per_stride: false  # our choice: the paper gives one radius in metres
  num_kernel_points: 15  # paper gives 15 for SKPBEV; the same kernel for the DPVC KPConv (our choice)
  kpconv_sigma: null  # 0.48 * radius (KPConv-PyTorch: KP_extent / conv_radius = 1.2 / 2.5)
  max_neighbors: null  # every cell within the radius; an int caps it (logged when it truncates)
  skip_padding_zeros: true  # exact: first layers read only the unpadded sites (padded ones are zero)
