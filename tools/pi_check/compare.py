"""Two replays of the same frames (:mod:`pi_check.frames`) side by side: host against a root."""

from __future__ import annotations

import json
from pathlib import Path


def load(folder: Path) -> tuple[dict, object]:
    import numpy as np

    return json.loads((folder / "replay.json").read_text()), np.load(folder / "encodings.npy")


def compare(host: Path, device: Path) -> dict:
    """Per frame: is the best match (pass, frame) the same, and its position; the encodings'
    largest absolute difference; the filtered positions' largest difference."""
    import numpy as np

    a, ea = load(host)
    b, eb = load(device)
    if a["frames"] != b["frames"] or ea.shape != eb.shape:
        return {"comparable": False,
                "why": f"host replayed {a['frames']} frames {ea.shape}, device {b['frames']} {eb.shape}"}
    frames = []
    for ra, rb in zip(a["rows"], b["rows"], strict=True):
        ba, bb = ra["best"], rb["best"]
        frames.append({
            "frame": ra["frame"],
            "same_best_match": (ba["pass_id"], ba["frame_idx"]) == (bb["pass_id"], bb["frame_idx"]),
            "same_position": ba["position_m"] == bb["position_m"],
            "same_top5": [(m["pass_id"], m["frame_idx"]) for m in ra["top5"]]
                         == [(m["pass_id"], m["frame_idx"]) for m in rb["top5"]],
            "host_best": f"{ba['pass_id']}#{ba['frame_idx']} at {ba['position_m']:.2f} m",
            "device_best": f"{bb['pass_id']}#{bb['frame_idx']} at {bb['position_m']:.2f} m",
            "score_diff": abs(ba["score"] - bb["score"]),
            "filtered_diff_m": abs(ra["filtered"]["position_m"] - rb["filtered"]["position_m"]),
            "same_filtered_route": ra["filtered"]["route"] == rb["filtered"]["route"],
        })
    diff = np.abs(ea.astype(np.float64) - eb.astype(np.float64))
    scale = float(np.abs(ea).max()) or 1.0
    descriptors = {}
    if (host / "descriptors.npy").exists() and (device / "descriptors.npy").exists():
        da, db = np.load(host / "descriptors.npy"), np.load(device / "descriptors.npy")
        if da.shape == db.shape:
            dd = np.abs(da.astype(np.float64) - db.astype(np.float64))
            descriptors = {"descriptor_frames": int(da.shape[0]),
                           "descriptors_max_abs_diff": float(dd.max()),
                           "descriptors_bitwise_identical": bool(np.array_equal(da, db))}
    return {
        "comparable": True,
        "frames": len(frames),
        "identical_best_matches": all(f["same_best_match"] and f["same_position"] for f in frames),
        "same_best_match_frames": sum(f["same_best_match"] for f in frames),
        "same_top5_frames": sum(f["same_top5"] for f in frames),
        "encodings_max_abs_diff": float(diff.max()),
        "encodings_max_abs_value": scale,
        "encodings_bitwise_identical_frames": int(np.sum(np.all(ea == eb, axis=1))),
        **descriptors,
        "best_score_max_diff": max(f["score_diff"] for f in frames),
        "filtered_position_max_diff_m": max(f["filtered_diff_m"] for f in frames),
        "host_seconds_per_frame": a["seconds_per_frame"],
        "device_seconds_per_frame": b["seconds_per_frame"],
        "host_versions": a["versions"],
        "device_versions": b["versions"],
        "per_frame": frames,
    }
