"""Random object placement by rejection sampling with keep-out radii (Safety-Gymnasium's rule)."""

from __future__ import annotations

import numpy as np

__all__ = ["LayoutError", "sample_layout", "sample_position"]

# Safety-Gymnasium's rule: up to 100 draws per object, and when one object does not fit the
# whole layout is drawn again, up to 10 000 times. Draws are vectorised: the first fitting
# candidate of a batch is the one sequential draws would have kept.
_TRIES_PER_OBJECT = 100
_ROUNDS = (10, 90)  # the 100 draws of one object, in two vectorised rounds
_LAYOUT_RESTARTS = 10_000
_FIRST_BATCH, _MAX_BATCH = 16, 256  # layout attempts drawn side by side
_BATCH = 100


class LayoutError(RuntimeError):
    """No placement satisfying every keep-out was found."""


def sample_position(
    rng: np.random.Generator,
    keepout: float,
    extent: float,
    others_xy: np.ndarray,
    others_keepout: np.ndarray,
    tries: int = _TRIES_PER_OBJECT,
) -> np.ndarray | None:
    """One position in the square of half-width ``extent - keepout`` that keeps clear of others.

    A candidate ``p`` is accepted when ``|p - q_j| >= keepout + keepout_j`` for every placed
    object ``j``. The square shrinks by the object's own keep-out so that it stays inside the
    extent. Returns ``None`` when none of ``tries`` uniform candidates fits.
    """
    half = extent - keepout
    if half <= 0:
        raise LayoutError(f"keep-out {keepout} does not fit in extent {extent}.")
    for start in range(0, tries, _BATCH):
        n = min(_BATCH, tries - start)
        cand = rng.uniform(-half, half, size=(n, 2))
        if len(others_xy):
            d = np.linalg.norm(cand[:, None, :] - others_xy[None, :, :], axis=-1)
            ok = np.all(d >= keepout + others_keepout[None, :], axis=1)
        else:
            ok = np.ones(n, dtype=bool)
        hit = np.flatnonzero(ok)
        if len(hit):
            return cand[hit[0]]
    return None


def _place_object(
    rng: np.random.Generator,
    placed: np.ndarray,
    alive: np.ndarray,
    i: int,
    half: float,
    need: np.ndarray,
) -> np.ndarray:
    """Object ``i`` of every live attempt: the first fitting one of up to 100 uniform draws.

    The draws come in two rounds (10, then 90 for the attempts that found no fit yet), which
    keeps the first fitting draw of the 100 while sparing most of the distance computations.
    Writes ``placed[a, i]`` and returns the attempts that are still alive.
    """
    todo = alive
    for n in _ROUNDS:
        if len(todo) == 0:
            break
        cand = rng.uniform(-half, half, size=(len(todo), n, 2))
        if i:
            # |c - p|^2 = |c|^2 + |p|^2 - 2 c.p, the cross term as one batched product.
            others = placed[todo, :i]
            d2 = (cand * cand).sum(-1)[:, :, None] + (others * others).sum(-1)[:, None, :]
            d2 -= 2 * (cand @ others.transpose(0, 2, 1))
            ok = (d2 >= need).all(axis=2)
        else:
            ok = np.ones((len(todo), n), dtype=bool)
        first = ok.argmax(axis=1)
        fits = ok[np.arange(len(todo)), first]
        placed[todo[fits], i] = cand[fits, first[fits]]
        todo = todo[~fits]
    return np.setdiff1d(alive, todo, assume_unique=True)


def sample_layout(
    rng: np.random.Generator, keepouts: dict[str, float], extent: float
) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """Place every named object; returns positions ``(2,)`` and yaws in ``[0, 2π)`` by name.

    Objects are placed in the order of ``keepouts``, each with up to 100 draws; when one does
    not fit the whole layout is drawn again (as Safety-Gymnasium does), up to 10 000 times.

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
    half = extent - radii
    if np.any(half <= 0):
        bad = names[int(np.argmax(half <= 0))]
        raise LayoutError(f"keep-out {keepouts[bad]} of {bad!r} does not fit in extent {extent}.")
    need = (radii[:, None] + radii[None, :]) ** 2  # squared minimum centre distances
    left, batch = _LAYOUT_RESTARTS, _FIRST_BATCH
    while left > 0:
        # `batch` independent layout attempts side by side: the first one that places every
        # object is, in distribution, what attempts drawn one after another would return.
        b = min(batch, left)
        left -= b
        placed = np.zeros((b, len(names), 2))
        alive = np.arange(b)
        for i in range(len(names)):
            alive = _place_object(rng, placed, alive, i, half[i], need[i, :i])
            if len(alive) == 0:
                break
        else:
            yaws = rng.uniform(0.0, 2 * np.pi, size=len(names))
            layout = placed[alive[0]]
            return (
                {n: layout[i].copy() for i, n in enumerate(names)},
                {n: float(yaws[i]) for i, n in enumerate(names)},
            )
        batch = min(2 * batch, _MAX_BATCH)
    raise LayoutError(
        f"no layout of {len(names)} objects with keep-outs {sorted(set(radii.tolist()))} fits "
        f"in extent {extent} after {_LAYOUT_RESTARTS} attempts."
    )
