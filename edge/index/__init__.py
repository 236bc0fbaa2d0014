"""The site index: SQLite storage of encoded passes, and queries against it.

- :func:`open_index` / :class:`Index` (``store``): the SQLite file;
- :class:`Matcher` / :class:`QueryResult` (``query``): in-memory queries;
- :func:`make_matcher` (``choose``): the ``exact``, ``projected``
  (:mod:`edge.index.fast`) or ``windowed`` (:mod:`edge.index.windowed`) query by name;
- :func:`index_passes` (``build``): encode passes through an ONNX graph into the index.

See ``docs/INDEX.md`` for the file's tables.
"""

from __future__ import annotations

from edge.index.choose import QUERIES, check_query, make_matcher
from edge.index.query import Match, Matcher, QueryResult, likelihoods
from edge.index.store import EncodingSet, Index, open_index

__all__ = [
    "EncodingSet", "Index", "Match", "Matcher", "QUERIES", "QueryResult", "check_query",
    "likelihoods", "make_matcher", "open_index", "index_passes",
]


def index_passes(*args, **kwargs):
    """See :func:`edge.index.build.index_passes` (imported lazily: it needs the runtime)."""
    from edge.index.build import index_passes as _index_passes

    return _index_passes(*args, **kwargs)
