"""edge: on-device appearance-based indoor localization.

An implementation, for Raspberry Pi-class devices, of the system of
Rivera-Rubio, Alexiou and Bharath, "Appearance-based indoor localization:
a comparison of patch descriptor performance", Pattern Recognition Letters
(2015): record ground-truthed passes along corridors, encode frames with
dense patch descriptors (ONNX graphs run by onnxruntime), and localize a
query frame against a local SQLite index of earlier passes.
"""

__version__ = "0.1.0"
