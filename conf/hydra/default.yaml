# Run folders: logs/<task>/runs/<date>_<time> and logs/<task>/multiruns/<date>_<time>/<job>.
run:
  dir: ${paths.log_dir}/${task_name}/runs/${now:%Y-%m-%d}_${now:%H-%M-%S}
sweep:
  # Not ${paths.log_dir}: the sweeper resolves this before the first job, when ${hydra:runtime.cwd}
  # (paths.root_dir) is not set yet ("HydraConfig was not set"). Relative paths: the launch folder.
  dir: ${oc.env:RADET_OUTPUT_DIR,logs}/${task_name}/multiruns/${now:%Y-%m-%d}_${now:%H-%M-%S}
  subdir: ${hydra.job.num}
job:
  chdir: false
