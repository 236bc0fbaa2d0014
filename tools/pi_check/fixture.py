"""The host's (x86) side of the replay comparison: a small synthetic world, model and index.

The same pieces as ``make replay`` (``tools/replay_demo.py``), cut down for
emulation, where an encoding costs about 150 times what it does natively:
the mini world's first corridor walked :data:`PASSES` times, an SF_GABOR
vocabulary of :data:`K` words trained on every pass but the held-out one,
its HA encoder graph and an index of the training passes.  Built with the
workstation extras (``.[build]``) into ``work/pi-check/host`` and reused by
later runs while the world's parameters and the vocabulary are unchanged.
The SF_GABOR descriptor graph alone (``descriptors.onnx``) goes with them, so
the comparison also sees the descriptors' floats before the HA stage turns
them into word counts.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

ROUTE = "C1"
PASSES = 5
HELD_OUT = "C1_P03"
K = 256
SEED = 0


@dataclass(frozen=True)
class Fixture:
    """The files a replay needs: the held-out pass, the model (with its manifest) and the index."""

    pass_path: Path
    model: Path
    index: Path
    descriptors: Path
    trained_on: list[str]

    def files(self) -> list[Path]:
        return [self.model, self.model.with_name(self.model.name + ".json"), self.index,
                self.descriptors]


def build(work: Path) -> Fixture:
    """Make (or reuse) the world, the vocabulary, the model and the index under ``work``."""
    from edge.graphs.build import build_model, save_model
    from edge.index.build import index_passes
    from edge.synth import generate
    from edge.vocab import Vocabulary, train_vocabulary

    work.mkdir(parents=True, exist_ok=True)
    paths = generate(work / "world", corridors=1, passes=PASSES, seed=SEED, scale="mini", jobs=2,
                     overwrite=True, show_progress=False)
    passes = sorted(p for p in paths if p.parent.name == ROUTE)
    held = next(p for p in passes if p.stem == HELD_OUT)
    train = [p for p in passes if p != held]
    ids = sorted(p.stem for p in train)
    vocab_path, model, index = work / f"vocab_sf_gabor_k{K}.npz", work / "model.onnx", work / "site.sqlite"
    world = json.loads((work / "world" / "site.json").read_text()).get("params")
    stamp = work / "fixture.json"
    want = {"world": world, "k": K, "trained_on": ids}
    if not stamp.exists() or json.loads(stamp.read_text()) != want:
        for stale in (vocab_path, model, model.with_name(model.name + ".json"), index):
            stale.unlink(missing_ok=True)
    if not vocab_path.exists():
        vocab = train_vocabulary(train, "sf_gabor", k=K, seed=SEED, frames_per_pass=130,
                                 descriptors_per_frame=100, engine="graph", show_progress=False)
        vocab.save(vocab_path)
    vocab = Vocabulary.load(vocab_path)
    if not model.exists():
        save_model(build_model("sf_gabor", "ha", vocab), model)
        index.unlink(missing_ok=True)
    index_passes(index, train, model, show_progress=False)
    descriptors = work / "descriptors.onnx"
    if not descriptors.exists():
        import onnx

        from edge.graphs import desc_sf_gabor

        onnx.save(desc_sf_gabor.build(), str(descriptors))
    stamp.write_text(json.dumps(want) + "\n")
    return Fixture(held, model, index, descriptors, ids)
