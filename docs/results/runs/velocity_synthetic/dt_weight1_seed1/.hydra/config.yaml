task_name: velocity
seed: 1
ckpt_path: null
resume: true
optimized_metric: val/car_AP_4.0
grid:
  _target_: radet.modules.sparse.BEVGrid
  x_min: -60.0
  x_max: 60.0
  y_min: -60.0
  y_max: 60.0
  cell_size: 0.5
module:
  _target_: radet.lit.detector.RadarDetector
  net: ${model}
  optimizer:
    _target_: torch.optim.AdamW
    _partial_: true
    lr: 0.001
    weight_decay: 0.01
  scheduler:
    _target_: torch.optim.lr_scheduler.OneCycleLR
    _partial_: true
    max_lr: ${module.optimizer.lr}
    pct_start: 0.4
    div_factor: 10.0
  nan_policy: stop
  metric_ground_truth: tables
paths:
  root_dir: ${hydra:runtime.cwd}
  data_dir: ${oc.env:RADET_DATA_DIR,${paths.root_dir}/data}
  log_dir: ${oc.env:RADET_OUTPUT_DIR,${paths.root_dir}/logs}
  output_dir: ${hydra:runtime.output_dir}
trainer:
  _target_: lightning.pytorch.Trainer
  default_root_dir: ${paths.output_dir}
  accelerator: auto
  devices: 1
  precision: 32
  gradient_clip_val: 10.0
  log_every_n_steps: 10
  check_val_every_n_epoch: 1
  num_sanity_val_steps: 0
  deterministic: false
  enable_model_summary: false
  max_epochs: 2
data:
  _target_: radet.data.nuscenes.datamodule.NuScenesDataModule
  root: ${paths.data_dir}/synthetic
  version: v1.0-mini
  train_split: mini_train
  val_split: mini_val
  test_split: null
  nsweeps: 7
  point_features: ${velocity_inputs.${inputs}}
  point_range:
  - ${grid.x_min}
  - ${grid.y_min}
  - ${grid.x_max}
  - ${grid.y_max}
  state_filter: null
  min_distance: 1.0
  rcs_noise_std: 0.7
  augment: null
  num_workers: 0
  pin_memory: false
  persistent_workers: false
  seed: ${seed}
  cache_dir: null
  on_bad_file: error
  on_empty: keep
  generate:
    seed: 0
    scenes: 10
    duration: 20.0
  val_root: null
  val_generate: null
  batch_size: 4
model:
  renderer:
    renderers:
      spp:
        _target_: radet.modules.renderers.SPP
        point_features: ${data.point_features}
        grid: ${grid}
        out_channels: 32
      skpbev:
        _target_: radet.modules.renderers.SKPBEV
        point_features: ${data.point_features}
        grid: ${grid}
        out_channels: 32
        radius: 1.5
        num_kernel_points: 15
        sigma: null
        max_neighbors: null
        constant_feature: false
    _target_: radet.modules.renderers.MultiGridRenderer
    out_channels: 32
  backbone:
    _target_: radet.modules.backbones.SparseEncoderFPN
    _partial_: true
    channels:
    - 72
    - 96
    - 128
    - 146
    - 160
    block:
      _target_: radet.modules.backbones.DPVCBlock
      _partial_: true
      geometry: ${grid}
      kpconv_radius: 3.75
      kpconv_radius_per_stride: false
      num_kernel_points: 15
      kpconv_sigma: null
      max_neighbors: null
      skip_padding_zeros: true
    fpn_channels: 128
    fpn_layers: 2
    first_block_stride: 1
    out_strides:
    - 2
    - 4
  head:
    _target_: radet.modules.heads.SparseCenterHead
    _partial_: true
    class_names:
    - car
    - truck
    - bus
    - trailer
    - construction_vehicle
    - pedestrian
    - motorcycle
    - bicycle
    - traffic_cone
    - barrier
    geometry: ${grid}
    branches:
      coarse:
        stride: 4
        classes:
        - car
        - truck
        - bus
        - trailer
        - construction_vehicle
        - barrier
      fine:
        stride: 2
        classes:
        - pedestrian
        - motorcycle
        - bicycle
        - traffic_cone
    hidden_channels: 64
    heatmap_weight: 1.0
    regression_weight: 0.25
    code_weights:
    - 1
    - 1
    - 1
    - 1
    - 1
    - 1
    - 1
    - 1
    - 1
    - 1
    score_threshold: 0.1
    top_k: 500
    nms_iou: 0.2
    max_detections: 500
    min_radius: 1
    candidates: 4
  _target_: radet.modules.detector.SparseRadarDetector
  name: ${hydra:runtime.choices.model/renderer}_${hydra:runtime.choices.model/backbone}
callbacks:
  bev_plot:
    _target_: radet.lit.callbacks.BEVPlotCallback
    num_samples: 4
    every_n_epochs: 1
    score_threshold: 0.3
  model_checkpoint:
    _target_: lightning.pytorch.callbacks.ModelCheckpoint
    dirpath: ${paths.output_dir}/checkpoints
    filename: epoch_{epoch:03d}
    monitor: val/car_AP_4.0
    mode: max
    save_last: true
    auto_insert_metric_name: false
  learning_rate_monitor:
    _target_: lightning.pytorch.callbacks.LearningRateMonitor
    logging_interval: step
  progress_bar: null
  model_summary:
    _target_: radet.lit.callbacks.ModelSummary
    max_depth: 1
  velocity_references:
    _target_: radet.lit.velocity_references.VelocityReferences
    folder: ${paths.output_dir}
    enabled: true
    max_time_lag: 0.25
    margin: 0.0
    ridge: 0.1
logger:
  tensorboard:
    _target_: lightning.pytorch.loggers.TensorBoardLogger
    save_dir: ${paths.output_dir}/tensorboard
    name: null
    default_hp_metric: false
fps_frames: 10
test: false
inputs: dt
velocity_inputs:
  paper:
  - x
  - 'y'
  - v_r
  - rcs
  dt:
  - x
  - 'y'
  - v_r
  - rcs
  - dt
  radial:
  - x
  - 'y'
  - v_r
  - rcs
  - vx
  - vy
  radial_dt:
  - x
  - 'y'
  - v_r
  - rcs
  - vx
  - vy
  - dt
