"""Does a trained policy carry over to a stiffer floor contact, or to a raised floor plane? ``refine`` of named sets of
clips with the policy's env config changed to each ``--contact TIMECONST:SUBSTEPS`` and each ``--floor HEIGHT``,
each ``--solimp DMIN,DMAX,WIDTH`` and each ``--toe-gains SCALE``, side by side.

    python benchmarks/contact_probe.py --checkpoint assets/default_policy.pt --set walks=WALKS/clips \
        --set shared=DATA/mdm_dance,DATA/mdm_text --contact 0.02:2 0.0167:2 0.0125:3 0.0083:4 --device cpu
    python benchmarks/contact_probe.py --checkpoint assets/default_policy.pt --set shared=DATA/mdm_dance,DATA/mdm_text \
        --contact 0.0125:3 --floor 0.0025 0.004 0.0055 --device cpu

Each contact sets ``EnvConfig.contact_timeconst_s`` (seconds: the time constant of every contact shape, Newton's
default 0.02) and ``EnvConfig.substeps`` (solver steps per physics step; the physics rate stays the policy's, so
2 is 120 Hz at 60 Hz physics). MuJoCo clamps the time constant to two solver steps, so a stiffer contact needs more
substeps, and the physics costs that many times more. Each floor sets ``EnvConfig.floor_height_m`` (metres: the
simulated plane's height, a rest offset for the soft contact's sag; the motions and the metrics keep the floor at
z = 0); without ``--floor``, the policy's own. Each solimp sets ``EnvConfig.contact_solimp`` (MuJoCo's contact impedance
of every shape: ``default`` is MuJoCo's 0.9,0.95,0.001); without ``--solimp``, the policy's own. Each toe gain
scales both PD gains of the toe joints (``EnvConfig.toe_gain_scale``). Everything else is refine's own path
(``pipeline.refine.refine_motions``, imitation selection at ``--tau``). For every set and contact: clips accepted,
the MPJPE of the accepted ones, the share of the clips' frames simulated before a fall, and Penetrate, Float and
Skate of the accepted clips' refined motions (mm). Writes ``benchmarks/results/<--name>.json`` (with each clip's
accepted flag, MPJPE and frames simulated) and prints a table.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _report  # noqa: E402


def parse_contact(text: str) -> tuple[float, int]:
    """``"TIMECONST:SUBSTEPS"`` -> (time constant in seconds > 0, substeps >= 1)."""
    t, sep, n = text.partition(":")
    try:
        timeconst, substeps = float(t), int(n)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected TIMECONST:SUBSTEPS (e.g. 0.0125:3), got {text!r}") from None
    if not sep or not timeconst > 0 or substeps < 1:
        raise argparse.ArgumentTypeError(f"expected a time constant > 0 and substeps >= 1, got {text!r}")
    return timeconst, substeps


def parse_solimp(text: str) -> tuple | None:
    """``"policy"`` -> None (the policy's own), ``"default"`` -> () (MuJoCo's), ``"DMIN,DMAX,WIDTH[,MID,POWER]"`` ->
    that tuple (checked by ``sim.humanoid.solimp_vector``)."""
    if text in ("policy", "default"):
        return None if text == "policy" else ()
    try:
        values = tuple(float(v) for v in text.split(","))
        from morph_warp.sim.humanoid import solimp_vector

        solimp_vector(values)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected policy, default or DMIN,DMAX,WIDTH[,MID,POWER], got {text!r}: "
                                         f"{err}") from None
    return values


def with_contact(policy, timeconst: float, substeps: int, floor_height_m: float | None = None,
                 solimp: tuple | None = None, toe_gain_scale: float | None = None):
    """A copy of ``policy`` whose env config has ``contact_timeconst_s`` = ``timeconst``, ``substeps`` =
    ``substeps`` and, unless None, ``floor_height_m`` = ``floor_height_m`` (metres), ``contact_solimp`` =
    ``solimp`` and ``toe_gain_scale`` = ``toe_gain_scale``; the policy given is left as it was."""
    changes = {"contact_timeconst_s": float(timeconst), "substeps": int(substeps)}
    if floor_height_m is not None:
        changes["floor_height_m"] = float(floor_height_m)
    if solimp is not None:
        changes["contact_solimp"] = tuple(solimp)
    if toe_gain_scale is not None:
        changes["toe_gain_scale"] = float(toe_gain_scale)
    cfg = dataclasses.replace(policy.env_config, **changes)
    return dataclasses.replace(policy, env_config=cfg)


def frames_share(result) -> float:
    """Share of all clips' frames (policy rate) that were simulated before a fall."""
    done = sum(len(s.body_q) for s in result.simulated)
    total = sum(len(s.reference_pos) for s in result.simulated)
    return done / total if total else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True, help="policy checkpoint (training checkpoint or exported policy)")
    _report.add_set_argument(ap)
    ap.add_argument("--contact", nargs="+", type=parse_contact, default=[(0.02, 2), (0.0083, 4)],
                    metavar="TIMECONST:SUBSTEPS",
                    help="contact time constants (s) and solver substeps to compare (default 0.02:2 0.0083:4)")
    ap.add_argument("--floor", nargs="+", type=float, default=[None], metavar="HEIGHT",
                    help="heights of the simulated floor plane to compare, metres (EnvConfig.floor_height_m; "
                         "default: the policy's own)")
    ap.add_argument("--solimp", nargs="+", type=parse_solimp, default=[None], metavar="DMIN,DMAX,WIDTH",
                    help="contact impedances to compare (EnvConfig.contact_solimp: 'default' is MuJoCo's 0.9,0.95,0.001, "
                         "'policy' the policy's own; optionally ,MIDPOINT,POWER; default: the policy's own)")
    ap.add_argument("--toe-gains", nargs="+", type=float, default=[None], metavar="SCALE",
                    help="factors on the toe joints' PD gains to compare (EnvConfig.toe_gain_scale; default: the "
                         "policy's own)")
    ap.add_argument("--device", default="cpu", help="simulation and policy device (default cpu)")
    ap.add_argument("--batch", type=int, default=256, help="parallel worlds (default 256)")
    ap.add_argument("--tau", type=float, default=0.5, help="imitation-selection threshold, metres (default 0.5)")
    ap.add_argument("--name", default="contact_probe", help="results file benchmarks/results/NAME.json")
    args = ap.parse_args()

    from morph_warp.cli.common import expand_inputs
    from morph_warp.kernels.runtime import init_warp
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.refine import read_inputs, refine_motions

    init_warp()
    policy = load_policy(args.checkpoint, device=args.device)
    rows, records = [], []
    for name, paths in args.set:
        motions = read_inputs(expand_inputs(paths), None, None)
        for (timeconst, substeps), floor, solimp, toes in itertools.product(args.contact, args.floor, args.solimp,
                                                                              args.toe_gains):
            probe = with_contact(policy, timeconst, substeps, floor, solimp, toes)
            start = time.perf_counter()
            result = refine_motions(motions, probe, device=args.device, batch=args.batch, tau_m=args.tau)
            seconds = time.perf_counter() - start
            summary = result.summary()
            refined = summary["refined_accepted"]
            record = {"set": name, "paths": paths, "contact_timeconst_s": timeconst, "substeps": substeps,
                      "floor_height_m": probe.env_config.floor_height_m,
                      "contact_solimp": list(probe.env_config.contact_solimp),
                      "toe_gain_scale": probe.env_config.toe_gain_scale,
                      "clips": summary["clips"], "accepted": summary["accepted"],
                      "mpjpe_mm_accepted": summary["mpjpe_mm_accepted"], "frames_simulated": frames_share(result),
                      "refined_accepted": refined, "seconds": seconds,
                      "per_clip": [{"name": c.name, "accepted": c.accepted, "mpjpe_mm": c.mpjpe_mm,
                                    "frames_simulated": len(s.body_q), "frames": len(s.reference_pos)}
                                   for c, s in zip(result.clips, result.simulated)]}
            records.append(record)
            solimp_text = ",".join(f"{v:g}" for v in probe.env_config.contact_solimp) or "default"
            rows.append([name, f"{timeconst:g}", substeps, f"{probe.env_config.floor_height_m * 1000:g}", solimp_text,
                         f"{probe.env_config.toe_gain_scale:g}",
                         f"{summary['accepted']} / {summary['clips']}",
                         summary["mpjpe_mm_accepted"], record["frames_simulated"], refined["penetrate_mm"],
                         refined["float_mm"], refined["skate_mm"], seconds])
    _report.print_table(["set", "timeconst s", "substeps", "floor mm", "solimp", "toe gains", "accepted", "MPJPE mm", "frames held", "Penetrate mm",
                         "Float mm", "Skate mm", "seconds"], rows)
    path = _report.write_result(args.name, {"benchmark": "contact_probe", **_report.environment(args.device),
                                            "checkpoint": Path(args.checkpoint).name, "tau_m": args.tau,
                                            "batch": args.batch, "runs": records})
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
