"""A small helper to write ONNX graphs node by node with ``onnx.helper``.

Example::

    g = GraphBuilder("sf_gabor")
    x = g.input("frames", onnx.TensorProto.UINT8, [1, 117, 208, 3])
    f = g.op("Cast", [x], to=onnx.TensorProto.FLOAT)
    w = g.const(np.ones((8, 1, 9, 9), np.float32), "gabor")
    y = g.op("Conv", [f, w], pads=[4, 4, 4, 4])
    g.output(y, "descriptors", onnx.TensorProto.FLOAT, ["N", 136])
    model = g.model()

Names are made unique automatically; ``op`` returns the (first) output name,
or a list of names when ``outputs > 1``.
"""

from __future__ import annotations

import numpy as np

#: The opset every edge graph targets (onnxruntime >= 1.17 supports it).
OPSET = 17


class GraphBuilder:
    """Accumulates nodes, initialisers, inputs and outputs of one ONNX graph."""

    def __init__(self, name: str, opset: int = OPSET) -> None:
        self.name = name
        self.opset = opset
        self.nodes: list = []
        self.initializers: list = []
        self.inputs: list = []
        self.outputs: list = []
        self._count = 0

    def fresh(self, hint: str) -> str:
        """A unique tensor or node name starting with ``hint``."""
        self._count += 1
        return f"{hint}_{self._count}"

    def input(self, name: str, elem_type: int, shape: list) -> str:
        """Declare a graph input; ``shape`` items are ints or symbolic names."""
        from onnx import helper

        self.inputs.append(helper.make_tensor_value_info(name, elem_type, shape))
        return name

    def const(self, array, hint: str = "const") -> str:
        """Add ``array`` (NumPy, keeps its dtype) as an initialiser; return its name."""
        from onnx import numpy_helper

        name = self.fresh(hint)
        self.initializers.append(numpy_helper.from_array(np.asarray(array), name))
        return name

    def op(self, op_type: str, inputs: list[str], outputs: int = 1, name: str | None = None, **attrs):
        """Append a node ``op_type(inputs, **attrs)``; return its output name(s)."""
        from onnx import helper

        base = name or op_type.lower()
        outs = [self.fresh(base) for _ in range(outputs)]
        self.nodes.append(
            helper.make_node(op_type, inputs, outs, name=self.fresh(f"n_{base}"), **attrs)
        )
        return outs[0] if outputs == 1 else outs

    def output(self, tensor: str, name: str, elem_type: int, shape: list) -> str:
        """Expose ``tensor`` as graph output ``name`` (adds an Identity node)."""
        from onnx import helper

        self.nodes.append(helper.make_node("Identity", [tensor], [name], name=self.fresh("n_out")))
        self.outputs.append(helper.make_tensor_value_info(name, elem_type, shape))
        return name

    def model(self, metadata: dict[str, str] | None = None, doc: str = ""):
        """The checked ``onnx.ModelProto``, with ``metadata`` as string properties."""
        import onnx
        from onnx import helper

        graph = helper.make_graph(
            self.nodes, self.name, self.inputs, self.outputs, self.initializers, doc_string=doc
        )
        model = helper.make_model(
            graph,
            opset_imports=[helper.make_opsetid("", self.opset)],
            producer_name="edge",
        )
        model.ir_version = min(model.ir_version, 8)
        for key, value in (metadata or {}).items():
            entry = model.metadata_props.add()
            entry.key, entry.value = str(key), str(value)
        onnx.checker.check_model(model)
        return model
