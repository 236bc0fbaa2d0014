"""Choose a query over the index by name: ``exact``, ``projected`` or ``windowed``.

The three answer the same question (which index rows look like this
frame?) at different costs:

- ``exact``: :class:`edge.index.query.Matcher`, every row scored exactly
  (chi2 inverted file, Hellinger or Euclidean); any model.  The paper's
  protocol.
- ``projected``: compact projections of every row and the exact score of
  the 100 best: :class:`edge.index.fast.ProjectedMatcher` for chi2-scored
  histograms (encodings ``ha`` and ``ha_cells``),
  :class:`edge.index.vlad_compact.CompactVladMatcher` (PCA-reduced rows,
  exact Hellinger re-ranking) for Hellinger-scored VLAD; not for
  Euclidean-scored LW_COLOR, whose exact query is already cheap.
- ``windowed``: :class:`edge.index.windowed.WindowedMatcher` (chi2) or
  :class:`edge.index.vlad_compact.WindowedCompactVladMatcher` (Hellinger),
  the projected query restricted to the temporal filter's window between
  periodic full searches; the same models, and only with the filter.

:func:`make_matcher` builds one from a loaded
:class:`~edge.index.store.EncodingSet`; :func:`check_query` refuses a
combination that cannot work (before the index is loaded, given the
model's encoding and scoring); :func:`query_name` names the query of a
matcher.  The projected and windowed matchers fit their projection when
they are built, about a second of one x86 core per 10,000 rows of HA-4000
(:mod:`edge.index.fast`) and 8 s per 10,000 rows of VLAD-256
(:mod:`edge.index.vlad_compact`); a Raspberry Pi takes several times longer.
Both keep it in their ``cache`` file for the next start.
"""

from __future__ import annotations

from edge.errors import ConfigError
from edge.index.query import Matcher, QueryMatcher
from edge.index.store import EncodingSet
from edge.queries import QUERIES

#: Scorings the fast queries serve: chi2 (HA histograms) and Hellinger (VLAD).
FAST_SCORINGS = ("chi2", "hellinger")


def check_query(query: str, scoring: str, encoding: str | None = None, method: str | None = None,
                use_filter: bool = True, model: str | None = None) -> None:
    """Refuse a query that cannot serve a model or a pipeline.

    Parameters
    ----------
    query : one of :data:`QUERIES`.
    scoring, encoding, method : the model's (``edge.scoring``, ``edge.encoding``, ``edge.method``).
    use_filter : whether the temporal filter runs (``windowed`` needs it).
    model : how to name the model in messages (a path), if known.

    Raises
    ------
    ConfigError
        for an unknown name, ``projected``/``windowed`` with a model whose
        scoring is neither chi2 nor Hellinger (LW_COLOR), ``windowed`` without the filter.
    """
    if query not in QUERIES:
        raise ConfigError(f"unknown query {query!r}; choose one of {', '.join(QUERIES)}")
    if query == "exact":
        return
    if scoring not in FAST_SCORINGS:
        what = f"model {model}" if model else "the model"
        kind = "/".join(x for x in (method, encoding) if x) or "its encodings"
        raise ConfigError(
            f"--query {query} serves chi2-scored histograms (encodings ha and ha_cells) and "
            f"Hellinger-scored VLAD, but {what} encodes {kind} with {scoring} scoring; use "
            "--query exact with this model (its exact query is one pass over short rows), or "
            "build and index an HA or VLAD model ('edge graph build --encoding ha', with "
            "--cells for the fast encoder, or '--encoding vlad')"
        )
    if query == "windowed" and not use_filter:
        raise ConfigError(
            "--query windowed scores only the temporal filter's window, so it needs the filter; "
            "drop --no-filter, or use --query projected for single-frame estimates"
        )


def make_matcher(db: EncodingSet, query: str = "exact", use_filter: bool = True,
                 copy: bool = False, **options) -> QueryMatcher:
    """The matcher named ``query`` over the encodings ``db``.

    ``options`` go to :class:`~edge.index.fast.ProjectedMatcher` or
    :class:`~edge.index.windowed.WindowedMatcher` for a chi2 model, to
    :class:`~edge.index.vlad_compact.CompactVladMatcher` or
    :class:`~edge.index.vlad_compact.WindowedCompactVladMatcher` for a
    Hellinger one (``dims``, ``rerank``, ``full_every``, ``cache``, ...);
    ``copy`` to :class:`Matcher` (``False``: a Hellinger model's rows are
    normalised in place, half the memory).  Refusals as :func:`check_query`,
    with the model row of ``db``.
    """
    m = db.model
    check_query(query, m.get("scoring"), m.get("encoding"), m.get("method"), use_filter,
                model=str(m.get("sha256", ""))[:12] or None)
    if query == "exact":
        if options:
            raise ConfigError(f"the exact query takes no options, got {', '.join(sorted(options))}")
        return Matcher(db, copy=copy)
    if m.get("scoring") == "hellinger":
        from edge.index.vlad_compact import CompactVladMatcher, WindowedCompactVladMatcher

        cls = CompactVladMatcher if query == "projected" else WindowedCompactVladMatcher
        return cls(db, **options)
    if query == "projected":
        from edge.index.fast import ProjectedMatcher

        return ProjectedMatcher(db, **options)
    from edge.index.windowed import WindowedMatcher

    return WindowedMatcher(db, **options)


def query_name(matcher: QueryMatcher) -> str:
    """``"windowed"``, ``"projected"`` or ``"exact"``: the query ``matcher`` runs."""
    return matcher.name
