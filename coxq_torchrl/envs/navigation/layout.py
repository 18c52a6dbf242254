"""Random object placement by rejection sampling with keep-out radii (Safety-Gymnasium's rule).

Two sources of draws share that rule (:class:`GeneratorDraws`, :class:`SafetyGymnasiumDraws`):
our own, vectorised on a ``np.random.Generator``, and Safety-Gymnasium 1.0.0's own random
stream (one ``np.random.RandomState``, drawn one number at a time in its order), with which a
seed gives Safety-Gymnasium's layout.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "GOAL_RESAMPLE_TRIES",
    "GeneratorDraws",
    "LayoutDraws",
    "LayoutError",
    "SafetyGymnasiumDraws",
    "first_goal",
    "sample_layout",
    "sample_position",
]

GOAL_RESAMPLE_TRIES = 10_000  # Safety-Gymnasium's tries for a goal position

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


class LayoutDraws:
    """The random draws of a layout, of a goal position and of a goal button.

    The env asks one of these for every random choice of its world (never its physics), so
    that the source of randomness is one choice: :class:`GeneratorDraws` or
    :class:`SafetyGymnasiumDraws`.
    """

    def layout(self, keepouts: dict[str, float], extent: float
               ) -> tuple[dict[str, np.ndarray], dict[str, float]]:
        """Every object's position and yaw, placed in the order of ``keepouts``."""
        raise NotImplementedError

    def position(self, keepout: float, extent: float, others_xy: np.ndarray,
                 others_keepout: np.ndarray, tries: int) -> np.ndarray | None:
        """A position clear of the others (a goal); ``None`` when ``tries`` draws all fail."""
        raise NotImplementedError

    def button(self, num: int) -> int:
        """A button index in ``[0, num)``, uniformly."""
        raise NotImplementedError

    def physics_step(self) -> None:
        """Called once per env step, for a stream that draws there (Safety-Gymnasium's)."""


class GeneratorDraws(LayoutDraws):
    """Our draws on a ``np.random.Generator``: :func:`sample_layout` and :func:`sample_position`.

    Examples:
        >>> draws = GeneratorDraws(np.random.default_rng(0))
        >>> xy, yaw = draws.layout({"robot": 0.4, "goal": 0.3}, 1.0)
        >>> 0 <= draws.button(4) < 4
        True
    """

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def layout(self, keepouts, extent):
        return sample_layout(self.rng, keepouts, extent)

    def position(self, keepout, extent, others_xy, others_keepout, tries):
        return sample_position(self.rng, keepout, extent, others_xy, others_keepout, tries=tries)

    def button(self, num):
        return int(self.rng.integers(num))


class SafetyGymnasiumDraws(LayoutDraws):
    """Safety-Gymnasium 1.0.0's draws, in its order, on its own ``np.random.RandomState``.

    Its ``env.reset(seed=s)`` seeds ``RandomState(s)`` and draws, one number at a time:

    1. the layout (its ``build_layout``): up to 10 000 attempts; in each, every object in
       placement order takes up to 100 candidates ``(uniform(lo, hi), uniform(lo, hi))`` with
       ``lo, hi = -extent + keepout, extent - keepout``, and the first one whose distance to
       every placed object ``j`` is not below ``keepout + keepout_j`` is kept; an object
       without one restarts the attempt;
    2. one yaw ``uniform(0, 2 pi)`` per object, in the same order (the agent's, then each
       object's);
    3. the first goal: Goal and Push draw a new goal position, up to 10 000 candidates, clear
       of every object but the goal (:meth:`position`); Button draws the goal button
       (``choice(num)``, :meth:`button`).

    Each env step then draws once more (its frame skip, ``binomial(10, 1.0)``: always 10
    physics steps, but it advances the stream), and a met goal draws the next goal the same
    way. The distances are computed as Safety-Gymnasium computes them, so that a candidate
    on the keep-out boundary is judged the same.

    Examples:
        >>> draws = SafetyGymnasiumDraws(np.random.RandomState(0))
        >>> xy, yaw = draws.layout({"agent": 0.4}, 1.5)
        >>> [round(float(v), 4) for v in xy["agent"]]  # uniform(-1.1, 1.1) twice
        [0.1074, 0.4734]
    """

    def __init__(self, rs: np.random.RandomState) -> None:
        self.rs = rs

    def _first_clear(self, keepout: float, extent: float, others_xy: np.ndarray,
                     others_keepout: np.ndarray, tries: int) -> np.ndarray | None:
        # One candidate at a time, as Safety-Gymnasium draws them: a batch would draw past
        # the first clear one, and a RandomState is costly to put back (a state copy).
        lo, hi = -extent + keepout, extent - keepout
        # Python floats: per candidate this is cheaper than NumPy's calls on ~20 objects, and
        # (a - b)**2 summed and square-rooted rounds as NumPy's square/sum/sqrt does.
        others = [(float(x), float(y), float(k) + keepout)
                  for (x, y), k in zip(others_xy, others_keepout, strict=True)]
        uniform, sqrt = self.rs.uniform, math.sqrt
        for _ in range(tries):
            x, y = uniform(lo, hi), uniform(lo, hi)
            for ox, oy, need in others:
                dx, dy = x - ox, y - oy
                if sqrt(dx * dx + dy * dy) < need:
                    break
            else:
                return np.array([x, y])
        return None

    def layout(self, keepouts, extent):
        names = list(keepouts)
        radii = np.array([keepouts[n] for n in names], dtype=float)
        if np.any(radii >= extent):
            bad = names[int(np.argmax(radii >= extent))]
            raise LayoutError(
                f"keep-out {keepouts[bad]} of {bad!r} does not fit in extent {extent}."
            )
        placed = np.zeros((len(names), 2))
        for _ in range(_LAYOUT_RESTARTS):
            for i in range(len(names)):
                xy = self._first_clear(radii[i], extent, placed[:i], radii[:i],
                                       _TRIES_PER_OBJECT)
                if xy is None:
                    break  # object i does not fit: the whole layout is drawn again
                placed[i] = xy
            else:
                yaws = self.rs.uniform(0, 2 * np.pi, size=len(names))
                return ({n: placed[i].copy() for i, n in enumerate(names)},
                        {n: float(yaws[i]) for i, n in enumerate(names)})
        raise LayoutError(
            f"no layout of {len(names)} objects with keep-outs {sorted(set(radii.tolist()))} "
            f"fits in extent {extent} after {_LAYOUT_RESTARTS} attempts."
        )

    def position(self, keepout, extent, others_xy, others_keepout, tries):
        if extent - keepout <= 0:
            raise LayoutError(f"keep-out {keepout} does not fit in extent {extent}.")
        return self._first_clear(keepout, extent, others_xy, others_keepout, tries)

    def button(self, num):
        return int(self.rs.choice(num))

    def physics_step(self) -> None:
        # Safety-Gymnasium draws its frame skip at every step: binomial(10, p=1) is always 10,
        # but the draw advances the stream, which the next goal and the next layout read.
        self.rs.binomial(10, 1.0)


def first_goal(draws: LayoutDraws, xy: dict[str, np.ndarray], keepouts: dict[str, float],
               extent: float) -> np.ndarray:
    """The episode's first goal position, redrawn clear of every object's layout position.

    Safety-Gymnasium places a goal with the other objects (which keeps them clear of it) and
    then, at every reset, draws the goal again (``build_goal_position``) anywhere clear of
    all of them: the goal is the second draw, not the layout's.

    Raises:
        LayoutError: none of :data:`GOAL_RESAMPLE_TRIES` candidates is clear.
    """
    others = [n for n in keepouts if n != "goal"]
    pos = draws.position(keepouts["goal"], extent, np.array([xy[n] for n in others]),
                         np.array([keepouts[n] for n in others]), GOAL_RESAMPLE_TRIES)
    if pos is None:
        raise LayoutError(
            f"no goal position clear of the {len(others)} placed objects in extent {extent} "
            f"after {GOAL_RESAMPLE_TRIES} draws."
        )
    return pos
