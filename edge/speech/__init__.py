"""What the wearer hears: a speech policy, a queue, earcons, and the audio around them.

- :mod:`edge.speech.messages` — message kinds, priorities and their words;
- :mod:`edge.speech.policy` — when a position, an "unsure" or a fault is said;
- :mod:`edge.speech.queue` — stale positions dropped, faults and answers first;
- :mod:`edge.speech.earcons` — short generated tones for found, lost and fault;
- :mod:`edge.speech.audio` — espeak-ng and the tone player as interruptible processes;
- :mod:`edge.speech.mute` — whether another audio stream plays (PulseAudio/PipeWire, a GPIO input);
- :mod:`edge.speech.button` — the push button that asks "where am I";
- :mod:`edge.speech.service` — all of it together for ``edge localize --speak``;
- :mod:`edge.speech.config` — the ``[speech]``, ``[earcons]``, ``[mute]`` and ``[button]`` TOML tables.

Standard library (plus gpiozero for the button and the mute input); no
module here imports a higher layer (estimates are read by duck typing).
"""
