# Where things live. RADET_DATA_DIR / RADET_OUTPUT_DIR override the defaults (repo-relative).
root_dir: ${hydra:runtime.cwd}
data_dir: ${oc.env:RADET_DATA_DIR,${paths.root_dir}/data}
log_dir: ${oc.env:RADET_OUTPUT_DIR,${paths.root_dir}/logs}
output_dir: ${hydra:runtime.output_dir}
