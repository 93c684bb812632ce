# Lightning DDP over CPU processes (gloo backend): CPU clusters, and the DDP test on a 2-core machine.
# PyTorch's SyncBatchNorm works on GPUs only (DistributedDataParallel refuses it on CPU modules), so
# every rank normalises with its own batch here; trainer=ddp (GPUs) synchronises batch norm.
defaults:
  - ddp
  - _self_

accelerator: cpu
devices: 2
sync_batchnorm: false
