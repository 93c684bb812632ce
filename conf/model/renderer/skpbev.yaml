# Sparse KPBEV: KPConv at each occupied cell's centre over the raw points (paper: 15 kernel points, r = 1.5 m).
_target_: radet.modules.renderers.SKPBEV
point_features: ${data.point_features}
grid: ${grid}
out_channels: 32
radius: 1.5
num_kernel_points: 15
sigma: null  # 0.4 * radius
max_neighbors: 32
