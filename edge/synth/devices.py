"""The synthetic backend of ``edge record``: a pass of the synthetic world as recording devices.

``[camera] backend = "synthetic"`` records pass ``P01`` of corridor
``C<n>`` of the world that ``edge synth`` generates (corridor from
:func:`edge.capture.config.synthetic_corridor`: ``[synthetic] corridor``, or
the route's ``C<n>``), built by :func:`edge.synth.site.pass_setup` with the
same seed rule as :func:`edge.synth.site.record_pass`: the same layout,
walk, conditions, clock and sensor noise.  With the same settings
(``seed``, ``length_m``, ``width``, ``height``, ``stride``, profile
``handheld``) its frames and true positions are byte for byte those of
``edge synth``'s ``C<n>_P01``; so is its wheel log when ``[synthetic]
wheel_scale_error`` is that pass's (``pass_setup(...).scale_error``; the
default 0 is a perfectly calibrated wheel).

The difference is the wheel's path: here the simulated wheel drives
gpiozero mock pins edge by edge (:class:`~edge.hardware.gpio_mock.QuadratureDriver`)
and the real GPIO decoder (``[wheel] backend = "gpio"``, ``pin_factory =
"mock"``) counts them, so the whole capture path records the pass.

``edge record`` hands these devices to :class:`edge.capture.recorder.Recorder`
(``devices=``); :mod:`edge.capture` itself never imports the synthetic world.
"""

from __future__ import annotations

from edge.capture.config import RecordConfig, synthetic_corridor
from edge.capture.devices import Devices, make_wheel
from edge.errors import ConfigError, HardwareError
from edge.hardware.clock import ManualClock
from edge.hardware.gpio_mock import ClockedMockFactory, QuadratureDriver
from edge.routes import pass_name, route_name
from edge.synth.camera import SyntheticCamera
from edge.synth.site import pass_setup, synthetic_meta
from edge.synth.wheel import METRES_PER_TICK, SimulatedWheel

#: The pass of the world's corridor that ``edge record`` walks (0-based: ``P01``).
PASS_INDEX = 0


def synthetic_devices(cfg: RecordConfig, pin_factory=None) -> Devices:
    """The camera, GPIO wheel and clock of ``cfg``'s synthetic pass (built, not yet opened).

    ``pin_factory`` : gpiozero mock pin factory on the pass's clock (default:
    a new :class:`~edge.hardware.gpio_mock.ClockedMockFactory`).
    ``Devices.simulation`` is the :class:`~edge.hardware.gpio_mock.QuadratureDriver`
    the recorder starts; the camera's ``true_positions`` go into the pass.
    """
    s = cfg.synthetic
    if cfg.wheel.backend != "gpio" or cfg.wheel.pin_factory not in ("", "mock"):
        raise ConfigError("[camera] backend = 'synthetic' drives mock GPIO pins: set [wheel] "
                          "backend = 'gpio' and pin_factory = 'mock'")
    corridor = synthetic_corridor(cfg)
    su = pass_setup(corridor - 1, s.length_m, PASS_INDEX, s.profile, s.seed)
    traj = su.trajectory
    clock = ManualClock(start=su.t0, wall_offset=su.wall0 - su.t0)
    sim = SimulatedWheel(traj.t, traj.z, clock, su.t0, s.wheel_scale_error)
    camera = SyntheticCamera(su.scene, traj, su.profile, clock, s.width, s.height, su.fps, su.captures,
                             s.stride, su.rng, t0=su.t0)
    factory = pin_factory if pin_factory is not None else ClockedMockFactory(clock)
    wheel = make_wheel(cfg, clock, factory)
    # the simulated encoder idles at 00; a pulled-up input would read 11 until driven
    pa, pb = (_mock_pin(factory, key, getattr(cfg.wheel, key)) for key in ("pin_a", "pin_b"))
    wheel.pull = "down"
    times, states = sim.quadrature()
    driver = QuadratureDriver(clock, pa, pb, times, states)
    meta = {"camera_backend": "synthetic", "synthetic": {
        **synthetic_meta(su, s.seed, s.wheel_scale_error), "corridor": corridor,
        "world_pass": pass_name(corridor, PASS_INDEX + 1), "world_route": route_name(corridor),
        "length_m": su.spec.length}}
    return Devices(clock, camera, wheel, None, METRES_PER_TICK, meta, simulation=driver)


def _mock_pin(factory, key: str, name: str):
    """The mock pin ``name`` of ``[wheel] key``; HardwareError naming both when gpiozero refuses it."""
    from edge.hardware.wheel_gpio import describe_gpio_error

    try:
        return factory.pin(name)
    except Exception as exc:  # gpiozero's PinInvalidPin and friends
        raise HardwareError(f"[wheel] {key} = {name!r}: the simulated wheel cannot drive this pin "
                            f"({describe_gpio_error(exc)}); give a BCM number such as 17") from exc
