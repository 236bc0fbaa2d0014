"""The ring of per-frame channel maps a space-time encoder keeps between frames.

A ring model (:mod:`edge.graphs.ring_build`) computes window position
``j``'s channel map from window frames ``j .. j + F - 1`` alone (``F`` =
``edge.ring["span"]``), so a map is named by the tuple of the ``F`` frame
indices it was computed from.  :class:`ChannelRing` keeps the maps of the
last window in ``S`` slots under those names: for the next window it
computes only the maps whose names it does not hold (one a frame on a
running stream; all ``R`` at its start), writes each into a slot no longer
needed, and hands the window part the one-hot ``slots`` matrix of where
each position's map is.  Because a name is the exact list of frames, the
result is the whole-window computation's for any window, including the
mirrored or replicated windows at a stream's ends.

Only NumPy: this runs on the device.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["ChannelRing"]


class ChannelRing:
    """The last window's channel maps of a ring encoder (an :class:`edge.graphs.runtime.Encoder`
    whose ``ring`` is not None), each computed once.

    Attributes
    ----------
    computed : channel maps computed since the last :meth:`reset`.
    """

    def __init__(self, encoder) -> None:
        ring = encoder.ring
        self.encoder = encoder
        self.span, self.maps, self.size = int(ring["span"]), int(ring["maps"]), int(ring["slots"])
        self.store = np.zeros((self.size, *ring["channels"]), np.float32)  # (S, C, h, w)
        self.reset()

    def reset(self) -> None:
        """Forget every map (a new stream, whose frame indices start again)."""
        self._names: list[tuple | None] = [None] * self.size
        self.computed = 0

    def encode(self, indices, frame: Callable[[int], np.ndarray]) -> np.ndarray:
        """The ``(E,)`` encoding of the window of frame ``indices`` (``(W,)`` ints).

        ``frame(i)`` returns frame ``i`` as a ``(117, 208, 3) uint8`` thumbnail; it
        is asked only for the frames of maps not already held.
        """
        idx = [int(i) for i in indices]
        names = [tuple(idx[j:j + self.span]) for j in range(self.maps)]
        needed = set(names)
        held = {n: s for s, n in enumerate(self._names) if n in needed}
        free = [s for s, n in enumerate(self._names) if n not in needed]
        slots = np.zeros((self.maps, self.size), np.float32)
        for j, name in enumerate(names):
            s = held.get(name)
            if s is None:
                s = free.pop()
                self.store[s] = self.encoder.channels(np.stack([frame(i) for i in name]))
                self._names[s] = name
                held[name] = s
                self.computed += 1
            slots[j, s] = 1.0
        return self.encoder.encode_ring(self.store, slots)
