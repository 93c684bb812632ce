# @package _global_
# What makes the model's velocity good? SKPP-DPVCN with make train's data and schedule (the embedded set,
# 2 epochs at batch 4), 3 seeds per input set, job folders <inputs>_seed<seed>:
#   paper:     x, y, v_r, rcs (the paper's inputs)
#   dt:        + the sweep's time lag: without it the smear of a moving object over 7 sweeps cannot be told
#              from its extent
#   radial:    + vx, vy: the compensated radial velocity vector in the reference frame (v_r along the line of
#              sight from the point's radar), which carries the direction v_r is measured along
#   radial_dt: both
# Each job's metrics.json holds its AVEs beside the zero and velocity-profile references (velocity):
#   python -m radet.train -m experiment=velocity
# Resumable (resume=true): the same command again skips the jobs that have a metrics.json.
defaults:
  - override /model: skpp_dpvcn
  - _self_

task_name: velocity
resume: true
# The input sets as recorded (docs/results/embedded_velocity.md): at CenterPoint's 0.2 for the velocity, the
# default before the weight study; its weight-1 rows add
#   'model.head.code_weights=[1,1,1,1,1,1,1,1,1,1]' 'hydra.sweep.subdir=${inputs}_weight1_seed${seed}'
model:
  head:
    code_weights: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.2, 0.2]
inputs: paper
velocity_inputs:
  paper: [x, y, v_r, rcs]
  dt: [x, y, v_r, rcs, dt]
  radial: [x, y, v_r, rcs, vx, vy]
  radial_dt: [x, y, v_r, rcs, vx, vy, dt]

data:
  point_features: ${velocity_inputs.${inputs}}

callbacks:
  progress_bar: null  # a background sweep's log: no live bar
  velocity_references:
    enabled: true  # metrics.json's velocity: the AVEs beside zero and the velocity-profile fit

hydra:
  sweep:
    dir: ${oc.env:RADET_OUTPUT_DIR,logs}/${task_name}/${hydra.runtime.choices.data}
    subdir: ${inputs}_seed${seed}
  sweeper:
    params:
      seed: 0,1,2
      inputs: paper,dt,radial,radial_dt
  callbacks:
    job_status:
      _target_: radet.lit.callbacks.JobStatusCallback
