# Paper variant skpp_sscn: renderer skpp, backbone sscn. The modules are composed here (issue 5).
name: skpp_sscn
renderer_name: skpp
backbone_name: sscn
