# Paper variant spp_sscn: renderer spp, backbone sscn. The modules are composed here (issue 5).
name: spp_sscn
renderer_name: spp
backbone_name: sscn
