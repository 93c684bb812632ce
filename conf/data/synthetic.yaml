# The embedded synthetic dataset in the nuScenes v1.0-mini format (the default: no download needed).
# It is generated under ${paths.data_dir}/synthetic on first use (see radet.data.synthetic).
name: synthetic
root: ${paths.data_dir}/synthetic
version: v1.0-mini
train_split: mini_train
val_split: mini_val
generate:
  seed: 0
  scenes: 10
  duration: 20.0
