"""Ground truth of place recognition between a reference and a query image sequence.

Inside ``edge`` the ground truth is, per query image, the set of reference
images that show the same place (:class:`GroundTruth`); indices count the
images of each folder in natural file-name order (``img2`` before
``img10``, the order :mod:`edge.importers.sequence` imports them in), from 0.
It is read from the forms datasets ship it in:

- **identity** (:func:`identity`, the default of ``edge evaluate --sequences``):
  query ``i`` shows the place of reference ``i``; both folders hold the same
  number of images;
- **VPR-Bench** (Zaffar et al., "VPR-Bench", IJCV 2021): a folder with
  ``ref/``, ``query/`` and ``ground_truth_new.npy``, a ``(Q, 2)`` NumPy
  object array whose rows are ``[query_index, [reference indices...]]``
  (:func:`vpr_bench_layout`, :func:`read_vpr_bench`);
- a **correspondence CSV** (:func:`read_correspondence_csv`): rows
  ``query file name, reference file name or reference index``, an optional
  header line, several rows per query allowed;
- a **ground-truth matrix** ``(queries, references)`` (:func:`read_matrix`):
  ``.npy`` (bool or 0/1 numbers), ``.csv`` (0/1 numbers, one line per
  query) or an 8-bit image (PNG, ...; one pixel row per query, non-zero =
  same place).

:func:`load_ground_truth` picks the form from the file.  Identity and
correspondence CSVs give one reference per query and are widened by
``tolerance`` frames either side (the literature's +-2 frames); a matrix or
a VPR-Bench file already says which references count and is taken as it is.
Folders may hold different numbers of images, except for identity.
Anything malformed is an :class:`~edge.errors.EvaluationError` naming the
file, the value and what to do.
"""

from __future__ import annotations

import csv
import importlib
import pickle
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.errors import EvaluationError

#: The ground-truth file of a VPR-Bench dataset folder.
VPR_BENCH_FILE = "ground_truth_new.npy"
#: Image formats read as a ground-truth matrix.
MATRIX_IMAGE_SUFFIXES = (".png", ".bmp", ".pgm", ".tif", ".tiff")


@dataclass(frozen=True)
class GroundTruth:
    """Per query, the sorted reference indices showing its place.

    ``correct[q]`` : ``(n_q,)`` int64, sorted, unique, in ``0 .. n_references - 1``
    (empty: query ``q`` has no true match in the references).
    ``source`` : how it was made, for the report (e.g. ``identity +-2 frames``).
    """

    correct: tuple[np.ndarray, ...]
    n_references: int
    source: str

    @classmethod
    def from_sets(cls, sets: Sequence[Iterable[int]], n_references: int, source: str,
                  where: str = "ground truth") -> GroundTruth:
        """Validate per-query index collections and build the ground truth.

        ``where`` names the file in error messages.  Refuses an index outside
        ``0 .. n_references - 1`` and a ground truth where no query has a match.
        """
        correct = []
        for q, refs in enumerate(sets):
            arr = np.unique(np.asarray(list(refs), dtype=np.int64))
            if arr.size and (arr[0] < 0 or arr[-1] >= n_references):
                bad = int(arr[0] if arr[0] < 0 else arr[-1])
                raise EvaluationError(
                    f"{where}: query {q} lists reference {bad}, outside 0..{n_references - 1} "
                    f"(the reference folder holds {n_references} images); check that the file "
                    "belongs to these folders and counts references from 0")
            correct.append(arr)
        if not correct:
            raise EvaluationError(f"{where}: no queries; give one entry per query image")
        if not any(a.size for a in correct):
            raise EvaluationError(f"{where}: no query has a correct reference; check the file")
        return cls(tuple(correct), int(n_references), source)

    @property
    def n_queries(self) -> int:
        return len(self.correct)

    @property
    def shape(self) -> tuple[int, int]:
        """``(queries, references)``, the shape of the score matrices it judges."""
        return self.n_queries, self.n_references

    @property
    def matched(self) -> np.ndarray:
        """``(Q,)`` bool: the query has at least one correct reference."""
        return np.array([a.size > 0 for a in self.correct])

    def hits(self, ranked: np.ndarray) -> np.ndarray:
        """``(Q, k)`` bool: whether each of the ``(Q, k)`` ranked reference indices is correct."""
        ranked = np.asarray(ranked, dtype=np.int64)
        out = np.zeros(ranked.shape, dtype=bool)
        for q, refs in enumerate(self.correct):
            if refs.size:
                out[q] = np.isin(ranked[q], refs, assume_unique=False)
        return out

    def matrix(self) -> np.ndarray:
        """``(Q, R)`` bool: ``True`` where query and reference show the same place."""
        m = np.zeros(self.shape, dtype=bool)
        for q, refs in enumerate(self.correct):
            m[q, refs] = True
        return m

    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """``(queries (P,), references (P,))``: every correct pair, for plotting."""
        q = np.repeat(np.arange(self.n_queries), [a.size for a in self.correct])
        r = np.concatenate(self.correct) if self.correct else np.zeros(0, np.int64)
        return q, r

    def widened(self, tolerance: int) -> GroundTruth:
        """Every correct reference widened by ``tolerance`` frames either side (clipped)."""
        if tolerance <= 0:
            return self
        offsets = np.arange(-tolerance, tolerance + 1)
        sets = [np.clip((a[:, None] + offsets).ravel(), 0, self.n_references - 1)
                for a in self.correct]
        return GroundTruth.from_sets(sets, self.n_references,
                                     f"{self.source}, +-{tolerance} frames")

    def summary(self) -> dict:
        """Counts for ``results.json`` and the report."""
        sizes = np.array([a.size for a in self.correct])
        return {"source": self.source, "queries": self.n_queries,
                "references": self.n_references, "queries_with_match": int((sizes > 0).sum()),
                "mean_correct_per_query": float(sizes.mean())}


def identity(n_queries: int, n_references: int, tolerance: int = 2) -> GroundTruth:
    """Query ``i`` shows reference ``i``, correct within ``+-tolerance`` frames."""
    if n_queries != n_references:
        raise EvaluationError(
            f"the query folder has {n_queries} images and the reference folder {n_references}; "
            "identity correspondence needs the same number in both (trim the longer one, or "
            "give the correspondences with --ground-truth FILE)")
    base = GroundTruth.from_sets([[i] for i in range(n_queries)], n_references, "identity")
    return base.widened(tolerance)


# -- VPR-Bench ---------------------------------------------------------------

def vpr_bench_layout(folder: Path) -> tuple[Path, Path, Path]:
    """``(ref/, query/, ground_truth_new.npy)`` of a VPR-Bench dataset folder, checked."""
    folder = Path(folder)
    if not folder.is_dir():
        raise EvaluationError(f"VPR-Bench folder {folder} does not exist; give a dataset folder "
                              f"holding ref/, query/ and {VPR_BENCH_FILE}")
    ref, query, gt = folder / "ref", folder / "query", folder / VPR_BENCH_FILE
    missing = [p.name for p in (ref, query) if not p.is_dir()] + \
        ([gt.name] if not gt.is_file() else [])
    if missing:
        raise EvaluationError(f"VPR-Bench folder {folder} lacks {', '.join(missing)}; a dataset "
                              f"folder holds ref/ (references), query/ and {VPR_BENCH_FILE}")
    return ref, query, gt


#: The only globals an object ``.npy`` may name: NumPy's array and scalar reconstruction.
_NUMPY_GLOBALS = {("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
                  ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
                  ("numpy", "ndarray"), ("numpy", "dtype")}


class _ArrayUnpickler(pickle.Unpickler):
    """Unpickles NumPy arrays, scalars, lists and tuples only; any other global is refused.

    An object ``.npy`` is a pickle, and a pickle may run any code; this one
    cannot: it resolves nothing but :data:`_NUMPY_GLOBALS`.
    """

    def find_class(self, module: str, name: str):
        if (module, name) not in _NUMPY_GLOBALS:
            raise pickle.UnpicklingError(f"{module}.{name} is not part of a NumPy array")
        if module.startswith("numpy.core") and hasattr(np, "_core"):
            module = module.replace("numpy.core", "numpy._core", 1)
        return getattr(importlib.import_module(module), name)


def _read_object_npy(path: Path) -> np.ndarray:
    """An object array from ``path`` without running code (:class:`_ArrayUnpickler`)."""
    fmt = np.lib.format
    try:
        with open(path, "rb") as fh:
            version = fmt.read_magic(fh)
            if version == (1, 0):
                shape, _, dtype = fmt.read_array_header_1_0(fh)
            elif version == (2, 0):
                shape, _, dtype = fmt.read_array_header_2_0(fh)
            else:
                raise ValueError(f"unsupported .npy version {version}")
            if not dtype.hasobject:
                return np.load(path, allow_pickle=False)
            array = _ArrayUnpickler(fh).load()
    except (ValueError, EOFError, pickle.UnpicklingError, AttributeError, ImportError,
            TypeError, IndexError) as exc:
        raise EvaluationError(f"{path}: not a readable NumPy ground-truth array ({exc}); save it "
                              "with numpy.save") from None
    if not isinstance(array, np.ndarray) or array.shape != tuple(shape):
        raise EvaluationError(f"{path}: its content is not the array its header declares; save "
                              "it again with numpy.save")
    return array


def _plain(value):
    """A NumPy scalar as its Python value (for messages: ``3``, not ``np.int64(3)``)."""
    return value.item() if isinstance(value, np.generic) else value


def _index(value, path: Path, what: str) -> int:
    """``value`` as an integer index (Python or NumPy integer, or an integral float)."""
    if isinstance(value, bool | np.bool_):
        raise EvaluationError(f"{path}: {what} is {_plain(value)!r}, a boolean, not an index")
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating) and float(value).is_integer():
        return int(value)
    raise EvaluationError(f"{path}: {what} is {_plain(value)!r}; expected an integer index")


def read_vpr_bench(path: Path, n_queries: int, n_references: int) -> GroundTruth:
    """VPR-Bench's ``ground_truth_new.npy``: rows ``[query_index, [reference indices...]]``.

    The file must be a ``(n_queries, 2)`` array, each query index
    ``0 .. n_queries - 1`` exactly once (rows in any order), each second
    entry a list, tuple or 1-D integer array of reference indices (a single
    integer is one reference; an empty list, no match).  Read without
    running pickled code (:class:`_ArrayUnpickler`).
    """
    path = Path(path)
    return _vpr_bench_truth(_read_object_npy(path), path, n_queries, n_references)


def _vpr_bench_truth(arr: np.ndarray, path: Path, n_queries: int,
                     n_references: int) -> GroundTruth:
    if not arr.dtype.hasobject:
        raise EvaluationError(
            f"{path}: a {arr.dtype} array of shape {arr.shape}; a VPR-Bench ground truth is an "
            "object array of rows [query_index, [reference indices]]")
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise EvaluationError(
            f"{path}: shape {arr.shape}; a VPR-Bench ground truth has one row "
            f"[query_index, [reference indices]] per query, shape ({n_queries}, 2)")
    if arr.shape[0] != n_queries:
        raise EvaluationError(
            f"{path}: {arr.shape[0]} rows for {n_queries} query images; give one row per image "
            "of query/ (or check that the file belongs to this folder)")
    sets: list[list[int] | None] = [None] * n_queries
    for row in range(arr.shape[0]):
        q = _index(arr[row, 0], path, f"row {row}'s query index")
        if not 0 <= q < n_queries:
            raise EvaluationError(f"{path}: row {row} names query {q}, outside 0..{n_queries - 1} "
                                  f"(query/ holds {n_queries} images)")
        if sets[q] is not None:
            raise EvaluationError(f"{path}: query {q} has two rows (row {row} again); give one "
                                  "row per query")
        refs = arr[row, 1]
        if isinstance(refs, np.ndarray):
            if refs.ndim > 1:
                raise EvaluationError(f"{path}: row {row}'s references are a {refs.ndim}-d "
                                      "array; give a list of reference indices")
            refs = refs.reshape(-1).tolist()
        elif isinstance(refs, int | np.integer) and not isinstance(refs, bool | np.bool_):
            refs = [refs]
        elif not isinstance(refs, list | tuple):
            raise EvaluationError(f"{path}: row {row}'s references are {_plain(refs)!r} "
                                  f"({type(refs).__name__}); give a list of reference indices")
        sets[q] = [_index(r, path, f"row {row}'s reference") for r in refs]
    return GroundTruth.from_sets(sets, n_references, f"VPR-Bench {path.name}", where=str(path))


# -- matrices ------------------------------------------------------------------

def _matrix_truth(m: np.ndarray, path: Path, n_queries: int, n_references: int,
                  binary: bool) -> GroundTruth:
    if m.ndim != 2:
        raise EvaluationError(f"{path}: a {m.ndim}-d array of shape {m.shape}; give a "
                              f"(queries, references) = ({n_queries}, {n_references}) matrix")
    if m.shape != (n_queries, n_references):
        hint = (" (it looks transposed: rows are queries, columns references)"
                if m.shape == (n_references, n_queries) else "")
        raise EvaluationError(
            f"{path}: shape {m.shape}; the folders need ({n_queries}, {n_references}) = "
            f"(query images, reference images){hint}")
    if m.dtype != bool:
        if not np.issubdtype(m.dtype, np.number):
            raise EvaluationError(f"{path}: values of type {m.dtype}; give booleans or 0/1")
        if binary:
            bad = ~np.isin(m, (0, 1))
            if bad.any():
                q, r = (int(i) for i in np.argwhere(bad)[0])
                raise EvaluationError(
                    f"{path}: value {_plain(m[q, r])!r} at query {q}, reference {r}; a ground-truth "
                    "matrix holds 1 (same place) or 0 (not)")
    m = m.astype(bool)
    return GroundTruth.from_sets([np.flatnonzero(row) for row in m], n_references,
                                 f"matrix {path.name}", where=str(path))


def _read_matrix_csv(path: Path) -> np.ndarray | None:
    """The CSV's numbers as a 2-D array, or ``None`` when a field is not a number."""
    rows = []
    for _, fields in _csv_rows(path):
        try:
            rows.append([float(f) for f in fields])
        except ValueError:
            return None
    if not rows:
        raise EvaluationError(f"{path}: the file is empty; give a matrix or correspondences")
    widths = {len(r) for r in rows}
    if len(widths) != 1:
        raise EvaluationError(f"{path}: rows of {sorted(widths)} numbers; every row of a "
                              "ground-truth matrix has one number per reference image")
    return np.array(rows)


def read_matrix(path: Path, n_queries: int, n_references: int) -> GroundTruth:
    """A ``(queries, references)`` ground-truth matrix from ``.npy``, ``.csv`` or an image."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        m = _read_object_npy(path)
        if m.dtype.hasobject:
            raise EvaluationError(f"{path}: an object array; give a numeric or boolean "
                                  "(queries, references) matrix")
        return _matrix_truth(m, path, n_queries, n_references, binary=True)
    if suffix == ".csv":
        m = _read_matrix_csv(path)
        if m is None:
            raise EvaluationError(f"{path}: a field is not a number; a matrix CSV holds only "
                                  "0 and 1")
        return _matrix_truth(m, path, n_queries, n_references, binary=True)
    if suffix in MATRIX_IMAGE_SUFFIXES:
        import cv2

        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise EvaluationError(f"{path}: not a readable image; save the matrix as an 8-bit "
                                  "grey PNG")
        if img.dtype != np.uint8:
            raise EvaluationError(f"{path}: a {img.dtype} image; save the matrix as an 8-bit "
                                  "grey PNG (non-zero = same place)")
        if img.ndim == 3:
            if not (img == img[..., :1]).all():
                raise EvaluationError(f"{path}: a colour image; save the matrix as an 8-bit "
                                      "grey PNG (non-zero = same place)")
            img = img[..., 0]
        return _matrix_truth(img, path, n_queries, n_references, binary=False)
    raise EvaluationError(f"{path}: unknown ground-truth format {suffix or '(no suffix)'}; "
                          f"give .npy, .csv or an image ({', '.join(MATRIX_IMAGE_SUFFIXES)})")


# -- correspondence CSV ------------------------------------------------------------

def _csv_rows(path: Path):
    """``(line number, stripped fields)`` of the non-blank, non-comment lines of ``path``."""
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise EvaluationError(f"{path}: cannot read it as UTF-8 text ({exc})") from None
    for line_no, fields in enumerate(csv.reader(text.splitlines()), 1):
        fields = [f.strip() for f in fields]
        if not fields or all(not f for f in fields) or fields[0].startswith("#"):
            continue
        yield line_no, fields


def _looks_like_image_name(text: str) -> bool:
    from edge.importers.common import IMAGE_SUFFIXES

    return Path(text).suffix.lower() in IMAGE_SUFFIXES


def read_correspondence_csv(path: Path, query_names: Sequence[str],
                            reference_names: Sequence[str], tolerance: int = 2) -> GroundTruth:
    """Rows ``query file name, reference file name or index``; widened by ``tolerance``.

    File names may carry a folder (only the last part is compared); a
    reference index counts reference images from 0 in natural order.  A
    first line that names no image (``query,reference``) is a header.
    Several rows of one query give it several correct references; a query
    without a row has no true match.  An unknown query or reference name,
    an index out of range or a row of other than two fields is refused.
    """
    path = Path(path)
    queries = {n: i for i, n in enumerate(query_names)}
    refs = {n: i for i, n in enumerate(reference_names)}
    sets: list[set[int]] = [set() for _ in query_names]
    first = True
    rows = 0
    for line_no, fields in _csv_rows(path):
        if first and not _looks_like_image_name(fields[0]) and Path(fields[0]).name not in queries:
            first = False
            continue  # a header
        first = False
        if len(fields) != 2:
            raise EvaluationError(f"{path}:{line_no}: {len(fields)} fields; a correspondence "
                                  "row is 'query file name, reference file name or index'")
        qname, rtext = Path(fields[0]).name, fields[1]
        if qname not in queries:
            raise EvaluationError(f"{path}:{line_no}: query {fields[0]!r} is not an image of the "
                                  f"query folder ({len(queries)} images, e.g. "
                                  f"{query_names[0]}); check the file names")
        rname = Path(rtext).name
        if rname in refs:
            r = refs[rname]
        elif rtext.lstrip("-").isdigit():
            r = int(rtext)
            if not 0 <= r < len(refs):
                raise EvaluationError(
                    f"{path}:{line_no}: reference index {r} is outside 0..{len(refs) - 1} (the "
                    f"reference folder holds {len(refs)} images, counted from 0)")
        else:
            raise EvaluationError(f"{path}:{line_no}: reference {rtext!r} is neither an image of "
                                  "the reference folder nor an index; check the file names")
        sets[queries[qname]].add(r)
        rows += 1
    if rows == 0:
        raise EvaluationError(f"{path}: no correspondence rows; give 'query file name, "
                              "reference file name or index' per line")
    gt = GroundTruth.from_sets([sorted(s) for s in sets], len(refs),
                               f"correspondences {path.name}", where=str(path))
    return gt.widened(tolerance)


# -- any file ----------------------------------------------------------------

def load_ground_truth(path: Path, query_names: Sequence[str], reference_names: Sequence[str],
                      tolerance: int = 2) -> GroundTruth:
    """Read ``path`` in the form it is in (see the module's list).

    ``query_names`` and ``reference_names``: the folders' image file names in
    natural order.  ``.npy``: an object array is VPR-Bench's rows, a numeric
    one a matrix; ``.csv``: all numbers is a matrix, otherwise
    correspondences (widened by ``tolerance``); an image is a matrix.
    """
    path = Path(path)
    if not path.is_file():
        raise EvaluationError(f"ground truth {path} does not exist; give a .npy, .csv or PNG file")
    nq, nr = len(query_names), len(reference_names)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        arr = _read_object_npy(path)
        if arr.dtype.hasobject:
            return _vpr_bench_truth(arr, path, nq, nr)
        return _matrix_truth(arr, path, nq, nr, binary=True)
    if suffix == ".csv":
        m = _read_matrix_csv(path)
        if m is not None:
            return _matrix_truth(m, path, nq, nr, binary=True)
        return read_correspondence_csv(path, query_names, reference_names, tolerance)
    return read_matrix(path, nq, nr)
