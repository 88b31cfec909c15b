"""How an incubation-time window cuts its history into blocks, and what that costs in accuracy.

A window of τ covers m = τ/Δt substeps. :class:`BlockLayout` cuts the history into
blocks of b substeps, at most ``max_blocks`` of them per window, and says where the
trailing edge t − τ lies (:meth:`BlockLayout.edge_at`). With b = 1 (exact mode) the
window is exact to round-off; with b > 1 (block mode) the oldest block is replaced by a
quadratic, which costs at most D·h²/(16τ) in the window value, D the largest |dq/dt| and
h = bΔt (:meth:`BlockLayout.error_bound`), or (4/27)·(h/τ)·V, V the variation of q
within the oldest block (:meth:`BlockLayout.variation_bound`; both derived in
:class:`~icrit.criterion.window.IncubationWindow`). The second bounds a jump, however
steep: a load that jumps by J costs at most the fraction
:attr:`BlockLayout.jump_error` = (4/27)·h/τ of J, 0.46 % with the default 32 blocks
(h/τ = 1/32). :meth:`BlockLayout.summary` gives these figures for a run's summary.

Examples
--------
>>> layout = BlockLayout(tau=1.0, dt=1e-3)              # m = 1000 substeps, 32 blocks at most
>>> layout.mode, layout.block_size, layout.n_blocks
('block', 32, 32)
>>> round(layout.jump_error, 6)                         # (4/27) · 32e-3
0.004741
>>> BlockLayout(tau=1.0, dt=0.1).mode
'exact'
"""

from __future__ import annotations

import math

import numpy as np

from icrit.errors import InputError

__all__ = ["BlockLayout", "TRAILING_EDGE_CONSTANT", "VARIATION_CONSTANT", "DEFAULT_MAX_BLOCKS", "positive"]

#: Sharp constant C of the trailing-edge error bound |ΔW| ≤ C · max|dq/dt| · h² / τ
#: (h the block length); derived in :class:`~icrit.criterion.window.IncubationWindow`.
TRAILING_EDGE_CONSTANT = 1.0 / 16.0

#: Constant of the same error in terms of the variation V of q within the oldest block,
#: |ΔW| ≤ C · V · h / τ: the largest |k_σ(η)| of the window's error kernel (at σ = 1/3,
#: η = 0 and σ = 2/3, η = 1).
VARIATION_CONSTANT = 4.0 / 27.0

#: Blocks per window kept when nothing else is asked (``numerics.max_blocks`` of a case).
DEFAULT_MAX_BLOCKS = 32


def positive(field: str, value) -> float:
    """``value`` as a float if it is a finite number > 0, else :class:`~icrit.errors.InputError` on ``field``.

    >>> positive("tau", 2)
    2.0
    """
    if not (isinstance(value, (int, float, np.integer, np.floating)) and math.isfinite(value)
            and value > 0):
        raise InputError(field, value, "a finite number > 0")
    return float(value)


def positives(**values) -> tuple[float, ...]:
    """:func:`positive` of each keyword argument, in order: the checked values as floats.

    >>> positives(rate=8, tau=1.5)
    (8.0, 1.5)
    """
    return tuple(positive(field, value) for field, value in values.items())


class BlockLayout:
    """The blocks of a window of ``tau`` sampled every ``dt``.

    Parameters
    ----------
    tau : float
        Incubation time τ in s (> 0).
    dt : float
        Substep Δt in s (> 0). Δt need not divide τ; m = τ/Δt may be below 1.
    max_blocks : int, optional
        Cap on the number R of blocks per window (>= 2, default :data:`DEFAULT_MAX_BLOCKS`).

    Notes
    -----
    b is the smallest block size giving R = ceil(m / b) <= ``max_blocks`` blocks per
    window, i.e. b = max(1, ceil(m / max_blocks)); b = 1 whenever m <= ``max_blocks``.
    Block j covers [j h, (j+1) h], h = bΔt; a ring of R + 1 slots holds the blocks that
    touch the window.
    """

    def __init__(self, tau: float, dt: float, max_blocks: int = DEFAULT_MAX_BLOCKS):
        if not (isinstance(max_blocks, (int, np.integer)) and max_blocks >= 2):
            raise InputError("window.max_blocks", max_blocks, "an integer >= 2")
        self.tau = positive("window.tau", tau)
        self.dt = positive("window.dt", dt)
        m = self.tau / self.dt
        # τ/Δt that is an integer up to the rounding of the division is taken
        # as that integer, so that the ring is not one block longer than needed.
        if abs(m - round(m)) <= 1e-12 * m:
            m = float(round(m))
        if not (m <= 1e9):
            raise InputError("window.tau/dt", m, "at most 1e9 substeps per window")
        #: Substeps per window m = τ/Δt (not necessarily an integer).
        self.m = m
        self._m_whole = math.floor(m)
        self._m_frac = m - self._m_whole  # exact in floating point
        #: The cap on the blocks per window.
        self.max_blocks = int(max_blocks)
        #: Substeps per block b (1: exact mode).
        self.block_size = max(1, math.ceil(m / max_blocks))
        #: Blocks per window R = ceil(m/b) (<= max_blocks).
        self.n_blocks = math.ceil(m / self.block_size)
        #: Slots of the ring, R + 1.
        self.slots = self.n_blocks + 1
        #: Block length h = bΔt in s.
        self.h = self.block_size * self.dt

    @property
    def exact(self) -> bool:
        """True in exact mode (b = 1): the window is exact to round-off."""
        return self.block_size == 1

    @property
    def mode(self) -> str:
        """``"exact"`` (b = 1) or ``"block"`` (b > 1)."""
        return "exact" if self.exact else "block"

    def edge_at(self, step: int):
        """Block j holding the trailing edge t_step - τ, and the edge's position
        σ in [0, 1) inside it.

        m = p + f with p integer: step - m = (step - p) - f is split so that
        only small integers meet f, which keeps σ exact to round-off however
        large step grows (step - m in floating point would lose digits).
        """
        r, b, f = step - self._m_whole, self.block_size, self._m_frac
        if f == 0.0:
            edge = r // b
            return edge, (r - edge * b) / b
        # r - f lies in (r - 1, r), and floor((r - f)/b) = (r - 1) // b
        edge = (r - 1) // b
        return edge, ((r - edge * b) - f) / b

    def error_bound(self, qdot_max: float) -> float:
        """Bound on |W_computed - W_exact| from the trailing-edge interpolation.

        Parameters
        ----------
        qdot_max : float
            Largest |dq/dt| of the history (>= 0), in units of q per second.

        Returns
        -------
        float
            qdot_max · h² / (16 τ) in units of q for b > 1; 0 for b = 1, where
            W is exact up to round-off.
        """
        if not (isinstance(qdot_max, (int, float, np.integer, np.floating))
                and math.isfinite(qdot_max) and qdot_max >= 0):
            raise InputError("qdot_max", qdot_max, "a finite number >= 0")
        if self.exact:
            return 0.0
        return TRAILING_EDGE_CONSTANT * float(qdot_max) * self.h ** 2 / self.tau

    def variation_bound(self, variation: float) -> float:
        """Bound on |W_computed - W_exact| for a history that varies by at most ``variation``
        within any block: (4/27) · variation · h / τ (0 for b = 1).

        It holds however steep the history (a jump within one substep, where the bound of
        :meth:`error_bound` grows with the rate).

        Examples
        --------
        >>> round(BlockLayout(1.0, 1e-3, max_blocks=10).variation_bound(2.0), 12)   # h = 0.1
        0.02962962963
        """
        if not (isinstance(variation, (int, float, np.integer, np.floating))
                and math.isfinite(variation) and variation >= 0):
            raise InputError("variation", variation, "a finite number >= 0")
        if self.exact:
            return 0.0
        return VARIATION_CONSTANT * float(variation) * self.h / self.tau

    @property
    def jump_error(self) -> float:
        """The bound for a history that jumps by J, as a fraction of J: (4/27)·h/τ (0 in exact mode).

        A wave front that crosses a cell is such a jump; the same figure is the bound relative
        to the threshold for a jump of the threshold itself.
        """
        return self.variation_bound(1.0)

    def summary(self) -> dict:
        """The layout and its error bound, for a run's summary.

        Keys: ``window_mode`` (``"exact"`` or ``"block"``), ``window_block_size`` (b),
        ``window_blocks`` (R), ``window_max_blocks`` (the cap), ``window_error_bound_per_rate``
        (h²/(16τ) in s: times the largest |dq/dt| of a history it bounds the error of W) and
        ``window_error_bound_relative`` (:attr:`jump_error`: times the size of a jump it
        bounds the error of W).

        Examples
        --------
        >>> BlockLayout(1.0, 1e-3, max_blocks=10).summary()["window_block_size"]
        100
        """
        return {"window_mode": self.mode, "window_block_size": self.block_size, "window_blocks": self.n_blocks,
                "window_max_blocks": self.max_blocks, "window_error_bound_per_rate": self.error_bound(1.0),
                "window_error_bound_relative": self.jump_error}
