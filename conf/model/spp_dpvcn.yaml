# Paper variant spp_dpvcn: renderer spp, backbone dpvcn. The modules are composed here (issue 5).
name: spp_dpvcn
renderer_name: spp
backbone_name: dpvcn
