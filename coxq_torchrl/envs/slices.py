"""Flat observation vectors described by a table of named slices."""

from __future__ import annotations

from collections.abc import Mapping

__all__ = ["slice_table"]


def slice_table(sizes: Mapping[str, int]) -> dict[str, slice]:
    """Consecutive slices of the given sizes, in the mapping's order.

    Examples:
        >>> slice_table({"speed": 1, "waypoints": 4})
        {'speed': slice(0, 1, None), 'waypoints': slice(1, 5, None)}
    """
    table, start = {}, 0
    for key, size in sizes.items():
        table[key] = slice(start, start + size)
        start += size
    return table
