# Sparse centre heads at two strides: coarse for large classes, fine for small ones (VRUs, cones).
# A partial: the detector builds it with in_channels = its backbone's out_channels.
_target_: radet.modules.heads.SparseCenterHead
_partial_: true
class_names: [car, truck, bus, trailer, construction_vehicle, pedestrian, motorcycle, bicycle, traffic_cone, barrier]
geometry: ${grid}
branches:
  coarse:
    stride: 4
    classes: [car, truck, bus, trailer, construction_vehicle, barrier]
  fine:
    stride: 2
    classes: [pedestrian, motorcycle, bicycle, traffic_cone]
hidden_channels: 64
heatmap_weight: 1.0
regression_weight: 0.25
# L1 weight per regression value (offset 2, z, log size 3, sin/cos yaw, velocity 2): 1.0 each. CenterPoint's
# 0.2 for the velocity gave car AVE 3.08 m/s (0.88 of predicting zero) against 1.19 at 1.0, AP unchanged
# within the seeds' spread (docs/paper.md, docs/results/embedded_velocity.md); runs before 2026-12-22 used it:
# 'model.head.code_weights=[1,1,1,1,1,1,1,1,0.2,0.2]'.
code_weights: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
score_threshold: 0.1
top_k: 500
nms_iou: 0.2
max_detections: 500
min_radius: 1
candidates: 4
