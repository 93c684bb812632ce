# Paper variant skpbev_sscn: renderer skpbev, backbone sscn; `model/renderer=... model/backbone=...` also work.
defaults:
  - renderer: skpbev
  - backbone: sscn
  - head: center
  - _self_

_target_: radet.modules.detector.SparseRadarDetector
name: skpbev_sscn
