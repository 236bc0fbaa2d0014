"""A site that learns from its wearers' walks (``edge site``, ``docs/SITE.md``).

A surveyed pass costs a surveyor and a wheel; a wearer walks the same
corridors every day, under conditions no survey saw.  This package turns
such walks (recorded by ``edge localize --record``, with no wheel) into
reference passes of the site's index, without letting them drift:

- :mod:`edge.site.place` localizes a whole walk again against the
  *surveyed* passes only, with forward-backward smoothing
  (:mod:`edge.localize.smoother`), giving every frame a route, a position,
  an uncertainty and a confidence;
- :mod:`edge.site.accept` keeps only the confident, consistent stretches
  (one route, a walker's speed, frames that agree with their own matches)
  and says why anything else was refused;
- :mod:`edge.site.grow` adds the accepted stretches to the index with their
  provenance, lists them (``status``) and removes them exactly (``shrink``);
- :mod:`edge.index.provenance` reads and writes what is kept about each grown pass.
"""
