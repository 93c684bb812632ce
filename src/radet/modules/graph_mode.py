"""Graph mode: the forms of radet's ops that ``torch.export`` traces, with no host read.

In eager mode radet's sparse ops read sizes back to the host (each offset's pair count of a rule book,
a loop bound): cheap on the CPU, and what keeps the gathers and GEMMs exact to the pairs. An exported
graph cannot hold such reads: every one is a data-dependent size, and a Python branch on it stops the
trace. In graph mode each op takes a form whose only data-dependent sizes are the numbers of sites and
points (the outputs of ``unique`` and ``nonzero``), and never branches on them:

- rule books and convolutions on the CPU take radet's native ops, whose pair counts stay a tensor
  (:mod:`radet.modules.native`: the exported graph holds each op as a node); without them (CUDA,
  ``RADET_NATIVE=0``) rule books are neighbour tables ``[M_out, K]`` (a shadow row where no input is), and
  a sparse convolution is one gather and one GEMM over all offsets
  (:class:`~radet.modules.rulebook.TableRuleBook`);
- input checks become asserts inside the graph (:func:`check`);
- loops over chunks of pairs run as one chunk.

The results are the eager forms' up to float rounding (sums taken in another order). Graph mode is on
while ``torch.export`` traces, and inside ``with graph_mode():`` in eager (to measure or test those forms).
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import torch
from torch import Tensor

__all__ = ["check", "constant_cache", "graph_mode", "in_graph_mode", "tracing", "true_if_known"]

_forced = [False]
F = TypeVar("F", bound=Callable[..., Any])


def in_graph_mode() -> bool:
    """Whether ops take their graph forms: during ``torch.export`` or inside :func:`graph_mode`."""
    return _forced[0] or torch.compiler.is_exporting()


@contextlib.contextmanager
def graph_mode(enabled: bool = True) -> Iterator[None]:
    """Run eager code in the graph forms (module docstring); restores the previous setting."""
    previous, _forced[0] = _forced[0], enabled
    try:
        yield
    finally:
        _forced[0] = previous


def check(condition: Tensor, message: str) -> None:
    """Raise ``ValueError(message)`` unless the 0-d bool ``condition`` holds.

    While ``torch.export`` traces, the check is an assert inside the graph (``torch._assert_async``: the
    artifact fails at run time with that message) instead of a read of ``condition`` back to the host.
    """
    if tracing():
        torch._assert_async(condition, message)
    elif not bool(condition):
        raise ValueError(message)


def true_if_known(value: bool | torch.SymBool) -> bool:
    """``bool(value)``, except that a condition on a data-dependent size is taken to be False (no guard):
    for shortcuts that are only an optimisation when they hold (e.g. "every cell is a site")."""
    from torch.fx.experimental.symbolic_shapes import guard_or_false

    return guard_or_false(value)


def tracing() -> bool:
    """Whether ``torch.export`` (or ``torch.compile``) is tracing: tensors made now are the trace's."""
    return torch.compiler.is_exporting() or torch.compiler.is_compiling()


def constant_cache(maxsize: int) -> Callable[[F], F]:
    """``functools.lru_cache`` for functions that make constant tensors, bypassed while :func:`tracing`:
    a tensor made during a trace belongs to it (a fake tensor in non-strict export) and must not be
    served to a later eager call."""

    def wrap(function: F) -> F:
        cached = functools.lru_cache(maxsize=maxsize)(function)

        @functools.wraps(function)
        def call(*args: Any, **kwargs: Any) -> Any:
            return function(*args, **kwargs) if tracing() else cached(*args, **kwargs)

        call.cache_clear = cached.cache_clear  # type: ignore[attr-defined]
        return call  # type: ignore[return-value]

    return wrap
