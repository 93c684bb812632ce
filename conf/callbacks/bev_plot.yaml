# Bird's-eye-view plots of a few fixed val samples after each validation epoch (PNGs under
# <run dir>/plots/, and to TensorBoard / W&B). With the default callbacks: `callbacks=[default,bev_plot]`.
bev_plot:
  _target_: radet.lit.callbacks.BEVPlotCallback
  num_samples: 4
  every_n_epochs: 1
  score_threshold: 0.3
