"""``edge record``: the capture daemon (camera + wheel into a pass)."""

from __future__ import annotations

from pathlib import Path

DESCRIPTION = """\
Record passes: open the configured camera and wheel encoder, write a pass
under the passes directory, and show a live status line (elapsed time,
frames, fps, drops, distance walked, speed, NTP state, disk left).  Stops on
SIGINT/SIGTERM (the pass is finalised cleanly), at the end of a file or
synthetic stream, after --seconds, or from the push button ([control]
button_pin) in headless use.  Under systemd (Type=notify) it reports READY
and feeds the watchdog.  Configuration: a TOML file (docs/CAPTURE.md); an
unknown key is an error.
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("record", help="record passes from the camera and wheel (the capture daemon)",
                              description=DESCRIPTION)
    p.add_argument("--config", "-c", type=Path, default=None,
                   help="TOML configuration (default: $EDGE_CONFIG, else /etc/edge/record.toml if it exists)")
    p.add_argument("--out", type=Path, default=None, help="passes directory (overrides [output] dir)")
    p.add_argument("--route", default=None,
                   help="route name (overrides [output] route); with --camera synthetic, C<n> walks "
                        "the synthetic world's corridor C<n>")
    p.add_argument("--camera", default=None, metavar="BACKEND",
                   help="camera backend: v4l2, file, picamera2, synthetic, mock (overrides [camera] backend)")
    p.add_argument("--source", default=None, metavar="PATH",
                   help="video file or image folder for --camera file (overrides [camera] path)")
    p.add_argument("--seconds", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--http", default=None, metavar="ADDR:PORT",
                   help="serve the live page (status, thumbnail, start/stop/mark) on ADDR:PORT, "
                        "with a token; passes then start from the page or the button (docs/SERVE.md; "
                        "overrides [http] address)")
    p.add_argument("--print-config", action="store_true",
                   help="print the resolved configuration (file + options + defaults) as JSON and exit")
    p.set_defaults(func=run)


def run(args) -> int:
    import os

    from edge.capture import config as config_mod
    from edge.capture.recorder import Recorder
    from edge.cli.options import check_number

    check_number("--seconds", args.seconds, advice="how long to record, e.g. --seconds 60")
    if args.route is not None:
        config_mod.check_name("--route", args.route, "name the corridor, e.g. --route C1")
    path = args.config or os.environ.get("EDGE_CONFIG") or None
    if path is None and Path("/etc/edge/record.toml").is_file():
        path = "/etc/edge/record.toml"
    cfg = config_mod.load(path)
    overrides = {}
    if args.out is not None:
        overrides.setdefault("output", {})["dir"] = str(args.out)
    if args.route is not None:
        overrides.setdefault("output", {})["route"] = args.route
    if args.camera is not None:
        overrides.setdefault("camera", {})["backend"] = args.camera
    if args.source is not None:
        overrides.setdefault("camera", {})["path"] = str(args.source)
    if args.seconds is not None:
        overrides.setdefault("control", {})["max_seconds"] = args.seconds
    if args.http is not None:
        overrides.setdefault("http", {})["address"] = args.http
    if overrides:
        cfg = config_mod.merge(cfg, overrides, source="command line")
    if args.print_config:
        import json

        print(json.dumps(config_mod.as_dict(cfg), indent=2))
        return 0
    if cfg.http.address:
        from edge.serve.run import record_page, waits_in_real_time

        with record_page(cfg.http.address, cfg.http.token or None) as panel:
            devices = waits_in_real_time(open_synthetic(cfg))
            passes = Recorder(cfg, devices=devices, panel=panel).run()
    else:
        passes = Recorder(cfg, devices=open_synthetic(cfg)).run()
    for p in passes:
        print(p)
    return 0


def open_synthetic(cfg):
    """The synthetic world's devices for ``[camera] backend = "synthetic"``, else ``None``.

    The capture layer never builds them itself (:mod:`edge.synth.devices`
    sits above it); for other backends the recorder opens the devices.
    """
    if cfg.camera.backend != "synthetic":
        return None
    from edge.synth.devices import synthetic_devices

    return synthetic_devices(cfg)
