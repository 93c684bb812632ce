# Paper variant skpp_dpvcn: renderer skpp, backbone dpvcn. The modules are composed here (issue 5).
name: skpp_dpvcn
renderer_name: skpp
backbone_name: dpvcn
