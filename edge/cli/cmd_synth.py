"""``edge synth``: generate the synthetic corridor world and its passes."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = """\
Generate a synthetic building of corridors and passes walked through it,
deterministically from --seed, recorded through the same loop as a real
recording (synthetic camera, simulated surveyor's wheel, ground truth from the
wheel log).  Layout: OUT/site.json and OUT/passes/C<c>/C<c>_P<pp>.pass; the
first half of each corridor's passes are hand-held, the rest head-worn.

Scales: mini (default; 208x117, every 10th camera frame, about 1 frame per
0.5 m) and paper (208x117, every frame, about 60,000-90,000 frames).  --size
WxH renders at another resolution (e.g. 1280x720), --stride K keeps every
K-th camera frame.  Passes already complete in OUT are kept.
"""


def _int(name: str, text: str | None):
    from edge.errors import ConfigError

    if text is None:
        return None
    try:
        return int(text)
    except ValueError:
        raise ConfigError(f"--{name} {text!r}: expected an integer") from None


def parse_size(text: str | None):
    """``"1280x720"`` -> ``(1280, 720)``; ``None`` stays ``None``."""
    from edge.errors import ConfigError

    if text is None:
        return None
    w, sep, h = text.lower().partition("x")
    try:
        if not sep:
            raise ValueError
        return int(w), int(h)
    except ValueError:
        raise ConfigError(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 1280x720") from None


def parse_lengths(text: str | None):
    """``"20,31.5"`` -> ``[20.0, 31.5]``."""
    from edge.errors import ConfigError

    if text is None:
        return None
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise ConfigError(f"--lengths {text!r}: expected metres separated by commas, e.g. 20,31.5") from None


def register(subparsers) -> None:
    p = subparsers.add_parser("synth", help="generate the synthetic corridor world and its passes",
                              description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--corridors", default="6", metavar="N", help="number of corridors (default 6)")
    p.add_argument("--passes", default="10", metavar="N", help="passes per corridor (default 10)")
    p.add_argument("--seed", default="0", metavar="S", help="random seed (default 0)")
    p.add_argument("--scale", default="mini", metavar="mini|paper", help="mini (default) or paper")
    p.add_argument("--size", metavar="WxH", help="image size overriding the scale's, e.g. 1280x720")
    p.add_argument("--stride", metavar="K", help="keep every K-th camera frame (overrides the scale's)")
    p.add_argument("--lengths", metavar="M,M,...", help="corridor lengths in metres, one per corridor")
    p.add_argument("--jobs", metavar="N", help="worker processes (default: all cores)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace a site in DIR that was made with other parameters")
    p.add_argument("--preview", action="store_true",
                   help="also write DIR/preview_C1.png: two passes at the same positions")
    p.set_defaults(func=run)


def run(args) -> int:
    from edge.synth import generate, preview

    paths = generate(
        args.out, _int("corridors", args.corridors), _int("passes", args.passes),
        _int("seed", args.seed), args.scale, jobs=_int("jobs", args.jobs),
        size=parse_size(args.size), stride=_int("stride", args.stride),
        lengths=parse_lengths(args.lengths), overwrite=args.overwrite,
    )
    print(f"{len(paths)} passes in {args.out / 'passes'}; site description {args.out / 'site.json'}")
    if args.preview:
        print(f"preview: {preview(args.out)}")
    return 0
