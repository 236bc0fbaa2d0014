"""``edge wheel``: calibrate the surveyor's wheel and watch its count."""

from __future__ import annotations

from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("wheel", help="calibrate the wheel encoder, watch its ticks",
                              description="The surveyor's wheel configured in [wheel].")
    sub = p.add_subparsers(dest="wheel_command", metavar="COMMAND", required=True)
    c = sub.add_parser(
        "calibrate", help="walk a known distance; store metres per tick",
        description="Roll the wheel along a measured straight line of --distance metres.  "
        "Press Enter at the end (or give --seconds for a timed walk).  The metres per tick "
        "are stored in the calibration file that edge record reads.")
    c.add_argument("--distance", type=float, required=True, help="the walked distance, metres")
    c.add_argument("--config", "-c", type=Path, default=None, help="TOML configuration (as edge record)")
    c.add_argument("--store", type=Path, default=None,
                   help="calibration file (default: [wheel] calibration, else beside the passes)")
    c.add_argument("--seconds", type=float, default=None, help="count for this long instead of waiting for Enter")
    c.set_defaults(func=run_calibrate)
    w = sub.add_parser("watch", help="print the tick count as it changes",
                       description="Print each wheel edge (monotonic time, cumulative ticks) until Ctrl-C "
                       "or --seconds; for checking the wiring and direction.")
    w.add_argument("--config", "-c", type=Path, default=None, help="TOML configuration (as edge record)")
    w.add_argument("--seconds", type=float, default=None, help="stop after this many seconds")
    w.set_defaults(func=run_watch)


def _setup(args):
    import os

    from edge.capture import config as config_mod
    from edge.capture.devices import make_wheel
    from edge.hardware.clock import SystemClock

    path = args.config or os.environ.get("EDGE_CONFIG") or None
    if path is None and Path("/etc/edge/record.toml").is_file():
        path = "/etc/edge/record.toml"
    cfg = config_mod.load(path)
    if cfg.wheel.backend == "none":
        from edge.errors import ConfigError

        raise ConfigError("[wheel] backend = 'none': there is no wheel to use; set gpio, evdev or serial")
    clock = SystemClock()
    return cfg, clock, make_wheel(cfg, clock)


def run_calibrate(args) -> int:
    import sys

    from edge.capture.calibrate import calibrate, write
    from edge.cli.options import check_number

    check_number("--distance", args.distance, advice="the walked distance in metres, e.g. --distance 10")
    check_number("--seconds", args.seconds, advice="how long to count, e.g. --seconds 30")
    cfg, clock, wheel = _setup(args)

    def wait():
        if args.seconds is not None:
            print(f"edge: counting for {args.seconds:g} s: walk {args.distance:g} m now", file=sys.stderr)
            clock.sleep(args.seconds)
        else:
            input(f"edge: walk {args.distance:g} m with the wheel, then press Enter: ")

    cal = calibrate(wheel, args.distance, wait, backend=cfg.wheel.backend)
    path = write(cal, args.store or cfg.calibration_path())
    print(f"{cal.metres_per_tick:.6g} metres per tick ({cal.ticks} ticks over {cal.distance_m:g} m); stored in {path}")
    return 0


def run_watch(args) -> int:
    from edge.cli.options import check_number

    check_number("--seconds", args.seconds, advice="how long to watch, e.g. --seconds 30")
    _, clock, wheel = _setup(args)
    end = None if args.seconds is None else clock.monotonic() + args.seconds
    with wheel:
        while end is None or clock.monotonic() < end:
            for e in wheel.poll():
                print(f"{e.t_mono:.6f} {e.ticks}", flush=True)
            clock.sleep(0.05)
    return 0
