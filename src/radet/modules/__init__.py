"""Plain ``torch.nn`` building blocks: sparse grid ops, KPConv, renderers, backbones, heads, box ops.

Never imports Lightning, Hydra or ``radet.data``.
"""
