# Paper variant spp_dpvcn: renderer spp, backbone dpvcn; `model/renderer=... model/backbone=...` also work.
defaults:
  - renderer: spp
  - backbone: dpvcn
  - head: center
  - _self_

_target_: radet.modules.detector.SparseRadarDetector
name: spp_dpvcn
