"""A pass's content fingerprint: what makes two passes the same pass.

:func:`pass_fingerprint` hashes (SHA-256) what the index and the evaluation
take from a pass: its identity (route, ``pass_id``, device profile, creation
time), every frame's times and the CRC-32s of its JPEG and thumbnail, and the
ground-truth positions.  It reads only ``pass.sqlite`` (no pixels), so it
costs milliseconds; a pass recorded again under a known ``pass_id`` has
different frame CRCs and times, and so a different fingerprint.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

#: Version of the fingerprint's recipe; part of the hashed bytes.
FINGERPRINT_VERSION = 1


def pass_fingerprint(reader) -> str:
    """The 64-hex-digit SHA-256 content fingerprint of the open pass ``reader``.

    ``reader`` is an :class:`~edge.passes.reader.PassReader`.  Ground truth
    enters when the pass has it (a complete pass); otherwise only the frames.
    """
    from edge.errors import PassError

    meta = reader.meta
    digest = hashlib.sha256()
    digest.update(json.dumps(
        {"version": FINGERPRINT_VERSION, "route": meta.get("route"),
         "pass_id": meta.get("pass_id"), "device_profile": meta.get("device_profile"),
         "created_wall": meta.get("created_wall"), "position_unit": meta.get("position_unit")},
        sort_keys=True, default=str).encode())
    digest.update(np.ascontiguousarray(reader.times(), dtype="<f8").tobytes())
    digest.update(np.ascontiguousarray(reader.wall_times(), dtype="<f8").tobytes())
    digest.update(np.ascontiguousarray(reader.frame_crcs(), dtype="<i8").tobytes())
    try:
        positions = reader.positions()
    except PassError:
        positions = np.empty(0)
    digest.update(np.ascontiguousarray(positions, dtype="<f8").tobytes())
    return digest.hexdigest()
