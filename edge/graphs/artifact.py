"""Self-describing graph artifacts: the ``.onnx`` file and its sha256 manifest.

An edge model is two files side by side:

- ``model.onnx``: the graph.  Its ``metadata_props`` describe it (``edge.method``,
  ``edge.encoding``, ``edge.window``, ``edge.scoring``, ``edge.dim``,
  ``edge.params``, ``edge.vocabulary``, ... see :mod:`edge.graphs.build`).
- ``model.onnx.json``: the manifest, written at build time: the file's
  ``sha256`` and ``size``, its inputs and outputs, opset imports, the operator
  domains and types it uses, ``"external_data": "none"``, and a copy of the
  metadata.

How a model is checked on the device, without the ``onnx`` package
------------------------------------------------------------------
The device has onnxruntime but not ``onnx``, and onnxruntime does not expose a
model's operators or its initialisers' storage.  :func:`read_verified` therefore

1. reads the manifest and the model bytes, and compares the bytes' sha256 and
   size with the manifest: any change to the file (one flipped byte) is refused;
2. scans the *verified bytes themselves* with a minimal protobuf reader
   (:func:`scan_model`, about a hundred lines of standard library: it walks
   ``ModelProto -> GraphProto -> NodeProto / TensorProto``, into sub-graphs of
   control-flow attributes and into model-local functions, and skips tensor
   payloads by their length) and refuses any tensor stored as external data
   and any operator or opset outside the standard domains ``""`` /
   ``"ai.onnx"``.  The scan does not trust the manifest, so a manifest edited to
   match a tampered model still cannot smuggle in a custom operator;
3. hands those same bytes (not the path: what was checked is what runs) to
   :func:`edge.graphs.runtime.make_session`, and the runtime compares the
   session's metadata with the manifest's copy.

Everything here except :func:`write_artifact` (build side, lazily imports
``onnx``) uses only the standard library.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from edge.atomic import write_bytes
from edge.errors import ModelError

MANIFEST_FORMAT = "edge-model-manifest/1"
#: Operator-set domains a device runs: the default ONNX domain under both spellings.
STANDARD_DOMAINS = ("", "ai.onnx")
_ELEM_TYPES = {1: "float", 2: "uint8", 3: "int8", 6: "int32", 7: "int64", 9: "bool", 10: "float16", 11: "double"}


def manifest_path(path) -> Path:
    """The manifest beside model ``path``: ``<path>.json``."""
    path = Path(path)
    return path.with_name(path.name + ".json")


# ------------------------------------------------------------------ minimal protobuf reader


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    result = shift = 0
    while True:
        b = buf[i]
        i += 1
        result |= (b & 0x7F) << shift
        if b < 0x80:
            return result, i
        shift += 7
        if shift > 63:
            raise ValueError("varint too long")


def _fields(buf: bytes, start: int, end: int):
    """Yield ``(field_number, wire_type, value)`` of one message in ``buf[start:end]``.

    ``value`` is an int for varints, a ``(start, end)`` span for length-delimited
    fields and None for fixed-width ones.
    """
    i = start
    while i < end:
        key, i = _varint(buf, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(buf, i)
            yield number, wire, value
        elif wire == 1:
            i += 8
            yield number, wire, None
        elif wire == 2:
            n, i = _varint(buf, i)
            if i + n > end:
                raise ValueError("field runs past the end of its message")
            yield number, wire, (i, i + n)
            i += n
        elif wire == 5:
            i += 4
            yield number, wire, None
        else:
            raise ValueError(f"unsupported wire type {wire}")
    if i != end:
        raise ValueError("message ends inside a field")


def _text(buf: bytes, span) -> str:
    return bytes(buf[span[0] : span[1]]).decode("utf-8", "replace")


class _Scan:
    def __init__(self, buf: bytes) -> None:
        self.buf = buf
        self.opsets: list[tuple[str, int]] = []
        self.ops: set[tuple[str, str]] = set()
        self.external: list[str] = []
        self.metadata: dict[str, str] = {}
        self.functions: list[str] = []

    def model(self) -> None:
        for number, wire, v in _fields(self.buf, 0, len(self.buf)):
            if wire != 2:
                continue
            if number == 7:
                self.graph(v)
            elif number == 8:
                self.opsets.append(self.opset(v))
            elif number == 14:
                key, value = self.entry(v)
                self.metadata[key] = value
            elif number == 25:
                self.function(v)

    def opset(self, span) -> tuple[str, int]:
        domain, version = "", 0
        for number, _w, v in _fields(self.buf, *span):
            if number == 1:
                domain = _text(self.buf, v)
            elif number == 2:
                version = v
        return domain, version

    def entry(self, span) -> tuple[str, str]:
        key = value = ""
        for number, _w, v in _fields(self.buf, *span):
            if number == 1:
                key = _text(self.buf, v)
            elif number == 2:
                value = _text(self.buf, v)
        return key, value

    def graph(self, span) -> None:
        for number, wire, v in _fields(self.buf, *span):
            if wire != 2:
                continue
            if number == 1:
                self.node(v)
            elif number == 5:
                self.tensor(v)
            elif number == 15:
                self.sparse(v)

    def function(self, span) -> None:
        name = domain = ""
        for number, wire, v in _fields(self.buf, *span):
            if wire != 2:
                continue
            if number == 1:
                name = _text(self.buf, v)
            elif number == 10:
                domain = _text(self.buf, v)
            elif number == 7:
                self.node(v)
        self.functions.append(f"{domain}:{name}")

    def node(self, span) -> None:
        op_type = domain = ""
        for number, wire, v in _fields(self.buf, *span):
            if wire != 2:
                continue
            if number == 4:
                op_type = _text(self.buf, v)
            elif number == 7:
                domain = _text(self.buf, v)
            elif number == 5:
                self.attribute(v)
        self.ops.add((domain, op_type))

    def attribute(self, span) -> None:
        for number, wire, v in _fields(self.buf, *span):
            if wire != 2:
                continue
            if number in (5, 10):
                self.tensor(v)
            elif number in (6, 11):
                self.graph(v)
            elif number in (22, 23):
                self.sparse(v)

    def sparse(self, span) -> None:
        for number, wire, v in _fields(self.buf, *span):
            if wire == 2 and number in (1, 2):
                self.tensor(v)

    def tensor(self, span) -> None:
        name, external = "", False
        for number, _w, v in _fields(self.buf, *span):
            if number == 8:
                name = _text(self.buf, v)
            elif number == 13 or (number == 14 and v == 1):  # external_data / EXTERNAL
                external = True
        if external:
            self.external.append(name or "<unnamed>")


def scan_model(data: bytes) -> dict:
    """What a serialised ``ModelProto`` uses, read straight from its bytes.

    Returns a dict with ``opset_imports`` (list of ``{"domain", "version"}``),
    ``op_domains`` and ``op_types`` (sorted lists), ``external_tensors`` (names
    of tensors stored outside the file), ``functions`` (model-local functions)
    and ``metadata`` (``metadata_props`` as a dict).  Raises ValueError or
    IndexError on bytes that are not a well-formed protobuf message.
    """
    scan = _Scan(data if isinstance(data, bytes) else bytes(data))
    scan.model()
    return {
        "opset_imports": [{"domain": d, "version": v} for d, v in scan.opsets],
        "op_domains": sorted({d for d, _ in scan.ops}),
        "op_types": sorted({t for _, t in scan.ops}),
        "external_tensors": scan.external,
        "functions": scan.functions,
        "metadata": scan.metadata,
    }


def check_model_bytes(data: bytes, name: str) -> dict:
    """Scan ``data`` and refuse what a device must not run; return the scan.

    Raises ModelError (naming ``name``) for bytes that do not parse as ONNX,
    for tensors with external data, and for operators, opsets or functions
    outside :data:`STANDARD_DOMAINS`.
    """
    try:
        scan = scan_model(data)
    except (ValueError, IndexError) as exc:
        raise ModelError(f"{name} is not a valid ONNX model ({exc}); rebuild it with 'edge graph build'") from None
    if not scan["opset_imports"]:
        raise ModelError(f"{name} is not a valid ONNX model (no opset imports); rebuild it with 'edge graph build'")
    if scan["external_tensors"]:
        shown = ", ".join(repr(t) for t in scan["external_tensors"][:5])
        raise ModelError(
            f"{name} keeps tensors as external data ({shown}); edge runs only self-contained "
            "models: rebuild it with 'edge graph build' (which embeds all weights)"
        )
    custom = sorted(
        {d for d in scan["op_domains"] if d not in STANDARD_DOMAINS}
        | {o["domain"] for o in scan["opset_imports"] if o["domain"] not in STANDARD_DOMAINS}
    )
    if custom or scan["functions"]:
        what = ", ".join(repr(d) for d in custom) or ", ".join(scan["functions"])
        raise ModelError(
            f"{name} uses custom operators or functions (domain {what}); edge runs only "
            "standard ONNX operators (domain '' / 'ai.onnx'): rebuild it with 'edge graph build'"
        )
    return scan


# ------------------------------------------------------------------ reading and writing


def sha256_bytes(data: bytes) -> str:
    """Hex sha256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def read_manifest(path) -> dict:
    """The manifest of model ``path``; ModelError when missing or malformed."""
    mpath = manifest_path(path)
    try:
        manifest = json.loads(mpath.read_text())
    except FileNotFoundError:
        raise ModelError(
            f"model {path} has no manifest {mpath.name}; models must be written by "
            "'edge graph build' (or edge.graphs.build.save_model)"
        ) from None
    except (OSError, ValueError) as exc:
        raise ModelError(f"manifest {mpath} is unreadable ({exc}); rebuild the model") from None
    if not isinstance(manifest, dict) or manifest.get("format") != MANIFEST_FORMAT:
        raise ModelError(f"manifest {mpath} is not an {MANIFEST_FORMAT} manifest; rebuild the model")
    return manifest


def read_verified(path) -> tuple[bytes, dict]:
    """Read model ``path`` and return ``(bytes, manifest)`` once it is proven intact and safe.

    Checks, in order: the manifest exists; the bytes' size and sha256 equal the
    manifest's; the protobuf scan finds no external data and no custom domain
    (:func:`check_model_bytes`).  Raises ModelError naming the file otherwise.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"model file {path} not found; build one with 'edge graph build'")
    manifest = read_manifest(path)
    data = path.read_bytes()
    digest = sha256_bytes(data)
    if manifest.get("size") != len(data) or manifest.get("sha256") != digest:
        raise ModelError(
            f"model {path} does not match its manifest {manifest_path(path).name}: sha256 "
            f"{digest[:16]}... ({len(data)} bytes), manifest says "
            f"{str(manifest.get('sha256'))[:16]}... ({manifest.get('size')} bytes); the file was "
            "changed or damaged: copy it again or rebuild it with 'edge graph build'"
        )
    check_model_bytes(data, str(path))
    return data, manifest


def _io(values) -> list[dict]:
    out = []
    for v in values:
        t = v.type.tensor_type
        dims = [d.dim_value if d.HasField("dim_value") else (d.dim_param or None) for d in t.shape.dim]
        out.append({"name": v.name, "dtype": _ELEM_TYPES.get(t.elem_type, str(t.elem_type)), "shape": dims})
    return out


def write_artifact(model, path) -> dict:
    """Write ``model`` (an ``onnx.ModelProto``) to ``path`` and its manifest beside it.

    The model is serialised once; those bytes are scanned with the device's
    own check (so a model the device would refuse is never written), hashed
    and written.  Both files are written atomically.  Returns the manifest.
    """
    path = Path(path)
    data = model.SerializeToString()
    scan = check_model_bytes(data, str(path))
    manifest = {
        "format": MANIFEST_FORMAT,
        "file": path.name,
        "sha256": sha256_bytes(data),
        "size": len(data),
        "inputs": _io(model.graph.input),
        "outputs": _io(model.graph.output),
        "ir_version": int(model.ir_version),
        "opset_imports": scan["opset_imports"],
        "op_domains": scan["op_domains"],
        "op_types": scan["op_types"],
        "external_data": "none",
        "metadata": scan["metadata"],
    }
    # the model first, then its manifest: a model whose manifest is stale fails its
    # sha256 check on loading, so an interrupted save is an error, never a wrong model
    write_bytes(path, data)
    write_bytes(manifest_path(path), json.dumps(manifest, indent=2, sort_keys=True).encode())
    return manifest
