# Sparse KPBEV: KPConv at each occupied cell's centre over the raw points (paper: 15 kernel points, r = 1.5 m).
_target_: radet.modules.renderers.SKPBEV
point_features: ${data.point_features}
grid: ${grid}
out_channels: 32
radius: 1.5
num_kernel_points: 15
sigma: null  # 0.48 * radius (KPConv-PyTorch: KP_extent / conv_radius = 1.2 / 2.5; docs/paper.md)
max_neighbors: null  # every point within the radius; an int caps it (logged when it truncates)
constant_feature: false  # opt-in extension: a constant 1 beside the point features
