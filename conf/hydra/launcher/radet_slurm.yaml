# SLURM launcher for radet multiruns: one SLURM job per Hydra job (a job array), via the
# hydra-submitit-launcher plugin (its `hydra/launcher=submitit_slurm`, of which this is a copy with
# radet's sizes). Use:
#   python -m radet.train -m experiment=ablation hydra/launcher=radet_slurm hydra.launcher.partition=gpu
# Each job trains one model on one GPU (trainer=gpu is the sensible pairing); for DDP over several GPUs
# per job set trainer=ddp trainer.devices=N hydra.launcher.gpus_per_node=N hydra.launcher.tasks_per_node=N
# (Lightning reads the SLURM task layout). The submitting command waits for the jobs, as the basic
# launcher does; submitit's logs of each job are in <sweep dir>/.submitit/<job id>/.
defaults:
  - submitit_slurm
  - _self_

# The cluster's GPU partition: set it (`hydra.launcher.partition=gpu`); null submits to the cluster's default
# partition. (A `???` here would not make it required: Hydra merges this file onto the plugin's structured
# config, and a missing value does not replace its default.) Also `account`, `qos`, `constraint`, `gres`.
partition: null
# One epoch of nuScenes train (28k samples, batch 32) with val every epoch; 30 epochs + test + FPS.
timeout_min: 1440
nodes: 1
gpus_per_node: 1
tasks_per_node: 1
cpus_per_task: 10  # data.num_workers (8 for data=nuscenes) + the main process + 1
mem_gb: 64
# At most this many jobs of the array at once (null: all 30).
array_parallelism: 30
name: ${hydra.job.name}
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
# Other sbatch options without a field of their own, e.g. {mail-type: END} (submitit's additional_parameters).
additional_parameters: {}
# Shell lines run before each job, e.g. ["source .venv/bin/activate"].
setup: []
