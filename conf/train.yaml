# Entry config of `python -m radet.train` (Hydra). Groups are composed in this order;
# `experiment=` overrides anything (global package), as in lightning-hydra-template.
defaults:
  - _self_
  - paths: default
  - data: synthetic
  - model: skpp_dpvcn
  - trainer: default
  - hydra: default
  - optional experiment: null

task_name: train
seed: 0

# The BEV grid (paper: [-60, 60) m in x and y, 0.5 m cells), read by data, renderers, backbone and heads.
grid:
  _target_: radet.modules.sparse.BEVGrid
  x_min: -60.0
  x_max: 60.0
  y_min: -60.0
  y_max: 60.0
  cell_size: 0.5
