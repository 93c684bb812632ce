# Paper variant spp_sscn: renderer spp, backbone sscn; `model/renderer=... model/backbone=...` also work.
defaults:
  - renderer: spp
  - backbone: sscn
  - head: center
  - _self_

_target_: radet.modules.detector.SparseRadarDetector
name: spp_sscn
