"""Regular two-level fractional factorial designs for a screen, and the effects they estimate.

A ``2^(k-p)`` fraction runs ``N = 2^m`` cells (``m = k - p``): the first ``m`` columns are a full
factorial, each further column is the sum modulo 2 of a subset of them (its *generator*, a bit
mask).  The words of the *defining relation* (every sum of generators, each with its own column)
say what is aliased with what: an effect is confounded with every effect that differs from it by
a word.  The *resolution* is the length of the shortest word: at resolution V every main effect
and every two-factor interaction is aliased only with interactions of three or more factors (so
all of them are estimable when those are negligible); at IV main effects are clear of two-factor
interactions but these are aliased with each other; at III main effects are aliased with
two-factor interactions.

A factor with three levels takes two columns ``(p, q)``: ``00`` is its first level, ``10`` the
second, ``01`` the third and ``11`` the first again (a four-level factor "collapsed" onto three;
its contrasts stay orthogonal to every other column at resolution III or more, and its own
interaction column ``pq`` is estimable at V).  :class:`Model` fits main effects and two-factor
interactions by least squares, a three-level factor coded as two indicators against its first
level.
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass

import numpy as np


def _word_masks(gens: list[int], m: int) -> list[int]:
    """The defining relation's words as bit masks over all columns: each nonempty sum of
    generators, its basic columns and one column (bit ``m + j``) per generator ``j`` used."""
    out = []
    for r in range(1, len(gens) + 1):
        for combo in itertools.combinations(range(len(gens)), r):
            x = 0
            for j in combo:
                x ^= gens[j] | 1 << (m + j)
            out.append(x)
    return out


def _words(gens: list[int], m: int) -> list[int]:
    """The lengths of the defining relation's words."""
    return [bin(w).count("1") for w in _word_masks(gens, m)]


def _score(gens: list[int], m: int, pairs: tuple[tuple[int, int], ...]
           ) -> tuple[int, int, int, int]:
    masks = _word_masks(gens, m)
    w = [bin(x).count("1") for x in masks]
    r = min(w)
    # a word of length 5 holding both columns of a three-level factor aliases an interaction of
    # that factor with another one to a two-factor interaction of two others
    bad = sum(1 for x, n in zip(masks, w, strict=True) if n <= 5 and any(
        x >> a & 1 and x >> b & 1 for a, b in pairs))
    return r, -bad, -w.count(r), -w.count(r + 1)


def generators(k: int, m: int, pairs: tuple[tuple[int, int], ...] = (), restarts: int = 30
               ) -> list[int]:
    """Generators (bit masks over the ``m`` basic columns) of ``k - m`` added columns: highest
    resolution, then no short word holding both columns of a three-level factor (``pairs``), then
    fewest shortest words (a greedy search with seeded restarts; deterministic)."""
    if k <= m:
        return []
    if k - m > 2 ** m - m - 1:
        raise ValueError(f"{k} factors do not fit in {2 ** m} runs")
    cands = [x for x in range(1, 2 ** m) if bin(x).count("1") >= 2]
    rng = np.random.default_rng(0)
    best: tuple[tuple[int, int, int, int], list[int]] | None = None
    for restart in range(restarts + 1):
        gens: list[int] = []
        for _ in range(k - m):
            scored = sorted(((_score([*gens, c], m, pairs), c) for c in cands if c not in gens),
                            reverse=True)
            pick = 0 if restart == 0 else int(rng.integers(min(3, len(scored))))
            gens.append(scored[pick][1])
        s = _score(gens, m, pairs)
        if best is None or s > best[0]:
            best = (s, gens)
    assert best is not None
    return best[1]


def resolution(gens: list[int], m: int) -> int:
    """The length of the shortest word of the defining relation (a full factorial: 0)."""
    return min(_words(gens, m)) if gens else 0


def word_counts(gens: list[int], m: int) -> dict[int, int]:
    """How many words of each length the defining relation has."""
    w = _words(gens, m)
    return {n: w.count(n) for n in sorted(set(w))}


def fraction(k: int, m: int, pairs: tuple[tuple[int, int], ...] = ()
             ) -> tuple[np.ndarray, list[int]]:
    """The (2^m, k) 0/1 matrix of a fraction for ``k`` columns (``pairs``: the column pairs of
    three-level factors) and its generators."""
    gens = generators(k, m, pairs)
    base = np.array(list(itertools.product((0, 1), repeat=m)), dtype=np.int64)[:, ::-1]
    cols = [base[:, i] for i in range(m)]
    for g in gens:
        cols.append(np.bitwise_xor.reduce(base[:, [i for i in range(m) if g >> i & 1]], axis=1))
    return np.stack(cols[:k], axis=1), gens


COLLAPSE = {(0, 0): 0, (1, 0): 1, (0, 1): 2, (1, 1): 0}
"""Two columns -> the level of a three-level factor."""


@dataclass(frozen=True)
class Effect:
    """One term of the fitted model: its name, estimate (a difference of mean episode lengths),
    standard error and the two-sided p of its t-test."""

    name: str
    estimate: float
    se: float
    p: float


@dataclass
class Model:
    """Main effects and two-factor interactions fitted by least squares.

    Each non-first level of a factor is an indicator, centred on its mean over the design's runs
    (so that a main effect is the average change from the first level over the design, not the
    change at the first level of every other factor); an interaction is the product of two
    centred indicators of different factors.  When the runs cannot tell all interactions apart
    (the matrix is not of full column rank, e.g. a fraction of resolution III), only the main
    effects are fitted (``with_interactions`` false)."""

    names: list[str]
    n_levels: list[int]
    centres: np.ndarray = dataclasses.field(init=False)
    beta: np.ndarray = dataclasses.field(init=False)
    main: list[Effect] = dataclasses.field(init=False)
    interactions: list[Effect] = dataclasses.field(init=False)
    with_interactions: bool = dataclasses.field(init=False, default=True)

    def fit(self, levels: np.ndarray, y: np.ndarray) -> Model:
        """Fit to (runs, factors) level indices and (runs,) responses."""
        from scipy.stats import t as student

        raw = self._indicators(levels)
        self.centres = raw.mean(axis=0)
        self.with_interactions = True
        x, terms, kinds = self._matrix(raw)
        if np.linalg.matrix_rank(x) < x.shape[1]:
            self.with_interactions = False
            x, terms, kinds = self._matrix(raw)
        self.beta, *_ = np.linalg.lstsq(x, y, rcond=None)
        resid = y - x @ self.beta
        dof = max(len(y) - int(np.linalg.matrix_rank(x)), 1)
        cov = float(resid @ resid) / dof * np.linalg.pinv(x.T @ x)
        self.main, self.interactions = [], []
        for i, (term, kind) in enumerate(zip(terms, kinds, strict=True)):
            if kind == 0:
                continue
            se = float(np.sqrt(max(cov[i, i], 0.0)))
            p = float(2 * student.sf(abs(self.beta[i]) / se, dof)) if se > 0 else float("nan")
            (self.main if kind == 1 else self.interactions).append(
                Effect(term, float(self.beta[i]), se, p))
        return self

    def predict(self, levels: np.ndarray) -> np.ndarray:
        """The fitted mean at each row of (rows, factors) level indices."""
        x, _, _ = self._matrix(self._indicators(levels))
        return x @ self.beta

    def _indicators(self, levels: np.ndarray) -> np.ndarray:
        levels = np.asarray(levels)
        return np.stack([(levels[:, f] == lv).astype(np.float64)
                         for f, n in enumerate(self.n_levels) for lv in range(1, n)], axis=1)

    def _matrix(self, raw: np.ndarray) -> tuple[np.ndarray, list[str], list[int]]:
        owner = [(f, f"{name}[{lv}]") for f, (name, n) in enumerate(zip(
            self.names, self.n_levels, strict=True)) for lv in range(1, n)]
        centred = raw - self.centres
        cols, terms, kinds = [np.ones(len(raw))], ["intercept"], [0]
        for i, (_, term) in enumerate(owner):
            cols.append(centred[:, i])
            terms.append(term)
            kinds.append(1)
        for (i, (f1, t1)), (j, (f2, t2)) in itertools.combinations(enumerate(owner), 2):
            if f1 != f2 and self.with_interactions:
                cols.append(centred[:, i] * centred[:, j])
                terms.append(f"{t1} x {t2}")
                kinds.append(2)
        return np.stack(cols, axis=1), terms, kinds
