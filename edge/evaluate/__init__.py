"""``edge evaluate``: the paper's comparison of descriptors and encodings, and more.

Stages (one module each, hloc-style: inputs and an output folder in, cached
results out, path returned):

- :mod:`edge.evaluate.protocol`: the protocol on plain arrays (splits, best
  match errors, bootstrap CDF, AUC);
- :mod:`edge.evaluate.placerec`: recall@k and PR-AUC for frame-correspondence
  datasets.
"""
