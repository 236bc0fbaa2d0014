"""Candidates of a full search by the query's rarest words: a small inverted file.

The projected query (:class:`edge.index.fast.ProjectedMatcher`) ranks every
row by a 32-dimensional approximation of the chi2 kernel and re-ranks the
best 100 exactly.  At 90,000 frames that ranking holds the exact best row for
about a quarter of fresh queries, and for none on a route whose places differ
only in words the projection does not keep.  A lost wearer's full search then
cannot find the place again, however long the filter waits.

:class:`RareWordProbe` keeps the postings (rows and L2-normalised values) of
the index's rarest words only, those that together hold ``share`` of its
non-zeros (10 %: about 1,000 of 4,000 words, 8 bytes a posting).  A query
takes its ``words`` non-zero words with the highest ``a * log(N / df)`` (its
normalised value times the word's inverse document frequency) among them,
sums the chi2 terms ``a b / (a + b)`` of their postings, and hands its ``rows``
best rows to the exact re-ranking.  Measured on the 90,000-frame synthetic
index of ``tools/bench/bench_realtime.py`` (72 fresh queries over six routes):
the exact best row was among the 100 rows so found for 96 % of the queries
(the projection's 100: 42 %, none on route C5) in about 0.5 ms.

This is the inverted file of :class:`edge.index.Matcher` cut to rare words and
few of them per query: tf-idf candidate generation (Sivic and Zisserman 2003,
"Video Google") in front of exact chi2 scoring.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from edge.errors import ConfigError
from edge.index.arrayfile import open_array_file, write_array_file
from edge.index.ranking import top_rows

#: Share of the index's non-zeros the kept (rarest) words hold.
PROBE_SHARE = 0.1
#: The query's words whose postings are read.
PROBE_WORDS = 16
FORMAT = "edge-rare-word-probe/1"


class RareWordProbe:
    """Postings of the rarest words of an index of ``n`` rows (module docstring).

    ``ptr (K+1,) int64`` (empty lists for words not kept), ``rows (P,) uint32``,
    ``vals (P,) float32`` (each row's value over its L2 norm), ``idf (K,) float32``
    (``log(n / df)``, 0 for words not kept), ``key``: what the postings were made from.
    """

    def __init__(self, ptr: np.ndarray, rows: np.ndarray, vals: np.ndarray,
                 idf: np.ndarray, n: int, key: str | None = None) -> None:
        self.ptr, self.rows, self.vals = ptr, rows, vals
        self.idf, self.n, self.key = idf, int(n), key

    @property
    def nbytes(self) -> int:
        """Bytes held: postings, pointers and weights."""
        return int(self.ptr.nbytes + self.rows.nbytes + self.vals.nbytes + self.idf.nbytes)

    @classmethod
    def build(cls, indptr: np.ndarray, words: np.ndarray, values: np.ndarray,
              inv: np.ndarray, dim: int, share: float = PROBE_SHARE,
              key: str | None = None, block: int = 8192) -> RareWordProbe:
        """The postings of the CSR rows ``(indptr (N+1,), words, values)`` (``inv (N,)``:
        each row's inverse L2 norm) for the rarest of the ``dim`` words holding at most
        ``share`` of the non-zeros (:meth:`from_blocks` over slices of them)."""
        indptr = np.asarray(indptr, np.int64)

        def read(r0: int, r1: int):
            lo, hi = int(indptr[r0]), int(indptr[r1])
            return np.diff(indptr[r0:r1 + 1]), words[lo:hi], values[lo:hi]

        return cls.from_blocks(read, indptr.size - 1, inv, dim, share, key, block)

    @classmethod
    def from_blocks(cls, read, n: int, inv: np.ndarray, dim: int,
                    share: float = PROBE_SHARE, key: str | None = None,
                    block: int = 8192) -> RareWordProbe:
        """The postings of ``n`` rows read ``block`` at a time by ``read(r0, r1) -> (lengths
        (r1 - r0,), words, values)`` (for example from an index's rows sidecar), twice: once
        to count each word's rows, once to fill its postings in place (a counting sort,
        rows ascending within a word), so only the kept postings and one block are held."""
        if isinstance(share, bool) or not isinstance(share, int | float) or not 0 < share <= 1:
            raise ConfigError(f"probe share must lie in (0, 1], got {share!r}")
        df = np.zeros(dim, np.int64)
        for r0 in range(0, n, block):
            _, w, _ = read(r0, min(n, r0 + block))
            df += np.bincount(np.asarray(w, np.int64), minlength=dim)[:dim]
        order = np.argsort(df, kind="stable")
        kept = np.zeros(dim, bool)
        kept[order[np.cumsum(df[order]) <= share * max(1, int(df.sum()))]] = True
        counts = np.where(kept, df, 0)
        ptr = np.r_[0, np.cumsum(counts)].astype(np.int64)
        rows = np.empty(int(ptr[-1]), np.uint32)
        vals = np.empty(int(ptr[-1]), np.float32)
        fill = ptr[:-1].copy()
        for r0 in range(0, n, block):
            r1 = min(n, r0 + block)
            lens, w, v = read(r0, r1)
            w = np.asarray(w, np.int64)
            sel = kept[w]
            if not sel.any():
                continue
            r = np.repeat(np.arange(r0, r1, dtype=np.int64), lens)[sel]
            w = w[sel]
            v = np.asarray(v, np.float32)[sel] * inv[r]
            by_word = np.argsort(w, kind="stable")
            ws = w[by_word]
            start = np.flatnonzero(np.r_[True, ws[1:] != ws[:-1]])
            size = np.diff(np.r_[start, ws.size])
            dest = fill[ws] + (np.arange(ws.size) - np.repeat(start, size))
            rows[dest] = r[by_word]
            vals[dest] = v[by_word]
            fill[ws[start]] += size
        idf = np.where(kept & (df > 0), np.log(n / np.maximum(df, 1)), 0.0).astype(np.float32)
        return cls(ptr, rows, vals, idf, n, key)

    def top(self, a: np.ndarray, rows: int, words: int = PROBE_WORDS) -> np.ndarray:
        """``(<= rows,) int64`` the best rows by the chi2 terms of the L2-normalised query
        ``a (K,) float32``'s ``words`` rarest-weighted kept words (none: empty)."""
        nz = np.flatnonzero(self.idf[:a.size] * a[:self.idf.size] > 0)
        if not nz.size:
            return np.zeros(0, np.int64)
        pick = nz[np.argsort(-(a[nz] * self.idf[nz]), kind="stable")[:words]]
        lo, hi = self.ptr[pick], self.ptr[pick + 1]
        spans = list(zip(lo.tolist(), hi.tolist(), strict=True))
        r = np.concatenate([self.rows[s:e] for s, e in spans])
        b = np.concatenate([self.vals[s:e] for s, e in spans])
        aw = np.repeat(a[pick], hi - lo)
        terms = aw * b
        terms /= aw + b
        part = np.bincount(r, weights=terms, minlength=self.n)
        k = min(int(rows), int(np.count_nonzero(part)))
        if k <= 0:
            return np.zeros(0, np.int64)
        return top_rows(part, k).astype(np.int64)

    # -- keeping ------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Write the postings to ``path`` atomically: an array file of
        :mod:`edge.index.arrayfile` (every byte under CRC-32) with their key."""
        write_array_file(path, FORMAT, {"key": self.key or "", "n": self.n},
                         {"ptr": self.ptr, "rows": self.rows, "vals": self.vals,
                          "idf": self.idf})

    @classmethod
    def load(cls, path: str | Path | None, key: str, n: int) -> RareWordProbe | None:
        """The postings kept in ``path`` under ``key`` for ``n`` rows, mapped (only the
        postings a query reads become resident); ``None`` when the file is missing,
        damaged (a block off its CRC-32), another key's or another size's: build them
        again then."""
        got, _ = (None, "off") if path is None else open_array_file(path, FORMAT, key)
        if got is None or got.header.get("n") != n:
            return None
        f = got.arrays
        probe = cls(f["ptr"], f["rows"], f["vals"], f["idf"], n, key)
        probe._file = got  # the mapping lives as long as the probe
        # every byte matched its CRC-32 under this key; the shapes must fit (the postings
        # themselves are not read here: that would make them all resident)
        ok = probe.ptr.ndim == 1 and int(probe.ptr[-1]) == probe.rows.size == probe.vals.size \
            and probe.idf.size == probe.ptr.size - 1
        return probe if ok else None
