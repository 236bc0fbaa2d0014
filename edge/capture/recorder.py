"""The capture daemon behind ``edge record``.

:class:`Recorder` opens the configured devices, checks the clock and the
disk, tells systemd it is ready, and records passes through
:func:`edge.capture.loop.record` into ``<passes dir>/<name>.pass``:

- without a button: one pass, from start until SIGINT/SIGTERM, the camera's
  end of stream, ``[control] max_seconds`` or a refusing check;
- with a button: waits, records while toggled on, waits again, until a signal.

While recording it prints a status line (elapsed, frames, fps, drops,
distance, speed, NTP, disk) every ``status_interval_s``, feeds the systemd
watchdog, logs warnings as ``warning`` events in the pass, and restarts a
failed camera up to ``[camera] restarts`` times.  Every pass is finalised
(ground truth computed) even when it ends by an error; the error is then
raised, so the exit status tells systemd to restart.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from edge.capture.checks import Monitor
from edge.capture.config import RecordConfig
from edge.capture.control import Control
from edge.capture.devices import Devices, open_devices, pin_factory_for
from edge.capture.loop import RecordingStatus, record
from edge.capture.sdnotify import Notifier
from edge.capture.status import Speedometer, status_line
from edge.capture.truth import save_true_positions
from edge.errors import ConfigError, EdgeError, HardwareError, PassError
from edge.hardware.base import Camera, WheelEdge, WheelEncoder
from edge.hardware.clock import StepDetector
from edge.routes import NAME_MAX, check_name


class _Since(Camera):
    """The camera, skipping frames captured before ``t0`` (left in the queue while idle)."""

    def __init__(self, camera: Camera, t0: float) -> None:
        self.camera, self.t0 = camera, t0

    def open(self):
        return self.camera.open()

    def read(self):
        while True:
            frame = self.camera.read()
            if frame is None or frame.t_mono >= self.t0:
                return frame

    def close(self) -> None:
        self.camera.close()

    @property
    def dropped(self) -> int:
        return self.camera.dropped


class _Relative(WheelEncoder):
    """The wheel with ticks counted from the start of the pass."""

    def __init__(self, wheel: WheelEncoder, base: int, speed: Speedometer) -> None:
        self.wheel, self.base, self.speed = wheel, base, speed

    def start(self) -> None:
        pass

    def stop(self) -> None:
        pass

    def poll(self) -> list[WheelEdge]:
        out = [WheelEdge(e.t_mono, e.ticks - self.base) for e in self.wheel.poll()]
        for e in out:
            self.speed.add(e.t_mono, e.ticks)
        return out


@dataclass
class _PassRun:
    """What one pass's stages share while it is recorded.

    ``path`` the pass directory; ``mpt`` metres per tick (``None``: no wheel);
    ``start`` monotonic s at its start; ``tty`` whether status lines redraw
    one terminal line; ``wheel`` the wheel counted from the pass's start;
    ``next_status`` monotonic s of the next status line; ``prints`` status
    lines so far; ``stop`` why it was stopped (``None``: not stopped).
    """

    path: Path
    mpt: float | None
    start: float
    tty: bool
    speed: Speedometer = field(default_factory=Speedometer)
    status: RecordingStatus = field(default_factory=RecordingStatus)
    wheel: WheelEncoder | None = None
    next_status: float | None = None
    prints: int = 0
    stop: str | None = None


def read_calibration(path: Path) -> float | None:
    """``metres_per_tick`` from a calibration file written by ``edge wheel calibrate``."""
    import tomllib

    if not path.is_file():
        return None
    try:
        data = tomllib.loads(path.read_text())
        value = float(data["metres_per_tick"])
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"wheel calibration {path} is unreadable ({exc}); run "
                          "'edge wheel calibrate --distance 10' again") from exc
    if not value > 0:
        raise ConfigError(f"wheel calibration {path}: metres_per_tick = {value} must be > 0")
    return value


class Recorder:
    """Records passes as ``cfg`` says.

    Parameters
    ----------
    cfg : the validated configuration.
    clock : recording clock (default: the system's; the synthetic camera brings its own).
    pin_factory : gpiozero pin factory for the wheel, button and LED (default from ``cfg``).
    environ : environment for ``NOTIFY_SOCKET`` / ``WATCHDOG_USEC`` (default ``os.environ``).
    out : where status lines go (default stderr).
    devices : prebuilt :class:`~edge.capture.devices.Devices` (default from ``cfg``).
    disk_free : ``(path) -> free bytes`` (default: ``shutil.disk_usage``).
    panel : the page's side (:class:`edge.serve.panels.RecordingPanel`): it is shown every
        status and frame, starts and stops passes through the control channel as the
        button does (so the recorder waits for a start), and its marks become ``mark`` events.
    """

    def __init__(self, cfg: RecordConfig, *, clock=None, pin_factory=None, environ=None, out=None,
                 devices: Devices | None = None, disk_free=None, panel=None) -> None:
        self.cfg = cfg
        self.panel = panel
        self._disk_free = disk_free
        self.devices = devices if devices is not None else open_devices(cfg, clock, pin_factory)
        self.clock = self.devices.clock
        factory = pin_factory
        if factory is None and (cfg.control.button_pin or cfg.control.led_pin):
            # the button and LED share the wheel's pins' factory unless told otherwise
            wheel_factory = getattr(self.devices.wheel, "pin_factory", None)
            if cfg.control.pin_factory or wheel_factory is None:
                factory = pin_factory_for(cfg.control.pin_factory, self.clock)
            else:
                factory = wheel_factory
        self._control_factory = factory
        self.out = out if out is not None else sys.stderr
        self.notifier = Notifier(environ, self.clock)
        self.passes: list[Path] = []
        self.statuses: list[RecordingStatus] = []
        self.warnings: list[str] = []

    # -- helpers ---------------------------------------------------------------
    def _say(self, text: str) -> None:
        print(f"edge: {text}", file=self.out, flush=True)

    def _metres_per_tick(self) -> float | None:
        if self.devices.metres_per_tick:
            return self.devices.metres_per_tick
        if self.cfg.wheel.backend == "none":
            return None
        value = read_calibration(self.cfg.calibration_path())
        if value is None:
            raise ConfigError(
                f"the wheel is not calibrated: no [wheel] metres_per_tick and no calibration file "
                f"{self.cfg.calibration_path()}; run 'edge wheel calibrate --distance 10' or set "
                "[wheel] metres_per_tick"
            )
        return value

    def _pass_path(self) -> Path:
        o = self.cfg.output
        stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime(self.clock.wall()))
        base = o.name.format(route=o.route, time=stamp, n=len(self.passes) + 1)
        root = self.cfg.passes_dir()
        check_name("[output] name", base, "set [output] name to e.g. '{route}_{time}'",
                   max_length=2 * NAME_MAX)
        path = root / f"{base}.pass"
        if path.parent != root:  # pragma: no cover - check_name refuses separators
            raise ConfigError(f"pass {path} would be written outside the passes directory {root}")
        k = 2
        while path.exists():
            path = root / f"{base}-{k}.pass"
            k += 1
        return path

    # -- running ---------------------------------------------------------------
    def run(self) -> list[Path]:
        """Record until done (see the module docstring); returns the passes written."""
        d, cfg = self.devices, self.cfg
        mpt = self._metres_per_tick()
        try:
            self.cfg.passes_dir().mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise PassError(f"passes directory {self.cfg.passes_dir()} cannot be created ({exc.strerror}); "
                            "set [output] dir or --out to a writable place") from exc
        monitor = Monitor(cfg.checks, self.clock, cfg.passes_dir(), **(
            {"disk_free": self._disk_free} if self._disk_free is not None else {}))
        for f in monitor.preflight():
            self.warnings.append(f.message)
            self._say(f"warning: {f.message}")
        control = Control(cfg.control.button_pin, cfg.control.led_pin, self._control_factory, self.clock)
        control.install_signals()
        if self.panel is not None:
            self.panel.attach(control)
        try:
            info = d.camera.open()
            d.wheel.start()
            if d.imu is not None:
                d.imu.start()
            if d.simulation is not None:
                d.simulation.start()
            self.info = info
            if control.has_button or self.panel is not None:
                self.notifier.ready("ready: press the button to record")
                self._say("ready: press the button to start a pass")
                while not control.exit.is_set():
                    control.show("ready")
                    if not self._wait_toggle(control):
                        break
                    self._record_one(info, mpt, monitor, control)
            else:
                self.notifier.ready("recording")
                self._record_one(info, mpt, monitor, control)
        except EdgeError:
            control.show("error")
            raise
        finally:
            self.notifier.stopping()
            for closer in (d.camera.close, d.wheel.stop, getattr(d.imu, "stop", None)):
                if closer is not None:
                    try:
                        closer()
                    except Exception:
                        pass
            control.close()
            self.notifier.close()
        return self.passes

    def _wait_toggle(self, control: Control) -> bool:
        while not control.exit.is_set():
            if control.toggle.is_set():
                control.toggle.clear()
                return True
            self.notifier.feed()
            self.clock.sleep(0.05)
        return False

    def _meta(self, info, mpt) -> dict:
        o = self.cfg.output
        return {
            "site": o.site, "route": o.route, "device_profile": o.device_profile,
            "width": info.width, "height": info.height, "fps": info.fps,
            "intrinsics": info.intrinsics, "metres_per_tick": mpt,
            "ntp_start": self.clock.ntp().as_dict(), "camera": {"backend": info.backend, **info.extra},
            "wheel_backend": self.cfg.wheel.backend, **self.devices.meta,
        }

    def _record_one(self, info, mpt, monitor: Monitor, control: Control) -> Path:
        """Record one pass into a new directory (``_pass_path``); returns its path.

        Stages: begin (state, status line, LED), record through the loop
        with camera restarts, finish the pass's meta (and a simulation's
        true positions), report.  ``mpt`` is metres per wheel tick (``None``:
        no wheel).  Raises HardwareError after finalising the pass when the
        camera failed for good or a check stopped it.
        """
        from edge.passes import PassWriter

        run = self._begin(mpt, monitor, control)
        with PassWriter(run.path, self._meta(info, mpt), jpeg_quality=self.cfg.output.jpeg_quality,
                        durable=self.cfg.output.durable) as writer:
            writer.add_wheel(self.clock.monotonic(), 0)  # the zero reading anchors the route origin
            failure = self._record_loop(run, writer, monitor, control)
            if run.tty:
                print(file=self.out)
            ended = self._finish(run, writer, monitor, failure)
        return self._report(run, control, monitor, ended, failure)

    def _begin(self, mpt, monitor: Monitor, control: Control) -> _PassRun:
        """The state of a pass about to be recorded; starts the monitor, lights the LED, says so."""
        run = _PassRun(path=self._pass_path(), mpt=mpt, start=self.clock.monotonic(),
                       tty=hasattr(self.out, "isatty") and self.out.isatty())
        run.wheel = _Relative(self.devices.wheel, self.devices.wheel.ticks, run.speed)
        monitor.start()
        control.show("recording")
        if self.panel is not None:
            self.panel.started(run.path.name)
        self._say(f"recording {run.path}")
        return run

    def _record_loop(self, run: _PassRun, writer, monitor: Monitor, control: Control):
        """Record through :func:`~edge.capture.loop.record` until it ends; reopen a failed camera.

        Each HardwareError of the camera is a ``camera_error`` event (and a
        commit); up to ``[camera] restarts`` reopenings follow, each a
        ``camera_restart`` event.  Returns the error that ended the pass, or
        ``None`` when it ended normally (stream end, signal, button, check).
        """
        d, cfg = self.devices, self.cfg
        on_status = self._on_status(run, writer, monitor)
        should_stop = self._should_stop(run, monitor, control)
        steps = StepDetector(cfg.clock.step_threshold_s)
        # while waiting for the button the camera's queue held old frames: skip them
        waited = control.has_button or self.panel is not None
        camera = _Since(d.camera, run.start) if waited else d.camera
        restarts = cfg.camera.restarts
        while True:
            try:
                record(camera, run.wheel, writer, self.clock, should_stop, on_status, imu=d.imu,
                       step_detector=steps, stall_s=cfg.checks.stall_s, status=run.status,
                       on_frame=self.panel.frame if self.panel is not None else None)
                return None
            except HardwareError as exc:
                writer.add_event(self.clock.monotonic(), "camera_error", str(exc))
                writer.commit()
                if restarts <= 0:
                    return exc
                restarts -= 1
                self._say(f"warning: {exc}; reopening the camera ({restarts} restarts left)")
                try:
                    d.camera.close()
                    d.camera.open()
                    writer.add_event(self.clock.monotonic(), "camera_restart", "")
                except HardwareError as again:
                    return again

    def _on_status(self, run: _PassRun, writer, monitor: Monitor):
        """The loop's per-frame callback: feeds the monitor; every ``status_interval_s`` s of the
        recording clock logs warnings as events and shows the status line (systemd, terminal, journal)."""
        interval = self.cfg.control.status_interval_s
        mpt = run.mpt

        def on_status(st: RecordingStatus) -> None:
            monitor.frame(st.last_t_mono)
            now = self.clock.monotonic()
            if self.panel is not None:
                for label in self.panel.take_marks():
                    writer.add_event(now, "mark", {"label": label})
            if run.next_status is not None and now < run.next_status:
                return
            run.next_status = now + interval
            for f in monitor.update(st.last_edge_t_mono):
                writer.add_event(now, "warning" if f.active else "warning_cleared",
                                 {"check": f.check, "mode": f.mode, "message": f.message})
                if f.active:
                    self.warnings.append(f.message)
                    self._say(f"warning: {f.message}")
            line = status_line(
                elapsed=now - run.start, frames=st.frames, fps=monitor.fps(), drops=st.dropped,
                distance_m=st.ticks * mpt if mpt else None, speed=run.speed.speed(now, mpt),
                ntp=self.clock.ntp().describe(), free_bytes=monitor.disk_free(self.cfg.passes_dir()),
                warnings=[f.check for f in monitor.active.values()])
            self.notifier.status(line)
            if self.panel is not None:
                self.panel.status(
                    elapsed_s=now - run.start, frames=st.frames, fps=monitor.fps(), drops=st.dropped,
                    distance_m=st.ticks * mpt if mpt else None, speed_mps=run.speed.speed(now, mpt),
                    ntp=self.clock.ntp().describe(), disk_free_bytes=monitor.disk_free(self.cfg.passes_dir()),
                    warnings=[f.message for f in monitor.active.values()])
            if run.tty:
                print("\r" + line + "\x1b[K", end="", file=self.out, flush=True)
            elif run.prints % 10 == 0:
                print(line, file=self.out, flush=True)
            run.prints += 1

        return on_status

    def _should_stop(self, run: _PassRun, monitor: Monitor, control: Control):
        """The loop's stop test (polled per frame; feeds the watchdog): sets ``run.stop`` to why."""
        max_seconds = self.cfg.control.max_seconds

        def should_stop() -> bool:
            self.notifier.feed()
            if control.exit.is_set():
                run.stop = f"signal {control.signal_name}" if control.signal_name else "exit"
            elif control.toggle.is_set():
                control.toggle.clear()
                run.stop = "button"
            elif monitor.stop_reason is not None:
                run.stop = "check"
            elif max_seconds and self.clock.monotonic() - run.start >= max_seconds:
                run.stop = "max_seconds"
            return run.stop is not None

        return should_stop

    def _finish(self, run: _PassRun, writer, monitor: Monitor, failure) -> str:
        """The pass's closing meta (and a simulated camera's true positions); returns ``ended_by``."""
        d, status = self.devices, run.status
        ended = "camera_failure" if failure else (run.stop or "end_of_stream")
        counters = getattr(d.wheel, "counters", None)
        writer.update_meta(
            ntp_end=self.clock.ntp().as_dict(), ended_by=ended, frames_dropped=status.dropped,
            clock_steps=status.clock_steps, camera_stalls=status.stalls,
            wheel_counters=counters() if counters else None,
            stopped_by_check=monitor.stop_reason)
        true = getattr(d.camera, "true_positions", None)
        if true is not None:
            save_true_positions(run.path, writer, true)
        return ended

    def _report(self, run: _PassRun, control: Control, monitor: Monitor, ended: str, failure) -> Path:
        """Keep and announce the finished pass; raise HardwareError if it ended by a failure or a check."""
        path, status, mpt = run.path, run.status, run.mpt
        self.passes.append(path)
        self.statuses.append(status)
        control.show("ready" if control.has_button else "off")
        if self.panel is not None:
            self.panel.ended(len(self.passes))
        distance = f", {status.ticks * mpt:.2f} m" if mpt else ""
        self._say(f"wrote {path}: {status.frames} frames{distance} (ended by {ended})")
        if failure is not None:
            raise HardwareError(f"{failure} (the pass {path} keeps its {status.frames} frames)")
        if monitor.stop_reason is not None:
            raise HardwareError(f"stopped: {monitor.stop_reason} (the pass {path} is complete)")
        return path
