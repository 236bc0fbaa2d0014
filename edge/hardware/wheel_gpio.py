"""A quadrature wheel encoder on two GPIO pins, through gpiozero pin callbacks.

Each pin's ``when_changed`` callback receives the factory's tick of the edge
(with the lgpio factory, the kernel's edge time) and the new level; the
edges go through :class:`~edge.hardware.quadrature.QuadratureDecoder` (x4,
signed, bounce and impossible-transition rejection).  Ticks are mapped onto
the recording clock by one offset sampled at :meth:`GpioWheel.start`:
``t_mono = t0_mono + factory.ticks_diff(ticks, t0_ticks)``.

The pin factory is gpiozero's: pass ``pin_factory=`` (e.g. a
:class:`~edge.hardware.gpio_mock.ClockedMockFactory` in tests and the
synthetic world), or leave it ``None`` for gpiozero's default (lgpio on a Pi,
or ``GPIOZERO_PIN_FACTORY``).
"""

from __future__ import annotations

import threading

from edge.errors import HardwareError
from edge.hardware.base import WheelEdge, WheelEncoder
from edge.hardware.clock import Clock, SystemClock
from edge.hardware.quadrature import QuadratureDecoder


def default_pin_factory():
    """gpiozero's default pin factory, as ``Device.pin_factory`` would pick it."""
    import warnings

    from gpiozero import Device

    if Device.pin_factory is None:
        try:
            with warnings.catch_warnings():  # gpiozero warns per factory it falls back from
                warnings.simplefilter("ignore")
                Device.pin_factory = Device._default_pin_factory()
        except Exception as exc:  # gpiozero raises BadPinFactory and friends
            raise HardwareError(
                f"no GPIO pin factory could be loaded ({exc}); on a Raspberry Pi install "
                "python3-lgpio, or set [wheel] pin_factory = \"mock\" to run without GPIO"
            ) from exc
    return Device.pin_factory


def describe_gpio_error(exc: BaseException) -> str:
    """gpiozero's error as a short phrase: its class name (PinInvalidPin, ...) and its text."""
    text = str(exc).strip()
    name = type(exc).__name__
    if isinstance(exc, HardwareError):
        return text
    return f"{name}: {text}" if text else name


class GpioWheel(WheelEncoder):
    """Wheel encoder on GPIO pins ``pin_a`` and ``pin_b`` (gpiozero pin names, e.g. 17 or "GPIO17").

    Parameters
    ----------
    pin_a, pin_b : the encoder's channels.
    pin_factory : a gpiozero pin factory; ``None`` for gpiozero's default.
    clock : the recording clock (monotonic seconds).
    glitch_s : bounce window, seconds (see :mod:`edge.hardware.quadrature`).
    pull : ``"up"``, ``"down"`` or ``"floating"`` (open-collector encoders want "up").
    metres_per_tick : calibration, metres per edge.
    """

    def __init__(
        self,
        pin_a,
        pin_b,
        *,
        pin_factory=None,
        clock: Clock | None = None,
        glitch_s: float = 200e-6,
        pull: str = "up",
        metres_per_tick: float | None = None,
    ) -> None:
        self.pin_a, self.pin_b = pin_a, pin_b
        self.pin_factory = pin_factory
        self.clock = clock if clock is not None else SystemClock()
        self.glitch_s = glitch_s
        self.pull = pull
        self.metres_per_tick = metres_per_tick
        self._lock = threading.Lock()
        self._edges: list[WheelEdge] = []
        self._pins = None
        self.decoder: QuadratureDecoder | None = None

    def start(self) -> None:
        if self._pins is not None:
            return
        factory = self.pin_factory if self.pin_factory is not None else default_pin_factory()
        pins = []
        for channel, key, name in (("A", "pin_a", self.pin_a), ("B", "pin_b", self.pin_b)):
            try:
                pin = factory.pin(name)
                if pins and pin is pins[0]:
                    raise HardwareError(f"it is the same pin as channel A ({self.pin_a!r})")
                pin.function = "input"
                pin.pull = self.pull
                pin.edges = "both"
                pins.append(pin)
            except Exception as exc:  # gpiozero's PinInvalidPin, PinInUse, PinFixedPull, ...
                for opened in pins:
                    opened.close()
                raise HardwareError(
                    f"wheel encoder channel {channel}, [wheel] {key} = {name!r}, could not be "
                    f"opened: {describe_gpio_error(exc)}; check [wheel] {key} in the configuration "
                    "(a BCM number such as 17 or a name such as \"GPIO17\"), the wiring, and "
                    "that the user is in group gpio"
                ) from exc
        self._factory = factory
        self._t0 = (factory.ticks(), self.clock.monotonic())
        initial = (2 if pins[0].state else 0) | (1 if pins[1].state else 0)
        self.decoder = QuadratureDecoder(initial=initial, glitch_s=self.glitch_s)
        self._pins = pins
        # gpiozero holds callbacks weakly: bound methods of self stay alive with self
        pins[0].when_changed = self._on_edge_a
        pins[1].when_changed = self._on_edge_b

    def _to_mono(self, ticks) -> float:
        t0_ticks, t0_mono = self._t0
        return t0_mono + self._factory.ticks_diff(ticks, t0_ticks)

    def _on_edge_a(self, ticks, state) -> None:
        self._on_edge(0, ticks, state)

    def _on_edge_b(self, ticks, state) -> None:
        self._on_edge(1, ticks, state)

    def _on_edge(self, channel: int, ticks, state) -> None:
        t = self._to_mono(ticks)
        with self._lock:
            for te, count in self.decoder.channel_edge(t, channel, int(bool(state))):
                self._edges.append(WheelEdge(te, count))

    def poll(self) -> list[WheelEdge]:
        if self.decoder is None:
            return []
        now = self.clock.monotonic()
        with self._lock:
            for te, count in self.decoder.flush(now):
                self._edges.append(WheelEdge(te, count))
            out, self._edges = self._edges, []
        return out

    def stop(self) -> None:
        pins, self._pins = self._pins, None
        if pins is None:
            return
        for pin in pins:
            pin.when_changed = None
            pin.close()
        with self._lock:
            for te, count in self.decoder.flush(None):
                self._edges.append(WheelEdge(te, count))

    @property
    def ticks(self) -> int:
        return self.decoder.ticks if self.decoder is not None else 0

    def counters(self) -> dict:
        """Decoder statistics: edges, bounces, errors (impossible transitions), repeats."""
        d = self.decoder
        if d is None:
            return {"edges": 0, "bounces": 0, "errors": 0, "repeats": 0}
        return {"edges": d.edges, "bounces": d.bounces, "errors": d.errors, "repeats": d.repeats}
