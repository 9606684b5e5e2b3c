"""Does the tilt correction of preprocessing keep the feet on a level floor?

    python benchmarks/tilt_correction.py --set shared=DATA/mdm_dance,DATA/mdm_text --set held=HELD/clips

For every clip whose first-frame tilt exceeds ``--max-tilt-deg`` (the clips preprocessing corrects), three versions
are compared: the input, the whole sequence turned rigidly about frame 0's feet (what preprocessing did until
2026-12-17), and each pose turned about its own pelvis (``motion.preprocess``, the paper's "rotate the pelvis").
The measure is the spread (max - min) over the clip of the per-second lowest height of the ankle and toe joints: a
clip that walks on a level floor has a small spread whatever its height; a clip turned like a slope climbs.
Writes ``benchmarks/results/<--name>.json`` and prints a table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _report  # noqa: E402

FOOT_JOINTS = (7, 8, 10, 11)  # SMPL left/right ankle and toe


def floor_spread_m(joints: np.ndarray, fps: float) -> float:
    """Max - min over whole seconds of the lowest ankle/toe joint height (m) within each second."""
    feet = np.asarray(joints)[:, FOOT_JOINTS, 2].min(axis=1)
    sec = max(1, int(round(fps)))
    lows = [feet[i:i + sec].min() for i in range(0, len(feet) - sec + 1, sec)] or [feet.min()]
    return float(np.ptp(lows))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", action="append", required=True, metavar="NAME=PATH[,PATH...]",
                    help="a named set of motion files or directories (repeatable)")
    ap.add_argument("--max-tilt-deg", type=float, default=10.0, help="tilt above which clips are corrected (default 10)")
    ap.add_argument("--name", default="tilt_correction", help="results file benchmarks/results/NAME.json")
    args = ap.parse_args()

    from morph_warp.cli.common import expand_inputs
    from morph_warp.motion import quat
    from morph_warp.motion.preprocess import first_frame_tilt, preprocess, rotate_about
    from morph_warp.pipeline.refine import read_inputs

    rows, sets = [], []
    for item in args.set:
        name, _, paths = item.partition("=")
        clips = []
        for m in read_inputs(expand_inputs(paths.split(","))):
            tilt, feet, line = first_frame_tilt(m.joints)
            if tilt <= args.max_tilt_deg:
                continue
            rigid = rotate_about(m, quat.between(line, np.array([0.0, 0.0, 1.0])), feet)
            per_pose, _ = preprocess(m, args.max_tilt_deg)
            clips.append({"clip": m.name, "tilt_deg": tilt,
                          "travel_m": float(np.linalg.norm(m.joints[-1, 0, :2] - m.joints[0, 0, :2])),
                          "spread_cm": {k: 100.0 * floor_spread_m(v.joints, m.fps)
                                        for k, v in (("input", m), ("rigid", rigid), ("per_pose", per_pose))}})
        sets.append({"set": name, "paths": paths.split(","), "corrected_clips": clips})
        for c in clips:
            s = c["spread_cm"]
            rows.append([name, c["clip"][:40], round(c["tilt_deg"], 1), round(c["travel_m"], 2),
                         round(s["input"], 1), round(s["rigid"], 1), round(s["per_pose"], 1)])
    _report.print_table(["set", "clip", "tilt deg", "travel m", "spread cm: input", "rigid (old)", "per pose (now)"], rows)
    payload = {"benchmark": "tilt_correction", **_report.environment("cpu"),
               "settings": {"max_tilt_deg": args.max_tilt_deg, "foot_joints": list(FOOT_JOINTS)}, "sets": sets}
    print(f"wrote {_report.write_result(args.name, payload)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
