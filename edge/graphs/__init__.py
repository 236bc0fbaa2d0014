"""ONNX graphs: descriptor and encoder stages built with ``onnx``, run by onnxruntime.

Building (this package except :mod:`edge.graphs.runtime`) needs the ``onnx``
package, a workstation extra; running needs only onnxruntime.

Each descriptor has a graph module ``edge/graphs/desc_<name>.py`` defining
``build(**params) -> onnx.ModelProto`` with input ``frames``
``(WINDOW, 117, 208, 3) uint8`` and output ``descriptors`` ``(N, DIM) float32``.
The space-time methods' modules also define ``build_frame`` and ``build_window``,
the two halves of a ring model (:mod:`edge.graphs.ring_build`).
"""
