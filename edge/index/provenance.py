"""What the index keeps about each grown pass, and how it tells grown from surveyed.

A grown pass is an ordinary ``passes`` row of the index whose ``meta_json``
holds a ``grown`` entry (covered, like all of the catalog, by the index's
checksum ``meta.catalog_sha256``, so it cannot be edited unnoticed):

===================  ==========================================================
``from_pass``        pass_id of the recorded walk it was cut from
``from_fingerprint`` that walk's content fingerprint (:func:`edge.passes.pass_fingerprint`)
``from_path``        where the walk was when it was grown
``frames``           ``[first, last]``: the walk's frames it holds (inclusive)
``model``            sha256 of the model that placed it (the index's model)
``placed_against``   the surveyed pass_ids it was localized against
``confidence``       mean smoothed confidence of its frames, 0..1
``uncertainty_m``    median smoothed uncertainty, metres
``agreement``        share of its frames whose own best match agrees with the placement
``speed_mps``        its median walking speed
``grown_wall``       when it was added, epoch seconds (UTC)
``software_version`` the edge that grew it
===================  ==========================================================

Surveyed passes (no ``grown`` entry) are never changed by growing or shrinking.
"""

from __future__ import annotations

import json

#: Key of the provenance entry in a grown pass's meta.
GROWN = "grown"


def provenance(row: dict) -> dict | None:
    """The ``grown`` entry of a ``passes`` row, or ``None`` for a surveyed pass."""
    try:
        meta = json.loads(row.get("meta_json") or "{}")
    except (TypeError, ValueError):
        return None
    entry = meta.get(GROWN) if isinstance(meta, dict) else None
    return entry if isinstance(entry, dict) else None


def grown_passes(ix) -> dict[str, dict]:
    """``{pass_id: provenance}`` of every grown pass of the open index ``ix``."""
    out = {}
    for row in ix.passes():
        entry = provenance(row)
        if entry is not None:
            out[row["pass_id"]] = entry
    return out


def surveyed_passes(ix) -> list[str]:
    """pass_ids of the passes that were not grown (surveyed or imported), sorted."""
    return sorted(row["pass_id"] for row in ix.passes() if provenance(row) is None)
