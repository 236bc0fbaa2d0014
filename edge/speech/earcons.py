"""Short generated tones ("earcons") that say found, lost and fault before the words.

Nothing is shipped: the tones are computed (16-bit mono PCM, 22,050 Hz)
and written as WAV files to a private temporary folder when speech starts.

- ``found``: two rising tones, 660 then 880 Hz, 90 ms each;
- ``lost``: two falling tones, 880 then 523 Hz, 90 ms each;
- ``fault``: three short low tones at 330 Hz, 70 ms each with 50 ms gaps —
  unlike both, so a broken device never sounds like a lost position.
"""

from __future__ import annotations

import io
import math
import struct
import tempfile
import wave
from pathlib import Path

RATE = 22050

#: Each earcon as ``(frequency Hz or 0 for a gap, seconds)`` segments.
SHAPES = {
    "found": ((660.0, 0.09), (880.0, 0.09)),
    "lost": ((880.0, 0.09), (523.0, 0.09)),
    "fault": ((330.0, 0.07), (0.0, 0.05), (330.0, 0.07), (0.0, 0.05), (330.0, 0.07)),
}


def samples(name: str, volume: float = 0.3, rate: int = RATE) -> list[int]:
    """The earcon's 16-bit samples; each tone fades in and out over 5 ms (no clicks)."""
    out: list[int] = []
    fade = int(0.005 * rate)
    for freq, seconds in SHAPES[name]:
        n = int(seconds * rate)
        for i in range(n):
            if freq == 0.0:
                out.append(0)
                continue
            env = min(1.0, i / fade, (n - 1 - i) / fade) if fade else 1.0
            out.append(int(32767 * volume * env * math.sin(2 * math.pi * freq * i / rate)))
    return out


def wav_bytes(name: str, volume: float = 0.3, rate: int = RATE) -> bytes:
    """The earcon as a whole WAV file."""
    pcm = samples(name, volume, rate)
    buf = io.BytesIO()
    with wave.open(buf, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(struct.pack(f"<{len(pcm)}h", *pcm))
    return buf.getvalue()


def write_earcons(volume: float = 0.3, folder: str | Path | None = None) -> dict[str, Path]:
    """Every earcon written as ``<folder>/<name>.wav`` (default: a new private temporary folder)."""
    folder = Path(folder) if folder is not None else Path(tempfile.mkdtemp(prefix="edge-earcons-"))
    paths = {}
    for name in SHAPES:
        path = folder / f"{name}.wav"
        path.write_bytes(wav_bytes(name, volume))
        paths[name] = path
    return paths
