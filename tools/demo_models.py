"""The demos' vocabulary and HA model (``make replay``, ``make grow``), made once and reused.

Both are kept in the demo's work folder and redone only when they no longer
fit: the vocabulary when it was trained on other passes or has another size,
the model when it holds other words than the vocabulary.
"""

from __future__ import annotations

import json
from pathlib import Path

from edge.descriptors import WEARABLE_METHOD

#: How the demos sample a vocabulary's descriptors (mini worlds: about 130 frames a pass).
FRAMES_PER_PASS = 130
DESCRIPTORS_PER_FRAME = 100


def current_vocabulary(path: Path, train: list[Path], k: int, seed: int,
                       method: str = WEARABLE_METHOD):
    """``(vocabulary, trained)``: the one at ``path`` when it was trained on ``train`` with
    ``k`` words of ``method`` (default the wearable's, :data:`edge.descriptors.WEARABLE_METHOD`),
    else a new one trained and saved there (``trained`` True)."""
    from edge.vocab import Vocabulary, train_vocabulary

    ids = sorted(p.stem for p in train)
    vocab = Vocabulary.load(path) if path.exists() else None
    if (vocab is not None and sorted(vocab.trained_on or []) == ids and vocab.k == k
            and vocab.method == method):
        return vocab, False
    vocab = train_vocabulary(train, method, k=k, seed=seed, frames_per_pass=FRAMES_PER_PASS,
                             descriptors_per_frame=DESCRIPTORS_PER_FRAME, engine="graph")
    vocab.save(path)
    return vocab, True


def current_model(model: Path, vocab, method: str | None = None) -> bool:
    """Build ``method`` (default the vocabulary's) + HA of ``vocab`` at ``model`` unless the
    one there holds its words; True when it was (re)built, so what was encoded with the old
    one must go."""
    from edge.graphs.build import build_model, save_model

    manifest = model.with_name(model.name + ".json")
    current = None
    if manifest.exists():
        meta = json.loads(manifest.read_text()).get("metadata", {})
        current = json.loads(meta.get("edge.vocabulary", "null"))
    if current is not None and current.get("words_sha256") == vocab.words_sha256():
        return False
    save_model(build_model(method or vocab.method, "ha", vocab), model)
    return True
