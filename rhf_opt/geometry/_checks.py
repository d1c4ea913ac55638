"""Boundary validation shared by the math modules (not part of the public API)."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from ..errors import FormationError


def points(x, name: str = "nominal", *, min_rows: int = 1) -> np.ndarray:
    """Return ``x`` as a finite float64 (n, d) array with d in {2, 3}, or raise."""
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise FormationError(f"{name}: cannot read as a numeric array ({exc})") from None
    if arr.ndim != 2 or arr.shape[1] not in (2, 3):
        raise FormationError(f"{name}: expected shape (n, d) with d in {{2, 3}}, got shape {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        i, k = map(int, np.argwhere(bad)[0])
        raise FormationError(f"{name}: agent {i}, coordinate {k} is {arr[i, k]} (not finite)")
    if arr.shape[0] < min_rows:
        raise FormationError(f"{name}: needs at least {min_rows} agents, got {arr.shape[0]}")
    return arr


def indices(x, n: int, name: str, *, allow_empty: bool = False) -> tuple[int, ...]:
    """Return ``x`` as a tuple of distinct ints in ``[0, n)``, or raise naming the bad entry."""
    if isinstance(x, (int, np.integer)):
        x = (x,)
    try:
        items = list(x)
    except TypeError:
        raise FormationError(f"{name}: expected a sequence of agent indices, got {x!r}") from None
    out = []
    for k, v in enumerate(items):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
            if isinstance(v, (float, np.floating)) and float(v).is_integer():
                v = int(v)
            else:
                raise FormationError(f"{name}[{k}] = {v!r} is not an integer index")
        v = int(v)
        if not 0 <= v < n:
            raise FormationError(f"{name}[{k}] = {v} is out of range for {n} agents (0..{n - 1})")
        out.append(v)
    if len(set(out)) != len(out):
        dup = next(v for v in out if out.count(v) > 1)
        raise FormationError(f"{name}: index {dup} appears more than once")
    if not out and not allow_empty:
        raise FormationError(f"{name}: is empty")
    return tuple(out)


def permutation(x, n: int, name: str = "permutation") -> tuple[int, ...]:
    """Return ``x`` as a permutation of ``range(n)``, or raise."""
    perm = indices(x, n, name)
    if len(perm) != n:
        raise FormationError(f"{name}: has {len(perm)} entries, expected {n} (one slot per agent)")
    return perm


def edge_list(edges: Iterable, n: int, *, directed: bool) -> tuple[tuple[int, int], ...]:
    """Validate an edge list: pairs of distinct in-range indices, no repeats."""
    try:
        items = [tuple(e) for e in edges]
    except TypeError:
        raise FormationError(f"edges: expected a sequence of (j, i) pairs, got {edges!r}") from None
    out: list[tuple[int, int]] = []
    seen: set = set()
    for k, e in enumerate(items):
        if len(e) != 2:
            raise FormationError(f"edges[{k}] = {e!r} is not a pair of agent indices")
        a, b = e
        if not (type(a) is int and type(b) is int and 0 <= a < n and 0 <= b < n):
            a, b = indices(e, n, f"edges[{k}]", allow_empty=True) if a != b else (a, b)
        if a == b:
            raise FormationError(f"edges[{k}] = {e} is a self-loop")
        key = (a, b) if directed or a < b else (b, a)
        if key in seen:
            raise FormationError(f"edges[{k}] = {e} is listed twice")
        seen.add(key)
        out.append((int(a), int(b)))
    return tuple(out)
