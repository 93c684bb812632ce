# @package _global_
# A real nuScenes copy: root from NUSCENES_ROOT or `data.root=...`; v1.0-trainval by default,
# `data.version=v1.0-mini data.train_split=mini_train data.val_split=mini_val` for the mini set.
# The paper's schedule: 30 epochs at batch 32 (per device with trainer=ddp: set data.batch_size).
defaults:
  - synthetic
  - _self_

data:
  root: ${oc.env:NUSCENES_ROOT,null}
  version: v1.0-trainval
  train_split: train
  val_split: val
  generate: null
  batch_size: 32
  pin_memory: true
  num_workers: 8

trainer:
  max_epochs: 30
fps_frames: 50
test: true
