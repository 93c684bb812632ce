# Paper variant skpbev_dpvcn: renderer skpbev, backbone dpvcn; `model/renderer=... model/backbone=...` also work.
defaults:
  - renderer: skpbev
  - backbone: dpvcn
  - head: center
  - _self_

_target_: radet.modules.detector.SparseRadarDetector
name: skpbev_dpvcn
