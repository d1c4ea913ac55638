"""Crazyflie flights longer than one trajectory memory: chunks flown from a double buffer.

The firmware's trajectory memory holds 31 pieces for all trajectory ids together. A long flight
is fitted as one C3-continuous piecewise polynomial of many pieces (so position to jerk are
continuous across chunk boundaries too), then cut into chunks of ``CHUNK_OWN`` pieces each plus
a tail of ``CHUNK_TAIL`` piece (the first piece of the next chunk), at most ``CHUNK_PIECES`` = 15
pieces: two chunks fit the memory at once. Chunk k goes to half ``k % 2`` (trajectory id
``k % 2 + 1``, piece offset 0 or 15). The flight script starts chunk k at its start time and then
uploads chunk k + 2 into the half chunk k freed; if a start command arrives late, the drone is
still on the tail, the same path as the next chunk, so it does not jump.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

CHUNK_PIECES = 15  # two chunks fit the firmware's 31 pieces
CHUNK_TAIL = 1  # pieces a chunk runs past the next chunk's start
CHUNK_OWN = CHUNK_PIECES - CHUNK_TAIL
CHUNKS_MAX = 200  # about 2800 pieces: hours of flight


@dataclasses.dataclass(frozen=True)
class Chunk:
    """One upload: ``pieces`` of the whole flight from ``first``, flown from ``start_s`` for
    ``duration_s`` (its own pieces; the tail runs past that)."""

    index: int
    first: int
    pieces: int
    start_s: float
    duration_s: float

    @property
    def trajectory_id(self) -> int:
        return self.index % 2 + 1

    @property
    def piece_offset(self) -> int:
        return (self.index % 2) * CHUNK_PIECES


def chunk_count(pieces: int) -> int:
    """Chunks that a flight of ``pieces`` pieces is cut into."""
    return max(1, math.ceil(pieces / CHUNK_OWN))


def cut(durations: np.ndarray) -> list[Chunk]:
    """The chunks of a flight whose pieces last ``durations`` (M,) seconds."""
    starts = np.concatenate([[0.0], np.cumsum(durations)])
    out = []
    for k in range(chunk_count(len(durations))):
        first = k * CHUNK_OWN
        own = min(CHUNK_OWN, len(durations) - first)
        pieces = min(own + CHUNK_TAIL, len(durations) - first)
        out.append(Chunk(k, first, pieces, float(starts[first]), float(starts[first + own] - starts[first])))
    return out


def chunk_entries(chunks: list[Chunk], name: str) -> list[dict]:
    """export.json's ``"chunks"`` of one drone whose files are ``<name>_<k>.csv``."""
    return [
        {
            "file": f"{name}_{c.index}.csv",
            "start_s": c.start_s,
            "duration_s": c.duration_s,
            "pieces": c.pieces,
            "trajectory_id": c.trajectory_id,
            "piece_offset": c.piece_offset,
        }
        for c in chunks
    ]
