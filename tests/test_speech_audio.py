"""Earcons, espeak-ng writing WAV files, and the PulseAudio/PipeWire mute."""

from __future__ import annotations

import time
import wave

import pytest

from edge.speech import config as speech_config
from edge.speech.audio import Speaker, espeak_command, find_espeak
from edge.speech.earcons import SHAPES, samples, write_earcons
from edge.speech.messages import Message
from edge.speech.mute import GpioMute, PulseMute, other_streams
from edge.speech.service import SpeechService

needs_espeak = pytest.mark.skipif(find_espeak() is None, reason="espeak-ng is not installed")


def test_earcons_are_short_distinct_wavs(tmp_path):
    paths = write_earcons(0.3, tmp_path)
    lengths = {}
    for name, path in paths.items():
        with wave.open(str(path)) as w:
            assert (w.getnchannels(), w.getsampwidth(), w.getframerate()) == (1, 2, 22050)
            lengths[name] = w.getnframes() / w.getframerate()
    assert set(lengths) == set(SHAPES) and all(0.1 < s < 0.5 for s in lengths.values())
    assert max(abs(v) for v in samples("fault", 0.3)) <= 0.3 * 32767
    assert samples("found") != samples("lost")


def test_command():
    assert espeak_command("corridor 3, 21 metres", voice="en-gb", words_per_minute=150,
                          wav="/tmp/x.wav", executable="espeak-ng") == [
        "espeak-ng", "-v", "en-gb", "-s", "150", "-w", "/tmp/x.wav", "--", "corridor 3, 21 metres"]


def first_sound_s(path) -> float:
    with wave.open(str(path)) as w:
        raw, rate = w.readframes(w.getnframes()), w.getframerate()
    import array

    pcm = array.array("h", raw)
    first = next(i for i, v in enumerate(pcm) if abs(v) > 500)
    return first / rate


@needs_espeak
def test_espeak_writes_each_message_as_a_wav(tmp_path):
    speaker = Speaker(find_espeak(), wav_dir=tmp_path)
    svc = SpeechService(speech_config.VoiceConfig(), speaker)
    for text in ("corridor 3, 21 metres", "camera stopped"):
        svc.queue.push(Message("fault", text, time.monotonic()))
        svc.pump()
        deadline = time.monotonic() + 20
        while speaker.busy() and time.monotonic() < deadline:
            time.sleep(0.02)
    assert len(speaker.wavs) == 2
    for path in speaker.wavs:
        with wave.open(str(path)) as w:
            seconds = w.getnframes() / w.getframerate()
        assert 0.5 < seconds < 5.0
        assert 0.0 <= first_sound_s(path) < 0.3   # speech starts at once, no long lead-in


@needs_espeak
def test_a_fault_cuts_a_real_espeak_process():
    speaker = Speaker(find_espeak())
    speaker.start(Message("position", "corridor 1, " + "twenty one metres " * 20, 0.0))
    assert speaker.busy()
    speaker.start(Message("fault", "camera stopped", 0.1))   # the first one is killed
    assert speaker.playing.text == "camera stopped"
    speaker.stop()
    assert not speaker.busy()


PACTL = """\
Sink Input #41
	Driver: protocol-native.c
	Corked: no
	Properties:
		application.name = "espeak-ng"
		application.process.binary = "espeak-ng"
Sink Input #42
	Corked: no
	Properties:
		application.name = "Phone call"
		application.process.binary = "baresip"
Sink Input #43
	Corked: yes
	Properties:
		application.process.binary = "mpv"
"""


def test_other_streams_leave_out_our_own_and_paused_ones():
    assert [s["binary"] for s in other_streams(PACTL)] == ["baresip"]
    assert other_streams("") == []


def test_pulse_mute_is_polled_not_asked_every_frame():
    calls, now = [], [0.0]

    class Done:
        returncode, stdout = 0, PACTL

    mute = PulseMute("pactl", poll_s=1.0, clock=lambda: now[0], run=lambda cmd: calls.append(cmd) or Done())
    assert mute.muted() and mute.muted()
    now[0] = 1.5
    assert mute.muted()
    assert len(calls) == 2 and calls[0] == ["pactl", "list", "sink-inputs"]


def test_gpio_mute_input_on_mock_pins():
    from gpiozero.pins.mock import MockFactory

    factory = MockFactory()
    mute = GpioMute("GPIO23", active_low=True, pin_factory=factory)
    assert not mute.muted()
    factory.pin(23).drive_low()
    assert mute.muted()
    mute.close()
