# Paper variant skpbev_sscn: renderer skpbev, backbone sscn. The modules are composed here (issue 5).
name: skpbev_sscn
renderer_name: skpbev
backbone_name: sscn
