# Paper variant skpp_sscn: renderer skpp, backbone sscn; `model/renderer=... model/backbone=...` also work.
defaults:
  - renderer: skpp
  - backbone: sscn
  - head: center
  - _self_

_target_: radet.modules.detector.SparseRadarDetector
name: skpp_sscn
