# Entry config of `python -m radet.predict ckpt_path=... input=...`: a trained model on a user's frames.
# The model (and how frames are built for it) comes from the checkpoint alone; outputs go to the run folder
# logs/predict/runs/<date>_<time>/: predictions/<frame>.json, plots/<frame>.png (plot=true), summary.json.
defaults:
  - paths: default
  - hydra: default
  - _self_

task_name: predict
# A checkpoint of radet.train, e.g. logs/train/runs/<date>_<time>/checkpoints/last.ckpt (required).
ckpt_path: ???
# What to run on (required): a dataset root (holds <version>/sample.json), a frame file (.npy, .bin, .pcd)
# or a folder of them (one frame per file), or a ROS 2 recording (.mcap, or a rosbag2 folder).
input: ???
# nuScenes-format input: the table folder (null: the one v1.0-* folder of input), and exactly one of
# split (an official split name), scenes (scene names) or samples (sample tokens).
version: null
split: null
scenes: null
samples: null
# Raw frames: the files' column layout (.npy, .bin), e.g. [x, y, z, rcs, v_r]; null: the checkpoint's point
# features. Columns the model does not read are dropped; one it reads that is missing is an error.
columns: null
# A ROS 2 recording (input=drive.mcap, or a rosbag2 folder of MCAP storage): the radars' PointCloud2 topics
# (null: every PointCloud2 topic; their points are concatenated in this order), their field layout (a preset:
# nuscenes; or a mapping of radet's record fields to the message's, e.g. {x: x, y: y, z: z, v_r: vrad, rcs: rcs}),
# the ego pose odom_frame -> base_frame from /tf (REP 105) or an nav_msgs/Odometry topic, the extrinsics
# from /tf_static. Frames at frame_times (a file of times in s, one a line, or a topic whose header stamps
# are the times), at rate_hz, or at every sweep of reference_radar (null: the first radar topic); a sweep
# stamped up to max_wait s after a frame's time is waited for (half the radars' sweep period takes each
# radar's sweep nearest the frame, as the training data does; 0: causal).
radar_topics: null
fields: nuscenes
odom_frame: odom
base_frame: base_link
odometry_topic: null
frame_times: null
rate_hz: null
reference_radar: null
max_wait: 0.05
device: cpu
# Frames per forward pass.
batch_size: 1
# Keep boxes with score >= this (null: the checkpoint's model.head.score_threshold).
score_threshold: null
# model.* overrides of the checkpoint's model config, quoted: 'model_overrides=["model.head.nms_iou=0.1"]'.
model_overrides: []
# Outputs beside the JSON predictions: json (only those), mcap (also detections.mcap: the boxes with
# velocity arrows and class/score, and the input points, as Foxglove SceneUpdate / PointCloud messages on the
# input's timeline), rerun (also detections.rrd: points coloured by v_r, boxes, the ego path), or a list:
# output=[mcap,rerun]. docs/predict.md says how to open each.
output: json
# A bird's-eye-view PNG per frame (points by v_r, predictions dashed, ground truth solid where known).
plot: false
plot_score_threshold: 0.3
# A file that cannot be used (unreadable, wrong column count, empty, non-finite): error | skip (counted).
on_bad_file: error
progress: true
