# Paper variant skpbev_dpvcn: renderer skpbev, backbone dpvcn. The modules are composed here (issue 5).
name: skpbev_dpvcn
renderer_name: skpbev
backbone_name: dpvcn
