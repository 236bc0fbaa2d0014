"""The site index: SQLite storage of encoded passes, and queries against it.

- :func:`open_index` / :class:`Index` (``store``): the SQLite file;
- :class:`Matcher` / :class:`QueryResult` (``query``): in-memory queries;
- :func:`index_passes` (``build``): encode passes through an ONNX graph into the index.

See ``docs/INDEX.md`` for the file's tables.
"""

from __future__ import annotations

from edge.index.query import Match, Matcher, QueryResult, likelihoods
from edge.index.store import EncodingSet, Index, open_index

__all__ = [
    "EncodingSet", "Index", "Match", "Matcher", "QueryResult", "likelihoods", "open_index",
    "index_passes",
]


def index_passes(*args, **kwargs):
    """See :func:`edge.index.build.index_passes` (imported lazily: it needs the runtime)."""
    from edge.index.build import index_passes as _index_passes

    return _index_passes(*args, **kwargs)
