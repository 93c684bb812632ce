# Lightning DDP: all GPUs of the node (`trainer.devices=N`, `trainer.num_nodes=M` for several nodes).
# data.batch_size is per device: the paper's batch 32 is devices x data.batch_size.
defaults:
  - default

accelerator: gpu
devices: -1
strategy: ddp
sync_batchnorm: true
use_distributed_sampler: true
