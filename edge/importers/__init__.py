"""Importers of real data into passes.

- :func:`import_rsm` — the RSM dataset's layout (frames + ``ground_truth_C<c>_P<p>.csv``);
- :func:`import_sequence` — a folder of images per traversal, with identity or CSV
  frame correspondences (Nordland, ...);
- :func:`import_video` — a video file with a CSV of per-frame positions or times.

Each writes complete passes (``docs/PASS_FORMAT.md``) and returns their paths;
malformed input raises :class:`edge.errors.InputDataError` naming the file and line.
"""

from edge.importers.rsm import import_rsm, import_rsm_pass
from edge.importers.sequence import import_sequence
from edge.importers.video import import_video

__all__ = ["import_rsm", "import_rsm_pass", "import_sequence", "import_video"]
