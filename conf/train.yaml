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
