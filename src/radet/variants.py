"""The paper's six model variants (Table I order), each a ``conf/model/<name>.yaml``."""

#: renderer_backbone names, baseline first.
VARIANTS: tuple[str, ...] = (
    "spp_sscn",
    "skpbev_sscn",
    "skpp_sscn",
    "spp_dpvcn",
    "skpbev_dpvcn",
    "skpp_dpvcn",
)
