"""The names of the index's queries, in one place that costs nothing to import.

``exact`` (every row scored exactly: the paper's protocol; the default),
``projected`` (compact projections of every row, the best re-ranked
exactly) and ``windowed`` (the projected query restricted to the temporal
filter's window).  :mod:`edge.index.choose` builds the matcher of a name;
the command line offers these names without importing NumPy.
"""

from __future__ import annotations

#: The query names, exact first (the default).
QUERIES = ("exact", "projected", "windowed")
