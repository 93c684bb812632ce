# SKPP: multi-grid rendering, f = BN(f_SPP) + BN(f_SKPBEV), on the same occupied cells.
defaults:
  - spp@renderers.spp
  - skpbev@renderers.skpbev
  - _self_

_target_: radet.modules.renderers.MultiGridRenderer
out_channels: 32
