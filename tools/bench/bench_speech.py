"""Latency of what the wearer gets: a frame's capture to its estimate on the socket, and to
the start of its spoken message.

A small synthetic corridor (one route, three passes of 15 m; a vocabulary of
64 SF_GABOR words trained on two passes, indexed, the third held out) is
replayed through the live loop (:func:`edge.localize.live.run_live`) in real
time at 10 frames a second, four times over, each frame stamped with
``time.monotonic()`` as it is "captured".  Measured:

1. **socket**: a client of :class:`~edge.localize.broadcast.EstimateServer`
   reads each frame's JSON line; latency = its arrival - the frame's capture time;
2. **speech**: :class:`edge.speech.service.SpeechService` (policy every 3 m,
   no least gap, so a walk of 15 m gives several messages) with espeak-ng
   writing to standard output; latency = the first audio bytes' arrival +
   the first non-silent sample's offset in the stream (sample count / rate)
   - the frame's capture time; each utterance is also kept as a WAV file;
3. **answer**: "where am I" asked (as the button does) every 3.1 s; latency
   = the answer's first non-silent sample - the moment of asking.

Median and 95th percentile in milliseconds.  espeak-ng shares the machine's
cores with the localizer, as it does on the device.
"""

from __future__ import annotations

import array
import json
import shutil
import socket
import statistics
import subprocess
import threading
import time
import wave
from pathlib import Path

FPS = 10.0
REPEATS = 4            # the held-out pass, walked this many times
ASK_EVERY_S = 3.1      # longer than an answer takes to say, so answers do not queue behind answers
SILENCE = 500          # |sample| above this is sound (16-bit)


def _site(work: Path):
    from edge.graphs.build import build_model, save_model
    from edge.index import index_passes
    from edge.synth import generate
    from edge.vocab import train_vocabulary

    passes = generate(work / "world", corridors=1, passes=3, seed=0, scale="mini", lengths=[15.0])
    index, model = work / "site.sqlite", work / "sf_gabor_ha64.onnx"
    if not index.exists():
        vocab = train_vocabulary(passes[:2], "sf_gabor", 64, frames_per_pass=40, descriptors_per_frame=100)
        save_model(build_model("sf_gabor", "ha", vocab), model)
        index_passes(index, passes[:2], model, show_progress=False)
    return index, model, passes[2]


class StreamedEspeak:
    """espeak-ng writing to a pipe instead of ``-w FILE``: when its first audio arrives, and where
    in the stream the first sound is.  Looks like a ``Popen`` to the Speaker."""

    def __init__(self, cmd: list[str], log: list) -> None:
        i = cmd.index("-w")
        self.wav = Path(cmd[i + 1])
        self.text = cmd[-1]
        self.t_spawn = time.monotonic()
        self.proc = subprocess.Popen(cmd[:i] + ["--stdout"] + cmd[i + 2:], stdout=subprocess.PIPE,
                                     stdin=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.log = log
        self.done = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        first, data = None, b""
        while chunk := self.proc.stdout.read1(65536):
            if first is None:
                first = time.monotonic()
            data += chunk
        self.proc.wait()
        if not data:            # cut before it began (a message pre-empted it)
            self.done.set()
            return
        self.wav.write_bytes(data)
        try:
            with wave.open(str(self.wav)) as w:
                rate, pcm = w.getframerate(), array.array("h", w.readframes(w.getnframes()))
        except (EOFError, wave.Error):
            self.done.set()
            return
        onset = next((i for i, v in enumerate(pcm) if abs(v) > SILENCE), None)
        if first is not None and onset is not None:
            self.log.append((self.text, self.t_spawn, first + onset / rate))
        self.done.set()

    def poll(self):
        return 0 if self.done.is_set() else None

    def kill(self) -> None:
        self.proc.kill()

    def wait(self, timeout=None):
        self.done.wait(timeout)
        return 0


def _percentiles(values_s: list[float]) -> str:
    if not values_s:
        return "   (none)"
    ms = sorted(v * 1000 for v in values_s)
    p95 = ms[min(len(ms) - 1, int(round(0.95 * (len(ms) - 1))))]
    return f"{statistics.median(ms):8.1f} {p95:8.1f} {len(ms):5d}"


def run(work: Path) -> None:
    from edge.localize.broadcast import EstimateServer
    from edge.localize.live import run_live
    from edge.localize.pipeline import Localizer
    from edge.localize.sources import open_source
    from edge.speech import config as speech_config
    from edge.speech.audio import Speaker, find_espeak
    from edge.speech.service import SpeechService

    work.mkdir(parents=True, exist_ok=True)
    espeak = find_espeak()
    index, model, query = _site(work)
    frames = list(open_source(str(query)))

    def paced():
        start = time.monotonic()
        for k in range(REPEATS * len(frames)):
            t = start + k / FPS
            time.sleep(max(0.0, t - time.monotonic()))
            yield time.monotonic(), frames[k % len(frames)][1]

    sock_dir = work / "sock"
    shutil.rmtree(sock_dir, ignore_errors=True)
    sock_dir.mkdir()
    arrivals: dict[int, float] = {}
    captured: dict[int, float] = {}
    spoken: list = []
    wavs = work / "wav"
    shutil.rmtree(wavs, ignore_errors=True)
    wavs.mkdir()
    service = None
    if espeak:
        cfg = speech_config.from_dict({"speech": {"every_m": 3.0, "hysteresis_m": 0.5, "min_gap_s": 0.0,
                                                  "route_confirm_s": 0.5}})
        speaker = Speaker(espeak, cfg.speech.voice, cfg.speech.words_per_minute, wav_dir=wavs,
                          spawn=lambda cmd: StreamedEspeak(cmd, spoken))
        service = SpeechService(cfg, speaker, {"C1": "corridor 1"}).start(tick_s=0.02)
    asks: list[tuple[float, str]] = []
    stop_asking = threading.Event()

    def asker():
        while not stop_asking.wait(ASK_EVERY_S):
            t = time.monotonic()
            message = service.ask()
            asks.append((t, message.text))

    with EstimateServer(sock_dir / "loc.sock") as server:
        client = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        client.connect(str(server.path))

        def reader():
            buf = b""
            while chunk := client.recv(65536):
                now = time.monotonic()
                buf += chunk
                while b"\n" in buf:
                    raw, buf = buf.split(b"\n", 1)
                    obj = json.loads(raw)
                    if "frame" in obj:
                        arrivals[obj["frame"]] = now
                        captured[obj["frame"]] = obj["t_mono"]

        threading.Thread(target=reader, daemon=True).start()
        localizer = Localizer.from_index(index, model)
        if service is not None:
            threading.Thread(target=asker, daemon=True).start()
        t0 = time.perf_counter()
        n = run_live(paced(), localizer, server=server, announcer=service)
        wall = time.perf_counter() - t0
        stop_asking.set()
        time.sleep(0.3)
        client.close()
    if service is not None:
        service.close(wait_s=10)

    socket_lat = [arrivals[f] - captured[f] for f in arrivals]
    by_text_frame = {}
    for said in (service.said if service else []):
        by_text_frame.setdefault(said.text, []).append(said)
    speech_lat, answer_lat = [], []
    ask_times = {t for t, _ in asks}
    for text, t_spawn, t_sound in spoken:
        said = min((s for s in by_text_frame.get(text, []) if s.t <= t_spawn + 1e-3),
                   key=lambda s: t_spawn - s.t, default=None)
        if said is None:
            continue
        if said.kind == "answer":
            asked = max((t for t in ask_times if t <= said.t + 1e-3), default=None)
            if asked is not None:
                answer_lat.append(t_sound - asked)
        elif said.t_frame is not None:
            speech_lat.append(t_sound - said.t_frame)
    import os

    print(f"{n} frames at {FPS:g} fps in {wall:.1f} s; load average {os.getloadavg()[0]:.1f}; "
          f"espeak-ng: {espeak or 'not installed'}; {len(spoken)} utterances ({wavs})")
    print(f"{'latency (ms)':38s} {'median':>8s} {'p95':>8s} {'n':>5s}")
    print(f"{'capture -> estimate on the socket':38s} {_percentiles(socket_lat)}")
    print(f"{'capture -> first sound of its message':38s} {_percentiles(speech_lat)}")
    print(f"{'ask -> first sound of the answer':38s} {_percentiles(answer_lat)}")
