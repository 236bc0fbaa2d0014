"""The JSON schema of the page's API, published at ``/api/schema``.

One document (JSON Schema draft 2020-12) with a definition per answer:
``state`` (``GET /api/state`` and every ``state`` event of ``GET /api/events``),
``control`` (``POST /api/control/<start|stop|mark>``), ``ask`` (``POST /api/ask``)
and ``error``.  The page reads only the fields named here; the browser tests
check the page's fields against this document, so the two cannot drift apart.
"""

from __future__ import annotations

NUM = {"type": ["number", "null"]}
INT = {"type": ["integer", "null"]}
STR = {"type": ["string", "null"]}
BOOL = {"type": ["boolean", "null"]}

SURVEYOR = {
    "type": "object",
    "description": "A recording (edge record): counters of the pass being recorded.",
    "properties": {
        "state": {"enum": ["starting", "waiting", "recording", "stopping"],
                  "description": "starting: devices opening; waiting: ready for Start"},
        "pass_name": STR,
        "elapsed_s": NUM,
        "frames": INT,
        "fps": NUM,
        "drops": INT,
        "distance_m": {**NUM, "description": "distance walked on the wheel, metres"},
        "speed_mps": {**NUM, "description": "walking speed on the wheel, m/s"},
        "ntp": {**STR, "description": "the clock's NTP state, e.g. 'NTP ok +-12 ms'"},
        "disk_free_bytes": INT,
        "marks": INT,
        "warnings": {"type": "array", "items": {"type": "string"}},
        "passes": INT,
    },
    "additionalProperties": False,
}

WEARER = {
    "type": "object",
    "description": "A localization (edge localize): where the wearer is and what was said.",
    "properties": {
        "frame": INT,
        "route": STR,
        "route_name": STR,
        "position_m": NUM,
        "route_length_m": NUM,
        "uncertainty_m": NUM,
        "converged": BOOL,
        "confidence": NUM,
        "certainty": {**STR, "description": "as said: 'within 2 metres', 'probably', 'not certain'"},
        "last_spoken": {
            "type": ["object", "null"],
            "properties": {"text": {"type": "string"}, "kind": {"type": "string"}, "t": {"type": "number"}},
            "required": ["text", "kind", "t"],
        },
        "faults": {"type": "array", "items": {"type": "string"}},
    },
    "additionalProperties": False,
}

SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "edge live page API",
    "$defs": {
        "state": {
            "type": "object",
            "properties": {
                "mode": {"enum": ["record", "localize"]},
                "version": {"type": "integer"},
                "thumbnail": {"type": "boolean", "description": "whether /api/thumbnail.jpg has a frame"},
                "surveyor": SURVEYOR,
                "wearer": WEARER,
            },
            "required": ["mode", "version", "thumbnail", "surveyor", "wearer"],
            "additionalProperties": False,
        },
        "control": {
            "type": "object",
            "properties": {"ok": {"type": "boolean"}, "action": {"enum": ["start", "stop", "mark"]},
                           "detail": {"type": "string"}},
            "required": ["ok", "action"],
            "additionalProperties": False,
        },
        "ask": {
            "type": "object",
            "properties": {"answer": {"enum": ["where", "repeat"]}, "text": STR, "route": STR,
                           "position_m": NUM},
            "required": ["answer", "text"],
            "additionalProperties": False,
        },
        "error": {
            "type": "object",
            "properties": {"error": {"type": "string"}},
            "required": ["error"],
            "additionalProperties": False,
        },
    },
    "endpoints": {
        "GET /": "the page",
        "GET /api/state": "#/$defs/state",
        "GET /api/events": "text/event-stream of 'state' events, each data a #/$defs/state",
        "GET /api/thumbnail.jpg": "the latest camera frame (404 before the first)",
        "GET /api/schema": "this document",
        "POST /api/control/start": "#/$defs/control",
        "POST /api/control/stop": "#/$defs/control",
        "POST /api/control/mark": "#/$defs/control",
        "POST /api/ask": "#/$defs/ask",
    },
    "authentication": "every request carries the token: ?token=... or 'Authorization: Bearer ...'",
}


def field_paths(section: str) -> list[str]:
    """``["surveyor.fps", ...]``: the fields of ``section`` the API may send."""
    props = SCHEMA["$defs"]["state"]["properties"][section]["properties"]
    return [f"{section}.{name}" for name in props]
