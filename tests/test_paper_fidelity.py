"""The six paper variants' composed configs hold the paper's values, and docs/paper.md says so.

The oracle is the paper (§IV-C), transcribed below with its words; the fidelity table in
``docs/paper.md`` must list each of these values as "paper" with the same default, and every
"paper" row of its hyper-parameter table must hold in the composed configs of the variants it
applies to.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml
from hydra.utils import instantiate
from omegaconf import DictConfig, ListConfig, OmegaConf

from radet.cli import compose
from radet.variants import variant_names

VARIANTS = variant_names(1)

DOC = Path(__file__).resolve().parents[1] / "docs" / "paper.md"

#: §IV-C of the paper, value by value.
PAPER: dict[str, object] = {
    "data.nsweeps": 7,  # "aggregated over seven consecutive measurements"
    "data.point_features": ["x", "y", "v_r", "rcs"],  # "x, y, ... v_r and the RCS"
    "grid.x_min": -60.0,  # "from -60 to 60 meters in both the x- and y-direction"
    "grid.x_max": 60.0,
    "grid.y_min": -60.0,
    "grid.y_max": 60.0,
    "grid.cell_size": 0.5,  # "initial cell size of s0 = 0.5 m"
    "model.renderer.out_channels": 32,  # "all layers prior to the detection backbone utilize 32 channels"
    "SKPBEV.num_kernel_points": 15,  # "we use 15 kernel points"
    "SKPBEV.radius": 1.5,  # "with a convolution radius of 1.5 m"
    "model.backbone.block.kpconv_radius": 3.75,  # "KPConv in the DPVCN ... radius of 3.75 m"
    "model.backbone.channels": [72, 96, 128, 146, 160],  # "F_out,encoder = {72, 96, 128, 146, 160}"
    "data.rcs_noise_std": 0.7,  # "standard deviation of 0.7"
    "trainer.max_epochs": 30,  # "trained for 30 epochs"
    "data.batch_size": 32,  # "using a batch size of 32"
}


def paper_rows() -> list[tuple[str, object, str]]:
    """(config key, default, scope) of the rows of docs/paper.md's hyper-parameter table marked paper."""
    text = DOC.read_text()
    table = text[text.index("## Hyper-parameters") : text.index("## Structure")]
    rows = []
    for line in table.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 5 or cells[4] != "paper":
            continue
        key = re.fullmatch(r"`([A-Za-z_][\w.]*)`", cells[1])
        if key:  # rows whose key is not a plain config path (the sweep, the metrics) are checked below
            rows.append((key.group(1), yaml.safe_load(cells[2]), cells[3]))
    return rows


def compose_variant(variant: str, data: str) -> DictConfig:
    return compose("train", [f"model={variant}", f"data={data}", "paths.data_dir=/nonexistent"])


def nodes_of(node: object, target_suffix: str) -> list[DictConfig]:
    """Every sub-config whose ``_target_`` ends with ``target_suffix``."""
    found = []
    if isinstance(node, DictConfig):
        if str(node.get("_target_", "")).endswith(target_suffix):
            found.append(node)
        for value in node.values():
            found += nodes_of(value, target_suffix)
    return found


def values_of(cfg: DictConfig, key: str) -> list[object]:
    """The values of ``key`` in a composed config (``SKPBEV.x``: of every SKPBEV renderer)."""
    if key.startswith("SKPBEV."):
        return [OmegaConf.to_object(n)[key.split(".", 1)[1]] for n in nodes_of(cfg.model.renderer, ".SKPBEV")]
    value = OmegaConf.select(cfg, key)
    return [OmegaConf.to_object(value) if isinstance(value, DictConfig | list) else value]


def in_scope(variant: str, scope: str) -> bool:
    renderer, backbone = variant.split("_")
    if scope.startswith("all"):
        return True
    if scope == "DPVCN":
        return backbone == "dpvcn"
    if scope == "SKPBEV, SKPP":
        return renderer in ("skpbev", "skpp")
    raise AssertionError(f"docs/paper.md: unknown scope {scope!r}")


def test_the_fidelity_table_states_the_papers_values() -> None:
    rows = {key: default for key, default, _ in paper_rows()}
    assert set(PAPER) <= set(rows), f"docs/paper.md lacks paper rows for {sorted(set(PAPER) - set(rows))}"
    for key, value in PAPER.items():
        assert rows[key] == value, f"docs/paper.md: {key} = {rows[key]!r}, the paper says {value!r}"


@pytest.mark.parametrize("variant", VARIANTS)
def test_composed_variant_holds_the_papers_values(variant: str) -> None:
    configs = {data: compose_variant(variant, data) for data in ("synthetic", "nuscenes")}
    checked = 0
    for key, default, scope in paper_rows():
        if not in_scope(variant, scope):
            continue
        data = "nuscenes" if "data=nuscenes" in scope else "synthetic"
        values = values_of(configs[data], key)
        assert values, f"{variant}: no {key} in the composed config"
        for value in values:
            assert value == default, f"{variant} (data={data}): {key} = {value!r}, the paper's is {default!r}"
        checked += 1
    assert checked >= 12
    # Every renderer before the backbone has the paper's 32 channels, SKPP's parts included.
    for node in nodes_of(configs["synthetic"].model.renderer, ""):
        if "out_channels" in node:
            assert node.out_channels == 32
    # ... and the backbone reads them: the detector builds it for its renderer's width.
    model = instantiate(configs["synthetic"].model)
    first = next(m for m in model.backbone.modules() if hasattr(m, "in_channels"))
    assert model.renderer.out_channels == 32 and first.in_channels == 32
    # The paper's inputs reach the renderers (no dt, no constant feature).
    assert all(not n.constant_feature for n in nodes_of(configs["synthetic"].model.renderer, ".SKPBEV"))
    # Its KPConvs use their whole radius.
    for node in nodes_of(configs["synthetic"].model.renderer, ".SKPBEV"):
        assert node.max_neighbors is None
    if variant.endswith("_dpvcn"):
        assert configs["synthetic"].model.backbone.block.max_neighbors is None


def test_the_ablation_sweep_is_the_papers_trials() -> None:
    """Table I: six variants x 5 trials, trained with the paper's schedule."""
    for data in ("nuscenes", "synthetic"):  # the paper's schedule on any data
        sweep = compose("train", ["experiment=ablation", f"data={data}"], return_hydra_config=True)
        params = sweep.hydra.sweeper.params
        assert params.model.split(",") == list(VARIANTS)
        assert str(params.seed).split(",") == ["0", "1", "2", "3", "4"]  # "we conduct 5 trials"
        assert sweep.trainer.max_epochs == 30 and sweep.data.batch_size == 32


#: The layers of KPPillars as an unofficial mmdet3d re-implementation (not the authors') has them (issue 22):
#: three KPConv blocks of 64 channels, radii 1, 1.5 and 2 m, 15 kernel points, BatchNorm + LeakyReLU(0.1).
KPPILLARS_REIMPLEMENTATION: dict[str, object] = {
    "model.renderer.channels": [64, 64, 64],
    "model.renderer.radii": [1.0, 1.5, 2.0],
    "model.renderer.num_kernel_points": 15,
    "model.renderer.negative_slope": 0.1,
}


def kppillars_rows() -> list[list[str]]:
    """The rows (question, key, default, status) of docs/paper.md's KPPillars table."""
    text = DOC.read_text()
    section = text[text.index("### KPPillars") :]
    section = section[: section.index("\n## ")] if "\n## " in section else section
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and len(cells) == 4 and cells[0] not in ("question", "---"):
            rows.append(cells)
    return rows


def test_kppillars_rows_say_whose_each_choice_is_and_hold_in_the_config() -> None:
    """Every KPPillars row is the seed paper's idea or "ours, because ..."; every config-key row's default is
    the composed model=kppillars's value; the layer values are the re-implementation's."""
    rows = kppillars_rows()
    assert len(rows) >= 10
    assert all(r[3].startswith(("seed paper", "ours, because ")) for r in rows), [r[3] for r in rows]
    assert sum(r[3].startswith("seed paper") for r in rows) == 1  # the idea alone
    cfg = compose("train", ["model=kppillars", "paths.data_dir=/nonexistent"])
    assert cfg.model.name == "kppillars_dense"
    keyed = {}
    for _, key, default, _ in rows:
        match = re.fullmatch(r"`(model\.renderer\.\w+)`", key)
        if match:
            keyed[match.group(1)] = yaml.safe_load(default)
    assert set(KPPILLARS_REIMPLEMENTATION) <= set(keyed)
    for key, default in keyed.items():
        value = OmegaConf.select(cfg, key)
        value = OmegaConf.to_object(value) if isinstance(value, DictConfig | ListConfig) else value
        assert value == default, f"docs/paper.md: {key} = {default!r}, model=kppillars composes {value!r}"
    for key, value in KPPILLARS_REIMPLEMENTATION.items():
        assert keyed[key] == value, key
    # sigma: SKPBEV's rule (null = 0.48 r per layer), as the row says
    model = instantiate(cfg.model)
    sigmas = [conv.sigma for conv in model.renderer.point_stage.convs]
    assert sigmas == pytest.approx([1.2 / 2.5 * r for r in (1.0, 1.5, 2.0)])
    assert all(conv.max_neighbors is None for conv in model.renderer.point_stage.convs)


def test_the_velocity_weight_is_ours_and_centerpoints_is_one_override_away() -> None:
    """docs/paper.md's row for ``model.head.code_weights`` says whose the default is and why; the default
    composes for every variant and the Table II models, and the override gives CenterPoint's weights back."""
    text = DOC.read_text()
    row = next(line for line in text.splitlines() if line.startswith("| regression loss weight per value"))
    assert "`model.head.code_weights`" in row and "| ours, because" in row
    override = re.search(r"`'(model\.head\.code_weights=\[[^\]]+\])'`", row).group(1)
    for variant in (*VARIANTS, "pointpillars", "kppillarsbev"):
        cfg = compose("train", [f"model={variant}", "paths.data_dir=/nonexistent"])
        assert list(cfg.model.head.code_weights) == [1.0] * 10, variant
    paper = compose("train", ["model=skpp_dpvcn", override, "paths.data_dir=/nonexistent"])
    assert list(paper.model.head.code_weights) == [1.0] * 8 + [0.2, 0.2]
    # The sweeps recorded before the change keep their weights, so their tables compare like with like.
    for experiment in ("truckscenes_embedded", "velocity"):
        cfg = compose("train", [f"experiment={experiment}", "paths.data_dir=/nonexistent"])
        assert list(cfg.model.head.code_weights) == [1.0] * 8 + [0.2, 0.2], experiment
