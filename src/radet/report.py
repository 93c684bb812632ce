"""``python -m radet.report MULTIRUN_DIR [...] [--format markdown|latex|csv] [--out FILE] [--split val|test]
[--plot FILE.png] [--paper FILE | --no-paper] [--strict]``: Table I of the paper from a multirun.

Reads every job folder of one or more multirun folders (``logs/<task>/multiruns/<date>_<time>``, one
sub-folder per job, as ``python -m radet.train -m experiment=ablation`` writes them):

- ``metrics.json`` (written by :func:`radet.train.train` at the end of a job) gives the metrics;
- ``.hydra/overrides.yaml`` gives the job's ``model=`` and ``seed=`` (falling back to ``metrics.json``'s
  ``model`` / ``seed``, then to ``.hydra/config.yaml``);
- ``failed.json`` (written by :class:`JobStatusCallback` when the job raised) marks a failed job, with its
  error; a job folder with neither file is *missing* (still running, killed, out of time or memory);
- ``multirun.yaml`` (the sweep's config) lists the jobs the sweep was to run: a job without a folder
  (the sweep stopped before it) is missing too.

It prints Table I's columns for the car class: AP4.0 [%], mAP [%] (mean AP over the 0.5/1/2/4 m
thresholds), ASE (1 - IoU), AOE [deg] of the ``--split`` and FPS (batch 1, ``metrics.json``'s ``fps``),
one row per renderer x backbone in the paper's order (SPP, SKPBEV, SKPP with SSCN, then with DPVCN;
other model names after them), each as mean ± sample standard deviation (ddof = 1) over the seeds,
``n`` the number of successful jobs of the row. One seed has no standard deviation: "–" (LaTeX
``--``). A cell with values from fewer than ``n`` jobs (a metric that was NaN) shows ``[k/n]``.
Ours: the best mean per column in bold (max for AP, mAP, FPS; min for ASE, AOE; compared as printed),
``**x**`` in markdown, ``\\textbf{x}`` in LaTeX, a ``<column>_best`` column (1/0) in CSV. Beside each
column, the paper's value (``<column> (paper)``; CSV: ``<column>_paper``), from ``paper_table1.json``
shipped in this package (``--paper`` reads another file of the same schema, ``--no-paper`` drops
them); unknown values print "n/a", values derived from the paper's text carry a "ᵈ" (CSV:
``<column>_paper_derived`` = 1). Failed and missing jobs are listed below the table with their
reason (LaTeX: ``%`` comment lines; CSV: ``#`` comment lines, e.g. ``pandas.read_csv(f, comment="#")``).

``--plot FILE.png`` draws AP4.0 against FPS per variant (ours: filled markers with error bars of one
standard deviation; the paper's: hollow markers of the same colour), with matplotlib's Agg backend.
Exit status: 0; 1 with ``--strict`` when a job failed or is missing; 2 on a usage error or when no job
is found.

This module also holds :class:`JobStatusCallback`, the Hydra callback the ablation experiments install
(``hydra.callbacks``) so that a failed job leaves a ``failed.json`` behind while the sweep goes on.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import logging
import math
import re
import statistics
import sys
import traceback
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from importlib import resources
from pathlib import Path
from typing import Any

import yaml
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from radet.variants import VARIANTS

log = logging.getLogger(__name__)

__all__ = [
    "COLUMNS",
    "FAILED_FILE",
    "METRICS_FILE",
    "VARIANTS",
    "Job",
    "JobStatusCallback",
    "Row",
    "collect_jobs",
    "load_paper",
    "main",
    "render",
    "summarise",
]

#: The six paper variants in Table I's order.
RENDERERS = {"spp": "SPP", "skpbev": "SKPBEV", "skpp": "SKPP"}
BACKBONES = {"sscn": "SSCN", "dpvcn": "DPVCN"}
METRICS_FILE = "metrics.json"
FAILED_FILE = "failed.json"
PAPER_FILE = "paper_table1.json"
#: How a single seed's (absent) standard deviation is printed, per format.
NO_STD = {"markdown": "–", "latex": "--", "csv": ""}
DERIVED_MARK = "ᵈ"


@dataclass(frozen=True)
class Column:
    """One column of Table I: where its value is in ``metrics.json`` and how it is printed."""

    key: str  #: short name (CSV prefix, key in paper_table1.json)
    header: str
    metric: str | None  #: ``<split>/<metric>`` in metrics.json; None: ``fps.fps``
    scale: float  #: metrics.json value x scale = printed value (AP: fraction -> %)
    digits: int
    higher_is_better: bool
    #: The devkit's TP error for a class without recall above 10 % (1.0; AOE 1 rad in degrees): never "best"
    #: (compared to float32 precision: metrics are logged as float32).
    no_recall: float | None = None


COLUMNS: tuple[Column, ...] = (
    Column("ap4", "AP4.0 car [%]", "car_AP_4.0", 100.0, 2, True),
    Column("map", "mAP car [%]", "car_mAP", 100.0, 2, True),
    Column("ase", "ASE car", "car_ASE", 1.0, 3, False, 1.0),
    Column("aoe", "AOE car [deg]", "car_AOE_deg", 1.0, 2, False, math.degrees(1.0)),
    Column("fps", "FPS [Hz]", None, 1.0, 2, True),
)


# ----------------------------------------------------------------------------------------- Hydra callback
def _root_cause(error: BaseException) -> BaseException:
    """The error behind Hydra's ``InstantiationException`` wrappers (the one worth reporting)."""
    from hydra.errors import InstantiationException

    while isinstance(error, InstantiationException) and error.__cause__ is not None:
        error = error.__cause__
    return error


def _one_line(error: BaseException, limit: int = 400) -> str:
    text = str(error).strip()
    first = text.splitlines()[0] if text else ""
    line = f"{type(error).__name__}: {first}" if first else type(error).__name__
    return line if len(line) <= limit else line[: limit - 1] + "…"


class JobStatusCallback(Callback):
    """Hydra callback: a failed job writes ``failed.json`` into its folder and logs one error line.

    Hydra's ``run_job`` catches an ``Exception`` of the task function, marks the job FAILED and calls
    ``on_job_end``; the basic sweeper runs the remaining jobs of the batch (the whole sweep, its
    ``max_batch_size`` being null) and only then re-raises the first failure, so the command exits with
    status 1 after every job ran. Without this callback the error is only in that last traceback;
    with it, each failed job's folder records why, for :mod:`radet.report`. A job that succeeds
    removes a ``failed.json`` left by an earlier run in the same folder.

    Install it with ``hydra.callbacks.job_status._target_=radet.report.JobStatusCallback`` (the
    ablation experiments do). An error that is not an ``Exception`` (``SystemExit``,
    ``KeyboardInterrupt``) bypasses Hydra's handling and ends the whole sweep.
    """

    def on_job_end(self, config: DictConfig, job_return: Any, **kwargs: Any) -> None:
        from hydra.core.utils import JobStatus

        output = Path(str(OmegaConf.select(config, "hydra.runtime.output_dir", default=".")))
        record = output / FAILED_FILE
        if job_return.status != JobStatus.FAILED:
            record.unlink(missing_ok=True)
            return
        error = getattr(job_return, "_return_value", None)  # .return_value would re-raise it
        if not isinstance(error, BaseException):
            error = RuntimeError(f"job failed without an exception ({error!r})")
        cause = _root_cause(error)
        content = {
            "status": "failed",
            "error": _one_line(cause),
            "error_type": type(cause).__name__,
            "message": str(cause),
            "traceback": "".join(traceback.format_exception(type(error), error, error.__traceback__)),
            "job_num": OmegaConf.select(config, "hydra.job.num", default=None),
            "overrides": list(job_return.overrides or []),
            "model": OmegaConf.select(config, "model.name", default=None, throw_on_resolution_failure=False),
            "seed": OmegaConf.select(config, "seed", default=None, throw_on_resolution_failure=False),
            "time": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        }
        try:
            output.mkdir(parents=True, exist_ok=True)
            record.write_text(json.dumps(content, indent=2, default=str))
        except OSError as write_error:  # the failure is still logged and re-raised by the sweeper
            log.error("could not write %s: %s", record, write_error)
        log.error("job #%s failed: %s (details in %s)", content["job_num"], content["error"], record)


# ----------------------------------------------------------------------------------------------- jobs
@dataclass
class Job:
    """One job of a multirun: where it is, what it ran, and what came of it."""

    path: Path
    label: str  #: "job <n>" or the folder name
    model: str | None = None
    seed: int | None = None
    status: str = "missing"  #: ok | failed | missing
    reason: str = ""
    metrics: dict[str, Any] = field(default_factory=dict)
    overrides: tuple[str, ...] = ()

    def describe(self) -> str:
        what = ", ".join(
            x for x in (self.model or "model ?", f"seed {self.seed}" if self.seed is not None else "") if x
        )
        return f"{self.label} ({what})"


def _override_values(overrides: Iterable[str]) -> dict[str, str]:
    """``key -> value`` of Hydra overrides such as ``model=spp_sscn``, ``+seed=3``, ``++seed=3``."""
    values = {}
    for item in overrides:
        key, sep, value = str(item).partition("=")
        if sep:
            values[key.lstrip("+~")] = value.strip().strip("'\"")
    return values


def _as_int(value: Any) -> int | None:
    try:
        return int(value)
    except (TypeError, ValueError):
        return None


def _read_yaml(path: Path) -> Any:
    """A YAML file as plain data (interpolations stay strings); None if absent or unreadable."""
    try:
        return yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError):
        return None


def read_job(path: Path) -> Job:
    """The :class:`Job` of one job folder."""
    label = f"job {path.name}" if path.name.isdigit() else path.name
    job = Job(path=path, label=label)
    overrides = _read_yaml(path / ".hydra" / "overrides.yaml")
    job.overrides = tuple(str(o) for o in overrides) if isinstance(overrides, list) else ()
    given = _override_values(job.overrides)
    metrics_path, failed_path = path / METRICS_FILE, path / FAILED_FILE
    failure: dict[str, Any] | None = None
    if failed_path.is_file() and not (
        metrics_path.is_file() and metrics_path.stat().st_mtime > failed_path.stat().st_mtime
    ):
        try:
            failure = json.loads(failed_path.read_text())
        except (OSError, json.JSONDecodeError) as error:
            failure = {"error": f"unreadable {FAILED_FILE}: {error}"}
    elif metrics_path.is_file():
        try:
            job.metrics = json.loads(metrics_path.read_text())
            if not isinstance(job.metrics, dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError) as error:
            failure, job.metrics = {"error": f"unreadable {METRICS_FILE}: {error}"}, {}
        if job.metrics.get("status") == "failed":  # a metrics.json that records the failure itself
            failure = job.metrics
    config = _read_yaml(path / ".hydra" / "config.yaml") or {}
    config_model = config.get("model", {}).get("name") if isinstance(config.get("model"), dict) else None
    sources = (given, job.metrics, failure or {})
    job.model = next((str(s["model"]) for s in sources if s.get("model")), None) or config_model
    job.seed = next((_as_int(s["seed"]) for s in sources if _as_int(s.get("seed")) is not None), None)
    if job.seed is None:
        job.seed = _as_int(config.get("seed"))
    if failure is not None:
        job.status, job.reason = "failed", str(failure.get("error") or "failed (no error recorded)")
    elif job.metrics:
        job.status = "ok"
    else:
        job.reason = (
            f"no {METRICS_FILE} (the job is still running, or was killed / ran out of time or memory)"
        )
    return job


def expected_jobs(multirun_dir: Path) -> list[tuple[str, ...]] | None:
    """The override lists of the jobs the sweep was to run, from its ``multirun.yaml`` (None if unknown).

    Rebuilt as Hydra's basic sweeper builds them: ``hydra.sweeper.params`` then the command line's
    task overrides, expanded to their Cartesian product. Uses Hydra's own parser and
    ``BasicSweeper.split_arguments`` (a private module: any failure just skips the check).
    """
    config = _read_yaml(multirun_dir / "multirun.yaml")
    if not isinstance(config, dict):
        return None
    hydra_cfg = config.get("hydra") or {}
    try:
        from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
        from hydra.core.override_parser.overrides_parser import OverridesParser

        if "basic_sweeper" not in str((hydra_cfg.get("sweeper") or {}).get("_target_", "basic_sweeper")):
            return None  # another sweeper (optuna, ...) decides its jobs itself
        params = (hydra_cfg.get("sweeper") or {}).get("params") or {}
        arguments = [f"{k}={v}" for k, v in params.items()]
        arguments += [str(o) for o in (hydra_cfg.get("overrides") or {}).get("task") or []]
        parsed = OverridesParser.create().parse_overrides(arguments)
        batches = BasicSweeper.split_arguments(parsed, None)
        return [tuple(job) for batch in batches for job in batch]
    except Exception as error:  # noqa: BLE001 - only a cross-check; the jobs on disk are still read
        log.debug("cannot rebuild the job list of %s: %s", multirun_dir, error)
        return None


def _folder_order(path: Path) -> tuple[int, int, str]:
    """Job folders by number (``10`` after ``9``), other names after them."""
    return (0, int(path.name), "") if path.name.isdigit() else (1, 0, path.name)


def _job_dirs(multirun_dir: Path) -> list[Path]:
    found = [
        p
        for p in multirun_dir.iterdir()
        if p.is_dir() and any((p / n).exists() for n in (".hydra", METRICS_FILE, FAILED_FILE))
    ]
    return sorted(found, key=_folder_order)


def collect_jobs(multirun_dir: str | Path) -> list[Job]:
    """Every job of a multirun folder (or a single run folder), including expected jobs without a folder."""
    root = Path(multirun_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"not a folder: {root}")
    if (root / METRICS_FILE).is_file() or (root / ".hydra").is_dir():
        return [read_job(root)]  # one run (python -m radet.train without -m)
    jobs = [read_job(p) for p in _job_dirs(root)]
    expected = expected_jobs(root)
    if expected:
        # A job's folder is named after its number (hydra.sweep.subdir), else found by its overrides.
        names, on_disk = {j.path.name for j in jobs}, {tuple(sorted(j.overrides)) for j in jobs}
        for number, overrides in enumerate(expected):
            if str(number) in names or tuple(sorted(overrides)) in on_disk:
                continue
            given = _override_values(overrides)
            jobs.append(
                Job(
                    path=root / str(number),
                    label=f"job {number}",
                    model=given.get("model"),
                    seed=_as_int(given.get("seed")),
                    reason="no job folder (the sweep stopped before this job, or it has not started)",
                    overrides=tuple(overrides),
                )
            )
    return sorted(jobs, key=lambda j: _folder_order(j.path))


# -------------------------------------------------------------------------------------------- summary
@dataclass
class Cell:
    """Mean, sample std (None for one value) and count of one column of one row."""

    mean: float | None = None
    std: float | None = None
    count: int = 0
    best: bool = False
    no_recall: bool = False  #: every value is the devkit's no-recall value (excluded from "best")


@dataclass
class Row:
    """One renderer x backbone variant: its jobs, our cells and the paper's values."""

    model: str
    renderer: str
    backbone: str
    jobs: list[Job]
    cells: dict[str, Cell]
    paper: dict[str, float | None] = field(default_factory=dict)
    paper_derived: dict[str, bool] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.jobs)


def labels(model: str) -> tuple[str, str]:
    """(renderer, backbone) display names of a variant name such as ``skpp_dpvcn``."""
    renderer, _, backbone = model.partition("_")
    if renderer in RENDERERS and backbone in BACKBONES:
        return RENDERERS[renderer], BACKBONES[backbone]
    return model, ""


def value_of(job: Job, column: Column, split: str) -> float | None:
    """The column's value (scaled for printing) in one job's metrics; None if absent or NaN."""
    if column.metric is None:
        raw = (job.metrics.get("fps") or {}).get("fps")
    else:
        raw = (job.metrics.get(split) or {}).get(f"{split}/{column.metric}")
    try:
        value = float(raw) * column.scale
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def load_paper(path: str | Path | None = None) -> dict[str, Any]:
    """The paper's Table I (``paper_table1.json`` of this package unless ``path``)."""
    if path is None:
        return json.loads(resources.files("radet").joinpath(PAPER_FILE).read_text())
    return json.loads(Path(path).read_text())


def _paper_value(entry: Any) -> tuple[float | None, bool]:
    if isinstance(entry, Mapping):
        value = entry.get("value")
        return (None if value is None else float(value)), bool(entry.get("derived", False))
    return (None if entry is None else float(entry)), False


def summarise(jobs: Sequence[Job], split: str = "val", paper: Mapping[str, Any] | None = None) -> list[Row]:
    """Rows of the table (paper order, then other models sorted), best cells marked."""
    by_model: dict[str, list[Job]] = {}
    for job in jobs:
        if job.status == "ok":
            by_model.setdefault(job.model or "unknown", []).append(job)
    paper_rows = (paper or {}).get("rows", {})
    order = [m for m in VARIANTS if m in by_model] + sorted(m for m in by_model if m not in VARIANTS)
    rows = []
    for model in order:
        group = sorted(by_model[model], key=lambda j: (j.seed is None, j.seed or 0, j.label))
        cells = {}
        for column in COLUMNS:
            values = [v for v in (value_of(j, column, split) for j in group) if v is not None]
            sentinel = math.nan if column.no_recall is None else column.no_recall
            cells[column.key] = Cell(
                statistics.fmean(values) if values else None,
                statistics.stdev(values) if len(values) > 1 else None,
                len(values),
                no_recall=bool(values) and all(math.isclose(v, sentinel, rel_tol=1e-6) for v in values),
            )
        row = Row(model, *labels(model), group, cells)
        for column in COLUMNS:
            value, derived = _paper_value(paper_rows.get(model, {}).get(column.key))
            row.paper[column.key], row.paper_derived[column.key] = value, derived
        rows.append(row)
    for column in COLUMNS:  # best as printed, so equal-looking means are both bold
        contenders = [r.cells[column.key] for r in rows]
        contenders = [c for c in contenders if c.mean is not None and not c.no_recall]
        if not contenders:
            continue
        shown = [round(c.mean, column.digits) for c in contenders]
        best = max(shown) if column.higher_is_better else min(shown)
        for cell in contenders:
            cell.best = round(cell.mean, column.digits) == best
    return rows


# ------------------------------------------------------------------------------------------ rendering
def _number(value: float | None, digits: int) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def _ours(cell: Cell, column: Column, n: int, fmt: str) -> str:
    if cell.mean is None:
        return "n/a"
    std = NO_STD[fmt] if cell.std is None else f"{cell.std:.{column.digits}f}"
    pm = " $\\pm$ " if fmt == "latex" else " ± "
    text = f"{cell.mean:.{column.digits}f}{pm}{std}"
    if cell.best:
        text = f"\\textbf{{{text}}}" if fmt == "latex" else f"**{text}**"
    if cell.count < n:
        text += f" [{cell.count}/{n}]"
    return text


def _theirs(row: Row, column: Column, fmt: str) -> str:
    text = _number(row.paper.get(column.key), column.digits)
    if row.paper_derived.get(column.key) and text != "n/a":
        text += "$^d$" if fmt == "latex" else DERIVED_MARK
    return text


def _problems(jobs: Sequence[Job], fine: set[tuple[str | None, int | None]]) -> list[str]:
    lines = []
    for job in jobs:
        if job.status == "ok":
            continue
        rerun = (
            " (an ok job of the same model and seed is in the table)" if (job.model, job.seed) in fine else ""
        )
        lines.append(f"{job.status}: {job.describe()}: {job.reason}{rerun} [{job.path}]")
    return lines


def _duplicates(rows: Sequence[Row]) -> list[str]:
    lines = []
    for row in rows:
        seeds = [j.seed for j in row.jobs]
        twice = sorted({s for s in seeds if s is not None and seeds.count(s) > 1})
        if twice:
            lines.append(f"warning: {row.model} has seed(s) {twice} more than once; each job counts")
    return lines


def _fps_devices(jobs: Sequence[Job]) -> str:
    devices = sorted({str((j.metrics.get("fps") or {}).get("device")) for j in jobs if j.metrics.get("fps")})
    return "; ".join(devices) if devices else "not measured"


def _headers(with_paper: bool) -> list[str]:
    headers = ["Renderer", "Backbone", "n"]
    for column in COLUMNS:
        headers.append(column.header)
        if with_paper:
            headers.append(f"{column.header.split(' ')[0]} (paper)")
    return headers


def render(
    rows: Sequence[Row],
    jobs: Sequence[Job],
    fmt: str = "markdown",
    split: str = "val",
    paper: Mapping[str, Any] | None = None,
    sources: Sequence[Path] = (),
) -> str:
    """The table in ``fmt`` (markdown, latex, csv), with the notes and the list of failed / missing jobs."""
    if fmt not in NO_STD:
        raise ValueError(f"unknown format {fmt!r}; choose markdown, latex or csv")
    with_paper = paper is not None
    ok = [j for j in jobs if j.status == "ok"]
    counts = {s: sum(j.status == s for j in jobs) for s in ("ok", "failed", "missing")}
    notes = [
        f"ours: {', '.join(str(s) for s in sources) or 'jobs'}: {len(jobs)} jobs, {counts['ok']} ok, "
        f"{counts['failed']} failed, {counts['missing']} missing; car metrics of the {split} split, mean ± "
        "sample std (ddof=1) over the n seeds, '–' for one seed; best of ours in bold (max AP, mAP, FPS; "
        "min ASE, AOE); [k/n]: k of the n jobs had a value",
        f"ours: FPS at batch 1 on {_fps_devices(ok)}",
    ]
    if with_paper:
        notes.append(
            f"paper: {paper.get('title', 'paper')} ({paper.get('dataset', '')}, {paper.get('split', '')}); "
            f"n/a: not given; {DERIVED_MARK}: derived from the text"
        )
    if any(value_of(j, COLUMNS[2], split) == 1.0 for j in ok):
        notes.append(
            "ASE 1.000 and AOE 57.30 deg (1 rad) in a job: the devkit's values for a class that reaches no "
            "recall above 10 % (no true positives to measure errors on); never bold"
        )
    problems = _problems(jobs, {(j.model, j.seed) for j in ok}) + _duplicates(rows)
    if fmt == "csv":
        return _render_csv(rows, with_paper, notes, problems)
    table = [
        [
            _latex_escape(r.renderer) if fmt == "latex" else r.renderer,
            _latex_escape(r.backbone) if fmt == "latex" else r.backbone,
            str(r.n),
        ]
        + [
            x
            for c in COLUMNS
            for x in ([_ours(r.cells[c.key], c, r.n, fmt)] + ([_theirs(r, c, fmt)] if with_paper else []))
        ]
        for r in rows
    ]
    headers = _headers(with_paper)
    if fmt == "latex":
        return _render_latex(headers, table, notes, problems)
    out = [
        "| " + " | ".join(headers) + " |",
        "|" + "|".join(["---", "---", "--:"] + ["--:"] * (len(headers) - 3)) + "|",
    ]
    out += ["| " + " | ".join(line) + " |" for line in table]
    out += [""] + [f"- {n}" for n in notes]
    if problems:
        out += ["", "Jobs not in the table:", ""] + [f"- {p}" for p in problems]
    return "\n".join(out) + "\n"


def _latex_escape(text: str) -> str:
    return re.sub(r"([%&#_$])", r"\\\1", text)


def _render_latex(headers: list[str], table: list[list[str]], notes: list[str], problems: list[str]) -> str:
    out = [f"% {n}" for n in notes]
    out.append("\\begin{tabular}{@{}llr" + "c" * (len(headers) - 3) + "@{}}")
    out += ["\\toprule", " & ".join(_latex_escape(h) for h in headers) + " \\\\", "\\midrule"]
    out += [" & ".join(line) + " \\\\" for line in table]
    out += ["\\bottomrule", "\\end{tabular}"]
    out += [f"% {p}".replace("\n", " ") for p in problems]
    return "\n".join(out) + "\n"


def _render_csv(rows: Sequence[Row], with_paper: bool, notes: list[str], problems: list[str]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    header = ["renderer", "backbone", "model", "n"]
    for c in COLUMNS:
        header += [f"{c.key}_mean", f"{c.key}_std", f"{c.key}_n", f"{c.key}_best"]
        header += [f"{c.key}_paper", f"{c.key}_paper_derived"] if with_paper else []
    writer.writerow(header)
    for r in rows:
        line: list[Any] = [r.renderer, r.backbone, r.model, r.n]
        for c in COLUMNS:
            cell = r.cells[c.key]
            line += ["" if cell.mean is None else repr(cell.mean), "" if cell.std is None else repr(cell.std)]
            line += [cell.count, int(cell.best)]
            if with_paper:
                value = r.paper.get(c.key)
                line += ["" if value is None else repr(value), int(r.paper_derived.get(c.key, False))]
        writer.writerow(line)
    for text in notes + problems:
        buffer.write(f"# {text}\n".replace("\r", " "))
    return buffer.getvalue()


def plot(rows: Sequence[Row], path: str | Path, split: str = "val") -> Path:
    """AP4.0 vs FPS per variant: ours filled with 1-std error bars, the paper's hollow; PNG via Agg."""
    import matplotlib

    matplotlib.use("Agg")  # no display on compute nodes
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(7.0, 4.5))
    colours = plt.get_cmap("tab10")
    xs = []
    for i, row in enumerate(rows):
        colour = colours(i % 10)
        name = f"{row.renderer}-{row.backbone}" if row.backbone else row.renderer
        ap, fps = row.cells["ap4"], row.cells["fps"]
        if ap.mean is not None and fps.mean is not None:
            axes.errorbar(
                fps.mean,
                ap.mean,
                xerr=fps.std or 0.0,
                yerr=ap.std or 0.0,
                fmt="o",
                color=colour,
                capsize=3,
                label=f"{name} (ours, n={row.n})",
            )
            xs.append(fps.mean)
        paper_ap, paper_fps = row.paper.get("ap4"), row.paper.get("fps")
        if paper_ap is not None and paper_fps is not None:
            axes.plot(
                paper_fps,
                paper_ap,
                "o",
                markerfacecolor="none",
                markeredgecolor=colour,
                markersize=9,
                label=f"{name} (paper)",
            )
            xs.append(paper_fps)
    if xs and min(xs) > 0 and max(xs) / min(xs) > 8:
        axes.set_xscale("log")  # CPU smoke FPS and the paper's GPU FPS differ by orders of magnitude
    axes.set_xlabel("FPS [Hz] (batch 1)")
    axes.set_ylabel(f"AP4.0 car [%] ({split})")
    axes.set_title("Table I: AP4.0 vs FPS (filled: ours, mean ± std; hollow: paper)", fontsize=10)
    axes.grid(True, alpha=0.3)
    if xs:
        axes.legend(fontsize=7, loc="best")
    figure.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


# ------------------------------------------------------------------------------------------------ CLI
def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m radet.report",
        description="Table I (car: AP4.0, mAP, ASE, AOE, FPS; mean ± std over seeds) from multirun folders.",
    )
    parser.add_argument(
        "dirs", nargs="+", type=Path, metavar="MULTIRUN_DIR", help="logs/<task>/multiruns/<stamp>"
    )
    parser.add_argument("--format", choices=("markdown", "latex", "csv"), default="markdown")
    parser.add_argument("--out", type=Path, help="write the table here instead of stdout")
    parser.add_argument("--split", choices=("val", "test"), default="val", help="metrics of this split")
    parser.add_argument("--plot", type=Path, metavar="FILE.png", help="AP4.0 vs FPS plot")
    paper = parser.add_mutually_exclusive_group()
    paper.add_argument("--paper", type=Path, help=f"the paper's table (default: radet/{PAPER_FILE})")
    paper.add_argument("--no-paper", action="store_true", help="leave out the paper's columns")
    parser.add_argument("--strict", action="store_true", help="exit 1 when a job failed or is missing")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; returns the exit status."""
    args = parse_args(argv)
    try:
        jobs = [job for d in args.dirs for job in collect_jobs(d)]
        paper = None if args.no_paper else load_paper(args.paper)
    except (OSError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if not jobs:
        print(f"error: no job folders in {', '.join(map(str, args.dirs))}", file=sys.stderr)
        return 2
    rows = summarise(jobs, args.split, paper)
    text = render(rows, jobs, args.format, args.split, paper, args.dirs)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    if args.plot is not None:
        print(f"wrote {plot(rows, args.plot, args.split)}", file=sys.stderr)
    bad = sum(j.status != "ok" for j in jobs)
    if bad:
        print(f"{bad} of {len(jobs)} jobs failed or are missing (listed below the table)", file=sys.stderr)
    return 1 if args.strict and bad else 0


if __name__ == "__main__":
    sys.exit(main())
