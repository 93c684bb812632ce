# Lightning Trainer arguments (paper: 30 epochs).
_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
max_epochs: 30
accelerator: auto
devices: 1
deterministic: false
