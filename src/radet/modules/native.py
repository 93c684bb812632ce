"""radet's native CPU ops (``csrc/``), built with ``torch.utils.cpp_extension`` on first use.

The ops (``torch.ops.radet.*``, CPU):
- ``pairs_conv_forward`` / ``pairs_conv_backward``: the gather-GEMM-scatter of
  :class:`~radet.modules.sparse_conv._PairsConv` over all offsets of a rule book in one call (float32 /
  float64);
- ``offset_rulebook``: the rule books of :func:`~radet.modules.rulebook.offset_rulebook` and
  :func:`~radet.modules.rulebook.submanifold_rulebook` (the same pairs in the same order);
- ``nms_rotated``: the greedy per-class rotated NMS of :func:`~radet.modules.nms.batched_nms_rotated` in one
  call (the same boxes kept in the same order; csrc/nms_rotated.cpp).

The torch forms stay the reference and the fallback; the two give the same numbers
(tests/modules/test_native.py and, for NMS, tests/modules/test_nms.py: against each other and against
brute-force loops, ``F.conv2d`` and shapely).

Which form runs:
- ``RADET_NATIVE=0`` in the environment, or :func:`use_native` ``(False)``: the torch form everywhere.
- otherwise the native form on CPU when it builds; a build that cannot start or fails is reported once as
  a warning that names the missing tool and its fix (:func:`build_problem`: ``ninja``, which radet depends
  on, and a C++ compiler, ``$CXX`` else ``c++``), and the torch form runs.

``make install`` builds it (``python -m radet.modules.native``, which ends with one line saying which form
runs and why), so that the first training or test run does not pay the ~30 s compile; the build lands in
:func:`build_folder` (one per torch version and source).
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import os
import shutil
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import torch
from torch import nn
from torch.utils.hooks import RemovableHandle

from radet.errors import ConfigError

log = logging.getLogger(__name__)

SOURCES = (
    Path(__file__).parent / "csrc" / "sparse_ops.cpp",
    Path(__file__).parent / "csrc" / "nms_rotated.cpp",
)
_NAME = "radet_native"
#: The ops the sources register (``torch.ops.radet.<name>``).
OPS = ("pairs_conv_forward", "pairs_conv_backward", "offset_rulebook", "nms_rotated")

_state: dict[str, object] = {"loaded": None, "enabled": None}


def _env_enabled() -> bool:
    value = os.environ.get("RADET_NATIVE", "1").strip().lower()
    if value not in ("0", "1", "false", "true", "off", "on", "no", "yes"):
        # a user error (one line from the entry points), not a traceback
        expected = "expected 1 (native ops when they build) or 0 (torch only)"
        raise ConfigError(f"RADET_NATIVE={value!r}: {expected}")
    return value in ("1", "true", "on", "yes")


class NativeBuildError(RuntimeError):
    """The native ops cannot be built here; the message names what is missing and the fix."""


def _find_ninja() -> str | None:
    """The ``ninja`` program torch's build will run, putting the ``ninja`` package's own binary on ``PATH``
    when it is not there (a virtualenv used without being activated)."""
    found = shutil.which("ninja")
    if found is None:
        try:
            import ninja  # the PyPI package radet depends on: its binary lies in the package's folder
        except ImportError:
            return None
        folder = getattr(ninja, "BIN_DIR", None)
        if folder and os.path.isfile(os.path.join(folder, "ninja")):
            os.environ["PATH"] = folder + os.pathsep + os.environ.get("PATH", "")
            found = shutil.which("ninja")
    return found


def build_problem() -> str | None:
    """Why the build cannot start here, with the fix, or None: the tools ``torch.utils.cpp_extension``
    runs, looked up as it looks them up (``ninja`` on ``PATH``, the compiler ``$CXX``, else ``c++``)."""
    if _find_ninja() is None:
        return (
            "ninja is not installed (torch.utils.cpp_extension builds with it): pip install ninja, or your "
            "system's ninja-build package"
        )
    compiler = os.environ.get("CXX") or "c++"
    if shutil.which(compiler) is None:
        named = f"CXX={compiler!r} is not a program" if os.environ.get("CXX") else "no C++ compiler (c++)"
        return f"{named}: install g++ or clang++ (e.g. apt install g++), or set CXX to one"
    return None


def build(verbose: bool = False) -> None:
    """Compiles and loads the ops (no-op when loaded); raises :class:`NativeBuildError` naming a missing
    tool, else the build's own error."""
    if _state["loaded"]:
        return
    problem = build_problem()
    if problem is not None:
        raise NativeBuildError(problem)
    from torch.utils.cpp_extension import load

    folder = build_folder()
    folder.mkdir(parents=True, exist_ok=True)
    if not (folder / f"{_NAME}.so").is_file():
        log.info("compiling radet's native ops into %s (once per torch version and source, ~30 s)", folder)
    load(
        name=_NAME,
        sources=[str(path) for path in SOURCES],
        extra_cflags=["-O3"],
        build_directory=str(folder),
        is_python_module=False,
        verbose=verbose,
    )
    _register_fakes()
    _state["loaded"] = True


def _register_fakes() -> None:
    """Fake kernels of the ops (once per process): the output shapes from the input shapes, the
    data-dependent sizes (pairs found, boxes kept) as unbacked symbols, so that ``torch.export`` keeps each
    op as one node of the graph instead of refusing it (``radet.export``). Running a saved artifact needs
    only the library (``torch.ops.load_library``), not these."""
    if _state.get("fakes"):
        return

    @torch.library.register_fake("radet::offset_rulebook")
    def _offset_rulebook(in_coords, out_coords, height, width, offsets, max_per_output):
        pairs = torch.library.get_ctx().new_dynamic_size()
        index = in_coords.new_empty((pairs,), dtype=torch.int64)
        counts = in_coords.new_empty((offsets.shape[0],), dtype=torch.int64)
        candidates = in_coords.new_empty(
            (out_coords.shape[0] if max_per_output >= 1 else 0,), dtype=torch.int64
        )
        return index, torch.empty_like(index), counts, candidates

    @torch.library.register_fake("radet::pairs_conv_forward")
    def _pairs_conv_forward(features, weight, in_index, out_index, counts, num_outputs, centre, bias):
        return features.new_empty((num_outputs, weight.shape[2]))

    @torch.library.register_fake("radet::pairs_conv_backward")
    def _pairs_conv_backward(grad_out, features, weight, in_index, out_index, counts, centre, need_f, need_w):
        grad_features = torch.empty_like(features) if need_f else features.new_empty((0,))
        grad_weight = torch.empty_like(weight) if need_w else features.new_empty((0,))
        return grad_features, grad_weight

    @torch.library.register_fake("radet::nms_rotated")
    def _nms_rotated(boxes, scores, labels, iou_threshold):
        return boxes.new_empty((torch.library.get_ctx().new_dynamic_size(),), dtype=torch.int64)

    _state["fakes"] = True


def library_path() -> Path:
    """The built op library (``torch.ops.load_library(path)`` loads the ops without radet); builds it
    first if needed (:class:`NativeBuildError` when it cannot)."""
    build()
    return build_folder() / f"{_NAME}.so"


def cache_root() -> Path:
    """``$RADET_NATIVE_DIR``, default ``$XDG_CACHE_HOME/radet/native`` (``~/.cache/radet/native``): where
    radet's builds go (the C++ program's, radet.cpp_program, beside it in ``../cpp``)."""
    root = os.environ.get("RADET_NATIVE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "radet", "native"
    )
    return Path(root)


def build_folder() -> Path:
    """Where the build goes: :func:`cache_root` / ``torch<version>-<hash of the sources>``: checkouts with the
    same sources share one build, a changed source gets its own (torch's default folder is one per extension
    name, which two checkouts would rebuild in turn)."""
    digest = hashlib.sha256(b"".join(path.read_bytes() for path in SOURCES)).hexdigest()[:16]
    return cache_root() / f"torch{torch.__version__}-{digest}"


def available() -> bool:
    """Whether the native ops are loaded (building them on the first call; a failure is warned once)."""
    if _state["loaded"] is None:
        try:
            build()
        except Exception as error:  # noqa: BLE001 -- any build failure means: the torch form
            _state["loaded"] = False
            warnings.warn(
                f"radet native ops unavailable ({failure_reason(error)}); the torch form runs: the same "
                "results, slower on CPU (RADET_NATIVE=0 selects it without trying the build)",
                RuntimeWarning,
                stacklevel=2,
            )
    return bool(_state["loaded"])


def failure_reason(error: BaseException) -> str:
    """One line for a failed build: a missing tool and its fix, or the build error's first line and where
    to see the compiler's output."""
    if isinstance(error, NativeBuildError):
        return str(error)
    first = f"{type(error).__name__}: {error}".splitlines()[0]
    return f"{first}; python -m radet.modules.native --verbose shows the compiler's output"


def enabled() -> bool:
    """Whether the native form is selected (:func:`use_native`, else ``RADET_NATIVE``) and available."""
    selected = _state["enabled"]
    if selected is None:
        selected = _env_enabled()
    return bool(selected) and available()


@contextmanager
def use_native(enabled: bool | None) -> Iterator[None]:
    """Selects the native form (True), the torch form (False) or the environment's choice (None) inside
    the block."""
    before = _state["enabled"]
    _state["enabled"] = enabled
    try:
        yield
    finally:
        _state["enabled"] = before


def pin_form(module: nn.Module, enabled: bool) -> list[RemovableHandle]:
    """Makes ``module`` and each of its direct children run in the native (True) or torch (False) form
    whenever they are called, whatever the global choice (forward pre- and post-hooks; the previous
    choice is restored after each call). For comparing both forms in one process (``radet.bench model
    --baseline-form torch``); forward passes only: a backward pass runs under the global choice.
    Returns the hooks' handles (``.remove()`` them to undo)."""
    saved: list[object] = []

    def enter(*_: object) -> None:
        saved.append(_state["enabled"])
        _state["enabled"] = enabled

    def leave(*_: object) -> None:
        _state["enabled"] = saved.pop()

    handles = []
    for part in (module, *module.children()):
        handles += [
            part.register_forward_pre_hook(enter),
            part.register_forward_hook(leave, always_call=True),
        ]
    return handles


def rulebook_native(*coords: torch.Tensor) -> bool:
    """Whether a native op takes these tensors (the rule books' coordinates, the pairs convolution's
    operands): CPU and the native form selected. While tracing (``torch.export``) too: the exported graph
    then holds the ops as nodes (their fake kernels give the sizes), and the artifact needs the library."""
    return all(c.device.type == "cpu" for c in coords) and enabled()


def pairs_conv_native(features: torch.Tensor, weight: torch.Tensor) -> bool:
    """Whether the native pairs convolution takes these operands: CPU, float32 / float64, one dtype, no
    autocast, and the native form selected."""
    return (
        features.dtype in (torch.float32, torch.float64)
        and weight.dtype == features.dtype
        and not torch.is_autocast_enabled()
        and rulebook_native(features, weight)
    )


def form_report() -> str:
    """One line: which form radet's sparse ops take on CPU in this process, and why (building the ops if
    they are not built)."""
    if not _env_enabled():
        return "torch form: RADET_NATIVE=0 in the environment (unset it to build and use the native ops)"
    try:
        build()
    except Exception as error:  # noqa: BLE001 -- any build failure means: the torch form
        _state["loaded"] = False
        return f"torch form: the native ops did not build: {failure_reason(error)}"
    ops = ", ".join(name for name in OPS if hasattr(torch.ops.radet, name))
    return f"native form: radet's C++ ops ({ops}) loaded from {build_folder()} (CPU; CUDA: the torch form)"


def main(argv: list[str] | None = None) -> int:
    """``python -m radet.modules.native [--verbose]``: build the ops now (``make install`` runs it) and say
    which form runs and why. Exit status 0 either way: the torch form is a working fallback."""
    parser = argparse.ArgumentParser(prog="python -m radet.modules.native", description=main.__doc__)
    parser.add_argument("--verbose", action="store_true", help="show the compiler's commands and output")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.verbose and _env_enabled() and build_problem() is None:
        try:
            build(verbose=True)
        except Exception:  # noqa: BLE001 -- reported below, with the reason
            pass
    print(form_report())
    return 0


if __name__ == "__main__":
    sys.exit(main())
