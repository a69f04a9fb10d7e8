"""The executor seam of the sweeps: how a batch of independent runs is mapped over a function.

``roadheader compare`` (variants x seeds) and ``roadheader tune`` (gain candidates x seeds) are
batches of closed-loop runs that do not depend on one another. They hand the batch to a
``RunMap``: ``serial_map`` runs it here, in order; the edge passes in another map that sends the
runs elsewhere (``api.sweeps``: a Dask cluster) without this package knowing how. A map must
return the results in the order of the items, so that every map gives the same answer.

The functions a sweep maps are module-level and its items frozen dataclasses, so that they
pickle and a map may run them in other processes.

    >>> serial_map(abs, [-2, 3, -1])
    [2, 3, 1]
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol, TypeVar

T = TypeVar("T")
R = TypeVar("R")


class RunMap(Protocol):
    """Maps ``fn`` over ``items``: the results in the items' order, ``on_result`` called once per
    result as it arrives (in any order; for progress). The error of the first failing item (in
    item order) is raised."""

    def __call__(
        self,
        fn: Callable[[T], R],
        items: Sequence[T],
        on_result: Callable[[R], None] | None = None,
    ) -> list[R]: ...


def serial_map(
    fn: Callable[[T], R], items: Sequence[T], on_result: Callable[[R], None] | None = None
) -> list[R]:
    """The runs one after the other in this process (the default ``RunMap``)."""
    out = []
    for item in items:
        result = fn(item)
        out.append(result)
        if on_result is not None:
            on_result(result)
    return out
