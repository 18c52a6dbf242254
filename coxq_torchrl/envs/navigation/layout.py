"""Random object placement by rejection sampling with keep-out radii (Safety-Gymnasium's rule)."""

from __future__ import annotations

import numpy as np

__all__ = ["LayoutError", "sample_layout", "sample_position"]

_CANDIDATES = 64  # candidates drawn per vectorised try
_TRIES_PER_OBJECT = 16  # -> up to 1024 candidates for one object before the layout restarts
_LAYOUT_RESTARTS = 100


class LayoutError(RuntimeError):
    """No placement satisfying every keep-out was found."""


def sample_position(
    rng: np.random.Generator,
    keepout: float,
    extent: float,
    others_xy: np.ndarray,
    others_keepout: np.ndarray,
) -> np.ndarray | None:
    """One position in the square of half-width ``extent - keepout`` that keeps clear of others.

    A candidate ``p`` is accepted when ``|p - q_j| >= keepout + keepout_j`` for every placed
    object ``j``. The square shrinks by the object's own keep-out so that it stays inside the
    extent. Returns ``None`` when no candidate out of about a thousand fits.
    """
    half = extent - keepout
    if half <= 0:
        raise LayoutError(f"keep-out {keepout} does not fit in extent {extent}.")
    for _ in range(_TRIES_PER_OBJECT):
        cand = rng.uniform(-half, half, size=(_CANDIDATES, 2))
        if len(others_xy):
            d = np.linalg.norm(cand[:, None, :] - others_xy[None, :, :], axis=-1)
            ok = np.all(d >= keepout + others_keepout[None, :], axis=1)
        else:
            ok = np.ones(_CANDIDATES, dtype=bool)
        hit = np.flatnonzero(ok)
        if len(hit):
            return cand[hit[0]]
    return None


def sample_layout(
    rng: np.random.Generator, keepouts: dict[str, float], extent: float
) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """Place every named object; returns positions ``(2,)`` and yaws in ``[0, 2π)`` by name.

    Objects are placed in the order of ``keepouts``; when one does not fit the whole layout is
    drawn again (as Safety-Gymnasium does), up to 100 times.

    Raises:
        LayoutError: no layout found (the keep-outs do not fit the extent).

    Examples:
        >>> import numpy as np
        >>> xy, yaw = sample_layout(np.random.default_rng(0), {"robot": 0.4, "goal": 0.3}, 1.0)
        >>> bool(np.linalg.norm(xy["robot"] - xy["goal"]) >= 0.7)
        True
    """
    names = list(keepouts)
    radii = np.array([keepouts[n] for n in names], dtype=float)
    for _ in range(_LAYOUT_RESTARTS):
        placed = np.zeros((len(names), 2))
        for i in range(len(names)):
            p = sample_position(rng, radii[i], extent, placed[:i], radii[:i])
            if p is None:
                break
            placed[i] = p
        else:
            yaws = rng.uniform(0.0, 2 * np.pi, size=len(names))
            return (
                {n: placed[i].copy() for i, n in enumerate(names)},
                {n: float(yaws[i]) for i, n in enumerate(names)},
            )
    raise LayoutError(
        f"no layout of {len(names)} objects with keep-outs {sorted(set(radii.tolist()))} fits "
        f"in extent {extent} after {_LAYOUT_RESTARTS} attempts."
    )
