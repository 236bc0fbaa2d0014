"""One graph per method: descriptor graph + encoder stage, with self-describing metadata.

:func:`build_model` joins the descriptor graph of a method
(``edge.graphs.desc_<method>.build(**params)``: ``frames (WINDOW, 117, 208, 3)
uint8 -> descriptors (N, D) float32``) with an encoder stage of
:mod:`edge.graphs.encoders` (HA, VLAD, or ``"none"`` for a one-descriptor
method such as LW_COLOR) into one model ``frames -> encoding (E,) float32``,
and writes what the device needs to know into its ``metadata_props``:

==========================  ====================================================
``edge.format``             ``"edge-encoder/1"``
``edge.method``             descriptor method (``edge.descriptors.METHOD_NAMES``)
``edge.encoding``           ``"ha"``, ``"vlad"`` or ``"none"``
``edge.scoring``            ``"chi2"`` (HA), ``"hellinger"`` (VLAD), ``"euclidean"``
``edge.window``             frames per encoding (the centre one is encoded)
``edge.dim``                encoding length ``E`` (K, K*D or D)
``edge.descriptor_dim``     descriptor dimension ``D``
``edge.descriptors``        descriptors per frame ``N`` (or ``"dynamic"``)
``edge.words``              vocabulary size ``K`` (0 for ``"none"``)
``edge.params``             descriptor parameters, JSON
``edge.vocabulary``         the vocabulary's provenance (pass ids, route, seed...), JSON
``edge.count_zero``         whether zero-norm descriptors are counted
``edge.temporal_pad``       how a window is filled at a stream's ends:
                            ``"replicate"`` or ``"symmetric"`` (edge.descriptors.temporal)
``edge.input_shape``        JSON shape of input ``frames``
``edge.software_version``   edge version that built the model
``edge.ring``               ring models only: JSON ``{"span", "maps", "slots",
                            "channels"}`` (:mod:`edge.graphs.ring_build`)
==========================  ====================================================

A space-time method whose graph module has the two halves ``build_frame``
and ``build_window`` (ST_GABOR, ST_GAUSS, HOG3D) is built as a **ring
model** by default (``ring=True``): inputs ``frames (F, 117, 208, 3)``,
``ring`` and ``slots``, outputs ``channels`` and ``encoding``,
``edge.format`` = ``"edge-encoder/2"``, so a stream computes each frame's
channels once (:class:`edge.graphs.stream.StreamEncoder`).  Its encodings
equal the whole-window model's (``ring=False``, ``"edge-encoder/1"``) up to
float32 rounding; the two are different files with different sha256, so an
index records which one encoded it.

:func:`save_model` writes the ``.onnx`` and its sha256 manifest
(:mod:`edge.graphs.artifact`).  Building needs the ``onnx`` package.
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path

from edge.descriptors import canonical_method, temporal_pad_for
from edge.encodings import ENCODINGS, SCORING
from edge.errors import ConfigError, ModelError
from edge.graphs import ring_build
from edge.graphs.encoders import encoder_model

FORMAT = "edge-encoder/1"
#: The format of ring models (two halves in one graph, :mod:`edge.graphs.ring_build`).
RING_FORMAT = "edge-encoder/2"


def descriptor_graph(method: str, **params):
    """The descriptor graph ``edge.graphs.desc_<method>.build(**params)``.

    Raises ConfigError when the method has no graph module in this installation.
    """
    method = canonical_method(method)
    try:
        module = importlib.import_module(f"edge.graphs.desc_{method}")
    except ModuleNotFoundError as exc:
        if exc.name != f"edge.graphs.desc_{method}":
            raise
        raise ConfigError(
            f"descriptor method {method!r} has no ONNX graph in this edge installation "
            f"(edge/graphs/desc_{method}.py is missing)"
        ) from None
    try:
        return module.build(**params)
    except TypeError as exc:
        raise ConfigError(f"bad parameters {params} for the {method} descriptor graph: {exc}") from None


def _dims(value_info) -> list:
    return [d.dim_value if d.HasField("dim_value") else (d.dim_param or None)
            for d in value_info.type.tensor_type.shape.dim]


def _io_shapes(desc) -> tuple[list, list]:
    ins = {v.name: v for v in desc.graph.input}
    outs = {v.name: v for v in desc.graph.output}
    if "frames" not in ins or "descriptors" not in outs:
        raise ModelError(
            "a descriptor graph needs input 'frames' and output 'descriptors'; got inputs "
            f"{list(ins)} and outputs {list(outs)}"
        )
    return _dims(ins["frames"]), _dims(outs["descriptors"])


#: Descriptor parameters a model may set apart from its vocabulary's: the grid's spacing.
#: A sparser grid samples the same descriptors at fewer places, so the words still fit them
#: (fewer votes a frame: the fast path's cheaper encoding, docs/REALTIME.md).
GRID_SPACING = ("stride", "step")


def model_params(method: str, vocabulary_params: dict, params: dict | None) -> dict:
    """The descriptor parameters of a model over a vocabulary trained with ``vocabulary_params``.

    ``params`` (``None``: the vocabulary's own) may change the grid's spacing
    (:data:`GRID_SPACING`) and restate the vocabulary's values; any other
    difference is refused (the words were trained on other descriptors).
    """
    from edge.descriptors import PARAM_ALIASES, method_params

    own = dict(vocabulary_params)
    if params is None:
        return own
    defaults = method_params(method)
    # the grid's spacing by the method's own name for it (stride or step)
    asked = {**own, **{PARAM_ALIASES[k] if k in GRID_SPACING and k not in defaults else k: v
                       for k, v in dict(params).items()}}
    differ = sorted(k for k in set(own) | set(asked) if k not in GRID_SPACING
                    and {**defaults, **own}.get(k) != {**defaults, **asked}.get(k))
    if differ:
        raise ModelError(
            f"descriptor parameters {dict(params)} differ from the vocabulary's "
            f"{own or 'defaults'} in {', '.join(differ)}; only the grid's spacing "
            f"({' / '.join(GRID_SPACING)}) may differ: build with the vocabulary's parameters "
            "or retrain it"
        )
    return asked


def build_model(method: str, encoding: str, vocabulary=None, params: dict | None = None,
                count_zero: bool = False, descriptor=None, temporal_pad: str | None = None,
                ring: bool = True):
    """One ``onnx.ModelProto`` mapping ``frames (WINDOW, 117, 208, 3) uint8`` to ``encoding (E,)``.

    Parameters
    ----------
    method : descriptor method name.
    encoding : ``"ha"``, ``"vlad"`` or ``"none"`` (only for one-descriptor methods).
    vocabulary : an :class:`edge.vocab.Vocabulary` of this method (HA and VLAD).
    params : descriptor parameters; default the vocabulary's own; only the grid's
        spacing may differ from them (:func:`model_params`).
    count_zero : count zero-norm descriptors (see :mod:`edge.graphs.encoders`).
    descriptor : a descriptor ``ModelProto`` to use instead of
        ``edge.graphs.desc_<method>.build(**params)``.
    temporal_pad : ``"replicate"`` or ``"symmetric"``; default the method module's
        ``TEMPORAL_PAD`` (:func:`edge.descriptors.temporal_pad_for`).  Irrelevant for a
        window of one frame.
    ring : build a ring model when the method has one (module docstring); ignored
        with ``descriptor`` (a given whole-window graph).
    """
    from onnx import compose

    from edge import __version__

    method = canonical_method(method)
    pad = temporal_pad_for(method, temporal_pad)
    if encoding not in ENCODINGS:
        raise ConfigError(f"unknown encoding {encoding!r}; choose one of {', '.join(ENCODINGS)}")
    if encoding == "none" and vocabulary is not None:
        raise ConfigError("encoding 'none' takes no vocabulary; drop --vocab")
    if encoding != "none":
        if vocabulary is None:
            raise ConfigError(f"encoding {encoding!r} needs a vocabulary (--vocab FILE); the "
                              "fast HA model takes --cells FILE from 'edge vocab cells' instead")
        if canonical_method(vocabulary.method) != method:
            raise ModelError(
                f"the vocabulary was trained on {vocabulary.method} descriptors, not {method}; "
                f"train one with 'edge vocab train --method {method}'"
            )
        params = model_params(method, vocabulary.params, params)
    params = dict(params or {})
    desc = descriptor if descriptor is not None else descriptor_graph(method, **params)
    in_shape, out_shape = _io_shapes(desc)
    if len(in_shape) != 4 or not isinstance(in_shape[0], int):
        raise ModelError(f"the {method} descriptor graph's input 'frames' has shape {in_shape}, "
                         "expected (WINDOW, 117, 208, 3)")
    window, n_desc, dim = in_shape[0], out_shape[0], out_shape[1]
    if not isinstance(dim, int):
        raise ModelError(f"the {method} descriptor graph's output has no fixed dimension: {out_shape}")
    if encoding == "none" and n_desc != 1:
        raise ConfigError(
            f"encoding 'none' needs one descriptor per frame, but {method} gives {n_desc}; "
            "use --encoding ha or vlad"
        )
    if vocabulary is not None and vocabulary.dim != dim:
        raise ModelError(f"vocabulary words are {vocabulary.dim}-d but {method} descriptors are {dim}-d")
    opset = next((o.version for o in desc.opset_import if o.domain in ("", "ai.onnx")), 17)
    enc = encoder_model(encoding, None if vocabulary is None else vocabulary.words, dim=dim,
                        count_zero=count_zero, opset=opset)
    enc.ir_version = desc.ir_version
    enc = compose.add_prefix(enc, "enc/", rename_inputs=False, rename_outputs=False)
    if opset < 16:
        raise ModelError(f"the {method} descriptor graph uses opset {opset}; edge encoders need >= 16")
    halves = ring_build.parts(method, **params) if ring and descriptor is None else None
    if halves is not None:
        model, ring_info = ring_build.ring_model(*halves, enc)
        in_shape = _dims(model.graph.input[0])
        in_shape[0] = ring_info["span"]
    else:
        model = compose.merge_models(desc, enc, io_map=[("descriptors", "descriptors")])
    e = int(enc.graph.output[0].type.tensor_type.shape.dim[0].dim_value)
    meta = {
        "edge.format": FORMAT if halves is None else RING_FORMAT,
        "edge.method": method,
        "edge.encoding": encoding,
        "edge.scoring": SCORING[encoding],
        "edge.window": str(window),
        "edge.dim": str(e),
        "edge.descriptor_dim": str(dim),
        "edge.descriptors": str(n_desc) if isinstance(n_desc, int) else "dynamic",
        "edge.words": str(0 if vocabulary is None else vocabulary.k),
        "edge.params": json.dumps(params, sort_keys=True),
        "edge.vocabulary": json.dumps(None if vocabulary is None else vocabulary.provenance(),
                                      sort_keys=True),
        "edge.count_zero": "true" if count_zero else "false",
        "edge.temporal_pad": pad,
        "edge.input_shape": json.dumps(in_shape),
        "edge.software_version": __version__,
    }
    if halves is not None:
        meta["edge.ring"] = ring_build.ring_meta(ring_info)
    return finish_model(model, meta, f"edge_{method}_{encoding}",
                        f"edge {method} descriptors with {encoding} encoding "
                        f"({SCORING[encoding]} scoring)")


def finish_model(model, meta: dict[str, str], name: str, doc: str):
    """Give ``model`` exactly the metadata ``meta``, its graph ``name`` and ``doc``; check it."""
    import onnx

    del model.metadata_props[:]
    for key, value in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    model.graph.name = name
    model.producer_name = "edge"
    model.doc_string = doc
    onnx.checker.check_model(model)
    return model


def save_model(model, path) -> dict:
    """Write ``model`` to ``path`` (``.onnx``) and its manifest ``path.json``; return the manifest."""
    from edge.graphs.artifact import write_artifact

    return write_artifact(model, Path(path))
