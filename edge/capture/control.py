"""Starting and stopping passes: signals, a push button, and a status LED.

SIGINT and SIGTERM end the recording cleanly (the pass is finalised, never
cut mid-batch).  For headless field use a push button (to ground, with the
pull-up) toggles recording, and an LED shows the state: slow blink = ready,
on = recording, fast blink = error.  Both are gpiozero devices on the
configured pin factory (``MockFactory`` in tests: ``pin.drive_low()`` presses).
"""

from __future__ import annotations

import signal
import threading

from edge.errors import HardwareError


class Control:
    """Requests to toggle a pass (button) or to exit (signals), and the LED.

    Parameters
    ----------
    button_pin, led_pin : gpiozero pin names, or ``""`` for none.
    pin_factory : gpiozero pin factory (``None``: gpiozero's default).
    clock : for debouncing the button (presses within ``debounce_s`` of the last are ignored).
    """

    def __init__(self, button_pin: str = "", led_pin: str = "", pin_factory=None, clock=None,
                 debounce_s: float = 0.3) -> None:
        self.exit = threading.Event()
        self.toggle = threading.Event()
        self.signal_name: str | None = None
        self.clock = clock
        self.debounce_s = debounce_s
        self._last_press: float | None = None
        self._saved = {}
        self.button = self.led = None
        what = ""
        try:
            if button_pin:
                from gpiozero import Button

                what = f"the push button, [control] button_pin = {button_pin!r},"
                self.button = Button(button_pin, pull_up=True, bounce_time=None, pin_factory=pin_factory)
                self.button.when_pressed = self._pressed
            if led_pin:
                from gpiozero import LED

                what = f"the status LED, [control] led_pin = {led_pin!r},"
                self.led = LED(led_pin, pin_factory=pin_factory)
        except Exception as exc:  # gpiozero's PinInvalidPin, GPIOPinInUse, BadPinFactory, ...
            from edge.hardware.wheel_gpio import describe_gpio_error

            self.close()
            raise HardwareError(f"{what} could not be set up: {describe_gpio_error(exc)}; check "
                                "[control] in the configuration (a BCM number such as 27, a pin "
                                "no other device uses), the wiring and group gpio") from exc

    @property
    def has_button(self) -> bool:
        return self.button is not None

    def _pressed(self) -> None:
        now = self.clock.monotonic() if self.clock is not None else None
        if now is not None and self._last_press is not None and now - self._last_press < self.debounce_s:
            return
        self._last_press = now
        self.toggle.set()

    def _on_signal(self, signum, frame) -> None:
        self.signal_name = signal.Signals(signum).name
        self.exit.set()

    def install_signals(self) -> None:
        """SIGINT/SIGTERM set :attr:`exit` (main thread only; elsewhere a no-op)."""
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._saved[sig] = signal.signal(sig, self._on_signal)

    def restore_signals(self) -> None:
        for sig, handler in self._saved.items():
            signal.signal(sig, handler)
        self._saved.clear()

    def show(self, state: str) -> None:
        """LED: ``"ready"`` slow blink, ``"recording"`` on, ``"error"`` fast blink, ``"off"``."""
        led = self.led
        if led is None:
            return
        if state == "recording":
            led.on()
        elif state == "ready":
            led.blink(on_time=0.1, off_time=1.9)
        elif state == "error":
            led.blink(on_time=0.1, off_time=0.1)
        else:
            led.off()

    def close(self) -> None:
        self.restore_signals()
        for dev in (self.button, self.led):
            if dev is not None:
                dev.close()
        self.button = self.led = None
