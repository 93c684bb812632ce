# Paper variant skpp_dpvcn: renderer skpp, backbone dpvcn; `model/renderer=... model/backbone=...` also work.
defaults:
  - renderer: skpp
  - backbone: dpvcn
  - head: center
  - _self_

_target_: radet.modules.detector.SparseRadarDetector
name: skpp_dpvcn
