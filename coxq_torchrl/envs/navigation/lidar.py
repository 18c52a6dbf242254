"""Safety-Gymnasium's pseudo-lidar: a geometric bearing histogram, not a ray cast."""

from __future__ import annotations

import numpy as np

__all__ = ["pseudo_lidar"]


def pseudo_lidar(
    ego_xy: np.ndarray,
    num_bins: int = 16,
    max_dist: float = 3.0,
    alias: bool = True,
    groups: np.ndarray | None = None,
    num_groups: int = 1,
) -> np.ndarray:
    """One pseudo-lidar reading from object positions given in the robot's frame.

    Each object falls in the bin of its bearing ``atan2(y, x) mod 2π`` (bin ``k`` covers
    ``[2πk/n, 2π(k+1)/n)``, counter-clockwise from the robot's heading) with value
    ``max(0, max_dist - distance) / max_dist``; the closest object of a bin wins (``max``).
    With ``alias`` an object also lights its two neighbouring bins, scaled by where its bearing
    falls inside its own bin (``a = bearing/bin_width - k``): the next bin gets ``a·value``, the
    previous one ``(1 - a)·value``.

    Args:
        ego_xy: ``(num_objects, 2)`` positions relative to the robot, in its frame.
        num_bins: bins per full turn.
        max_dist: range; objects at or beyond it read 0.
        alias: spread each reading into its neighbouring bins.
        groups: optional ``(num_objects,)`` integer object type in ``[0, num_groups)``: every
            type gets its own reading, all computed in one pass.
        num_groups: number of object types when ``groups`` is given.

    Returns:
        ``(num_bins,)`` float array in ``[0, 1]``, or ``(num_groups, num_bins)`` with
        ``groups``.

    Examples:
        >>> import numpy as np
        >>> pseudo_lidar(np.array([[1.5, 0.0]]), num_bins=4, alias=False)
        array([0.5, 0. , 0. , 0. ])
    """
    out = np.zeros(num_bins * (1 if groups is None else num_groups))
    if len(ego_xy) == 0:
        return out if groups is None else out.reshape(num_groups, num_bins)
    dist = np.hypot(ego_xy[:, 0], ego_xy[:, 1])
    value = np.maximum(0.0, max_dist - dist) / max_dist
    width = 2 * np.pi / num_bins
    position = (np.arctan2(ego_xy[:, 1], ego_xy[:, 0]) % (2 * np.pi)) / width
    # `% num_bins` guards the bearing that rounds up to exactly 2π.
    bins = position.astype(np.int64) % num_bins
    offset = np.zeros_like(bins) if groups is None else np.asarray(groups) * num_bins
    if alias:
        frac = position - np.floor(position)
        index = np.concatenate(
            [bins + offset, (bins + 1) % num_bins + offset, (bins - 1) % num_bins + offset]
        )
        np.maximum.at(out, index, np.concatenate([value, frac * value, (1.0 - frac) * value]))
    else:
        np.maximum.at(out, bins + offset, value)
    return out if groups is None else out.reshape(num_groups, num_bins)
