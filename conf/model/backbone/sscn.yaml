# SSCN: submanifold sparse conv encoder (paper channels) + FPN neck to the head strides.
_target_: radet.modules.backbones.SparseEncoderFPN
in_channels: ${model.renderer.out_channels}
geometry: ${grid}
channels: [72, 96, 128, 146, 160]
block: ssc
fpn_channels: 128
out_strides: [2, 4]
block_options: {}
