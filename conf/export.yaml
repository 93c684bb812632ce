# Entry config of `python -m radet.export ckpt_path=...`: a trained model as an artifact that runs without
# radet (torch and radet's op library). Writes <variant>.pt2, <variant>.radet_ops.so and export.json into
# logs/export/runs/<date>_<time>/ (or the artifact to out=<path>).
defaults:
  - paths: default
  - hydra: default
  - _self_

task_name: export
# A checkpoint of radet.train, e.g. logs/train/runs/<date>_<time>/checkpoints/last.ckpt (required).
ckpt_path: ???
# pt2: a torch.export ExportedProgram (torch.export.load); aoti: an AOTInductor package (compiled, minutes), which
# examples/cpp runs with no Python. ONNX does not work yet (docs/export.md).
format: pt2
# The artifact's path (null: <run folder>/<variant>.pt2).
out: null
# The largest number of points per frame the artifact takes (the dynamic dimension's bound).
max_points: 100000
device: cpu
# radet's native ops as nodes of the graph (true: the artifact needs the op library beside it, and runs at
# eager speed), the torch forms only (false: torch alone runs it, slower), or null: the native ops when built.
native_ops: null
# Load the artifact back and compare it with the eager model on probe frames (0, 1 and 300 points).
check: true
# model.* overrides of the checkpoint's model config, quoted: 'model_overrides=["model.head.score_threshold=0.2"]'.
model_overrides: []
