"""``edge evaluate``: the paper's comparison of descriptors and encodings, and more.

Stages (one module each, hloc-style: inputs and an output folder in, cached
results out, path returned), chained by :func:`edge.evaluate.pipeline.evaluate`:

- :mod:`~edge.evaluate.dataset`: the passes (synthetic world, folder, RSM);
- :mod:`~edge.evaluate.features`: descriptor samples and per-frame encodings,
  drawn and encoded as ``edge vocab train`` and the device's graphs do;
- :mod:`~edge.evaluate.vocabularies`: one k-means vocabulary per route,
  held-out pass, method and encoding (leave-one-journey-out);
- :mod:`~edge.evaluate.matching`: kernels (:mod:`~edge.evaluate.kernels`),
  best matches, the temporal filter (:mod:`~edge.evaluate.tracking`) and
  route identification, per query pass;
- :mod:`~edge.evaluate.summary`: pooled numbers per row -> ``results.json``;
- :mod:`~edge.evaluate.report` and :mod:`~edge.evaluate.figures`: the writer.

The protocol itself is plain NumPy in :mod:`~edge.evaluate.protocol`
(splits, bootstrap CDF, AUC) and :mod:`~edge.evaluate.placerec` (recall@k,
PR-AUC for :mod:`~edge.evaluate.sequences`, which reads the datasets' ground
truth with :mod:`~edge.evaluate.groundtruth`, adds the frame filter of
:mod:`~edge.evaluate.seqfilter` and the sequence matching of
:mod:`~edge.evaluate.seqslam`, and draws :mod:`~edge.evaluate.seqfigures`).
What is compared and at what scale: :mod:`~edge.evaluate.config`; what a run
will cost: :mod:`~edge.evaluate.plan`.  The stages run as tasks of
:mod:`edge.batch`.  Entry points: :mod:`~edge.evaluate.run`.
See ``docs/EVALUATION.md``.
"""
