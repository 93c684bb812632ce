# Weights & Biases, offline by default (no network, no account): `wandb sync` uploads later;
# `logger.wandb.offline=false` to log online.
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  save_dir: ${paths.output_dir}
  project: radet
  name: ${model.name}_seed${seed}
  offline: true
  log_model: false
