# @package _global_
# The paper's claim at 150 m (docs/data.md "MAN TruckScenes"): SKPP-DPVCN, SPP-SSCN, PointPillars and
# KPPillarsBEV x 3 seeds on TruckScenes' 150 m grid (conf/profile/truckscenes.yaml), scored by the devkit's
# TruckScenesEval (val/mAP, val/car_mAP) and split into 0-60 m and 60-150 m:
#   python -m radet.train -m experiment=truckscenes data=truckscenes_synthetic   # the embedded set (CPU)
#   python -m radet.train -m experiment=truckscenes trainer=gpu                  # a copy: TRUCKSCENES_ROOT
# Resumable as experiment=vod: the same command again skips the jobs that have a metrics.json and continues an
# interrupted one from its last.ckpt; job folders <model>_seed<seed> under a folder per data choice.
defaults:
  - override /data: truckscenes
  - _self_

task_name: truckscenes
resume: true
# The sweep's recorded jobs (docs/results/runs/truckscenes_synthetic) were trained with CenterPoint's 0.2 for
# the velocity: kept for its remaining seeds, so that the table compares like with like.
model:
  head:
    code_weights: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.2, 0.2]

callbacks:
  progress_bar: null  # a background sweep's log: no live bar

trainer:
  check_val_every_n_epoch: ${trainer.max_epochs}

hydra:
  sweep:
    dir: ${oc.env:RADET_OUTPUT_DIR,logs}/${task_name}/${hydra.runtime.choices.data}
    subdir: ${hydra:runtime.choices.model}_seed${seed}
  sweeper:
    params:
      seed: 0,1,2
      model: skpp_dpvcn,spp_sscn,pointpillars,kppillarsbev
  callbacks:
    job_status:
      _target_: radet.lit.callbacks.JobStatusCallback
