# Sparse PointPillars (the paper's baseline renderer).
_target_: radet.modules.renderers.SPP
point_features: ${data.point_features}
grid: ${grid}
out_channels: 32
