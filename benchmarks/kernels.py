"""Fused Warp imitation kernels against the same computation in plain torch (issue 3).

    python benchmarks/kernels.py --worlds 8192 --device cuda --repeats 50
    python benchmarks/kernels.py --device cpu --worlds 64            # smoke test on a CPU

Builds random inputs on the device for each N in ``--worlds`` (B = 24 bodies a world, a reference
library of ``--frames`` frames; simulated bodies scattered around their reference so that reward terms
are informative and some worlds terminate), runs the Warp launchers of
``morph_warp.kernels.imitation`` and ``benchmarks/torch_imitation.py`` on the very same buffers (the
torch side reads the Warp arrays through ``wp.to_torch``, zero-copy), checks that the outputs agree
within float32 tolerance (max abs diff reported), then times observation, reward, and both together:
warm-up calls first, then ``--repeats`` calls, each followed by ``wp.synchronize_device`` and
``torch.cuda.synchronize``; the median per call is reported (``loop`` = back-to-back calls, one sync at
the end, per call). ``--compile`` adds ``torch.compile`` of the torch version. Writes
``benchmarks/results/<--name>.json`` (card, versions, command, date, all numbers). Target: the fused
Warp kernels >= 5x faster than torch (eager) at 8,192 worlds on a GPU. Exit code 1 when outputs differ.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch
import warp as wp

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _report  # noqa: E402
import torch_imitation as TI  # noqa: E402

try:
    from morph_warp.kernels import imitation as K
except ImportError:  # a checkout without the package installed: kernels/ is importable from the repo root
    sys.path.insert(0, str(HERE.parent))
    from kernels import imitation as K

B = 24
LAYOUT = (7 + 69, 6 + 69, 7, 6)  # coords per world, dofs per world, first hinge coord, first hinge dof
K_GAINS = (10.0, 100.0, 0.1, 0.1)  # k_rot, k_pos, k_vel, k_angvel (DESIGN.md defaults)
MAX_MPJPE = 0.5  # metres
TARGET_SPEEDUP = 5.0
TARGET_WORLDS = 8192


def _unit(q):
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _small_rotation(rng, n, scale):
    """(n, 4) xyzw rotations about random axes by angles ~ |N(0, scale)| radians."""
    axis = _unit(rng.normal(size=(n, 3)))
    half = 0.5 * np.abs(rng.normal(size=(n, 1))) * scale
    return np.concatenate([axis * np.sin(half), np.cos(half)], -1)


def _qmul(a, b):
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], -1)


def make_inputs(n: int, frames: int, seed: int, device) -> dict:
    """Random Warp inputs of the two launchers for n worlds, on ``device``.

    Reference library: roots at random places on the floor 0.9 m up, bodies within ~0.3 m of them,
    random orientations, velocities ~N(0, 1) m/s and rad/s. Simulated bodies: the reference at the
    world's frame plus noise of a per-world scale (lognormal around 5 cm, so that a few per cent of the
    worlds exceed MAX_MPJPE), rotations off by ~the same scale in radians x 2.
    """
    rng = np.random.default_rng(seed)
    cpw, dpw = LAYOUT[:2]
    root = np.concatenate([rng.uniform(-5, 5, size=(frames, 1, 2)), np.full((frames, 1, 1), 0.9)], -1)
    ref_pos = root + 0.3 * rng.normal(size=(frames, B, 3))
    ref_rot = _unit(rng.normal(size=(frames, B, 4)))
    ref_vel = rng.normal(size=(frames, B, 3))
    ref_ang = rng.normal(size=(frames, B, 3))
    frame = rng.integers(0, frames - 1, size=n)
    clip_last = np.minimum(frame + rng.integers(0, 30, size=n), frames - 1)
    s = np.exp(rng.normal(np.log(0.05), 1.0, size=(n, 1, 1)))
    pos = ref_pos[frame] + s * rng.normal(size=(n, B, 3))
    rot = _unit(_qmul(_small_rotation(rng, n * B, 2.0 * s.repeat(B, 1).reshape(-1, 1)), ref_rot[frame].reshape(-1, 4)))
    # body_qd carries the COM velocity; any twist is valid input, noise around the reference suffices
    qd = np.concatenate([ref_vel[frame] + 0.5 * rng.normal(size=(n, B, 3)),
                         ref_ang[frame] + rng.normal(size=(n, B, 3))], -1)
    ke = rng.uniform(100, 1000, size=n * dpw)
    joint_q = rng.normal(size=n * cpw)
    f32 = np.float32

    def arr(x, dtype=wp.float32):
        return wp.array(np.ascontiguousarray(x, dtype=np.int32 if dtype is wp.int32 else f32), dtype=dtype, device=device)

    return dict(
        body_q=arr(np.concatenate([pos.reshape(-1, 3), rot], -1), wp.transform),
        body_qd=arr(qd.reshape(-1, 6), wp.spatial_vector),
        body_com=arr(0.05 * rng.normal(size=(n * B, 3)), wp.vec3),
        ref=(arr(ref_pos.reshape(-1, 3), wp.vec3), arr(ref_rot.reshape(-1, 4), wp.quat),
             arr(ref_vel.reshape(-1, 3), wp.vec3), arr(ref_ang.reshape(-1, 3), wp.vec3)),
        frame=arr(frame, wp.int32),
        clip_last=arr(clip_last, wp.int32),
        joints=(arr(joint_q), arr(rng.normal(size=n * dpw)), arr(joint_q + 0.1 * rng.normal(size=n * cpw)), arr(rng.normal(size=n * dpw))),
        ke=arr(ke),
        kd=arr(ke / 10.0),
        obs=wp.zeros((n, K.observation_size(B)), dtype=wp.float32, device=device),
        out=(wp.zeros((n, len(K.REWARD_TERMS)), dtype=wp.float32, device=device),
             wp.zeros(n, dtype=wp.float32, device=device),
             wp.zeros(n, dtype=wp.int32, device=device), wp.zeros(n, dtype=wp.int32, device=device)),
    )


def warp_calls(a: dict, device):
    """-> (observation, reward, both) callables launching the fused kernels into a's outputs."""
    gains = (a["ke"], a["kd"], *K_GAINS)

    def obs():
        K.launch_observation(a["body_q"], a["body_qd"], a["body_com"], a["ref"], a["frame"], a["clip_last"], B,
                             a["obs"], device=device)

    def reward():
        K.launch_reward(a["body_q"], a["body_qd"], a["body_com"], a["joints"], a["ref"], a["frame"], a["clip_last"],
                        B, LAYOUT, gains, MAX_MPJPE, a["out"], device=device)

    def both():
        obs()
        reward()

    return obs, reward, both


def torch_calls(a: dict, wrap=lambda f: f):
    """-> (observation, reward, both) callables of the torch version reading a's Warp buffers zero-copy."""
    t = wp.to_torch
    bq, bqd, com = t(a["body_q"]), t(a["body_qd"]), t(a["body_com"])
    ref = tuple(t(x) for x in a["ref"])
    frame, clip_last = t(a["frame"]), t(a["clip_last"])
    joints = tuple(t(x) for x in a["joints"])
    gains = (t(a["ke"]), t(a["kd"]), *K_GAINS)
    f_obs, f_rew, f_both = wrap(TI.observation_torch), wrap(TI.reward_torch), wrap(TI.imitation_torch)
    return (
        lambda: f_obs(bq, bqd, com, ref, frame, clip_last, B),
        lambda: f_rew(bq, bqd, com, joints, ref, frame, clip_last, B, LAYOUT, gains, MAX_MPJPE),
        lambda: f_both(bq, bqd, com, joints, ref, frame, clip_last, B, LAYOUT, gains, MAX_MPJPE),
    )


def compare(a: dict, torch_both) -> dict:
    """Max abs differences between the Warp outputs (already computed) and the torch version's."""
    t_obs, (t_terms, t_mpjpe, t_term, t_trunc) = torch_both()
    w_obs = wp.to_torch(a["obs"])
    w_terms, w_mpjpe, w_term, w_trunc = (wp.to_torch(x) for x in a["out"])
    energy_scale = t_terms[:, 4].abs().clamp_min(1.0)
    near_threshold = (t_mpjpe - MAX_MPJPE).abs() < 1e-5
    flag_mismatch = ((w_term != t_term) | (w_trunc != t_trunc)) & ~near_threshold
    res = {
        "obs_max_abs_diff": (w_obs - t_obs).abs().max().item(),
        "terms_max_abs_diff": (w_terms[:, :4] - t_terms[:, :4]).abs().max().item(),
        "energy_max_abs_diff": (w_terms[:, 4] - t_terms[:, 4]).abs().max().item(),
        "energy_max_rel_diff": ((w_terms[:, 4] - t_terms[:, 4]).abs() / energy_scale).max().item(),
        "mpjpe_max_abs_diff": (w_mpjpe - t_mpjpe).abs().max().item(),
        "flag_mismatches": int(flag_mismatch.sum().item()),
        "terminated_share": t_term.float().mean().item(),
        "truncated_share": t_trunc.float().mean().item(),
    }
    res["match"] = bool(
        torch.allclose(w_obs, t_obs, rtol=1e-4, atol=1e-4)
        and torch.allclose(w_terms[:, :4], t_terms[:, :4], rtol=2e-4, atol=1e-5)
        and res["energy_max_rel_diff"] < 1e-4
        and torch.allclose(w_mpjpe, t_mpjpe, rtol=1e-5, atol=1e-6)
        and res["flag_mismatches"] == 0
    )
    return res


def time_call(fn, sync, repeats: int, warmup: int) -> dict:
    """Milliseconds per call: median/min/max of synced single calls, and per call of a back-to-back loop."""
    for _ in range(warmup):
        fn()
    sync()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        sync()
        times.append((time.perf_counter() - t0) * 1e3)
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn()
    sync()
    loop = (time.perf_counter() - t0) * 1e3 / repeats
    return {"median_ms": statistics.median(times), "min_ms": min(times), "max_ms": max(times), "loop_ms": loop}


def run_size(n: int, args, wp_device, torch_device) -> dict:
    a = make_inputs(n, args.frames, args.seed, wp_device)
    cuda = torch_device.type == "cuda"

    def sync():
        wp.synchronize_device(wp_device)
        if cuda:
            torch.cuda.synchronize(torch_device)

    w_obs, w_rew, w_both = warp_calls(a, wp_device)
    variants = {"torch": torch_calls(a)}
    if args.compile:
        variants["torch.compile"] = torch_calls(a, wrap=torch.compile)
    w_both()
    sync()
    accuracy = {name: compare(a, calls[2]) for name, calls in variants.items()}
    sync()
    cases = {}
    for i, case in enumerate(("observation", "reward", "both")):
        row = {"warp": time_call((w_obs, w_rew, w_both)[i], sync, args.repeats, args.warmup)}
        for name, calls in variants.items():
            row[name] = time_call(calls[i], sync, args.repeats, args.warmup)
            row[f"speedup_vs_{name}"] = row[name]["median_ms"] / row["warp"]["median_ms"]
        cases[case] = row
    return {"worlds": n, "accuracy": accuracy, "cases": cases}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--worlds", type=int, nargs="+", default=[TARGET_WORLDS], help="world counts to run")
    p.add_argument("--device", default="cuda", help="Warp/torch device: cuda, cuda:1, cpu")
    p.add_argument("--repeats", type=int, default=50, help="timed calls per case")
    p.add_argument("--warmup", type=int, default=5, help="untimed calls before timing (kernel compile is before these)")
    p.add_argument("--frames", type=int, default=2000, help="frames in the reference library")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--compile", action="store_true", help="also time torch.compile of the torch version")
    p.add_argument("--name", default="kernels", help="results file benchmarks/results/<name>.json")
    p.add_argument("--torch-threads", type=int, default=None,
                   help="torch CPU threads (default: 1 on --device cpu, as Warp's CPU kernels run on one thread; "
                        "torch's default elsewhere)")
    args = p.parse_args(argv)

    wp.config.enable_backward = False
    wp.config.log_level = wp.LOG_WARNING  # no banner or module-load lines
    wp.init()
    wp_device = wp.get_device(args.device)
    torch_device = torch.device(wp.device_to_torch(wp_device))
    threads = args.torch_threads or (1 if torch_device.type == "cpu" else None)
    if threads:
        torch.set_num_threads(threads)
    env = _report.environment(str(torch_device))
    print(f"card: {env['card']}  cpu: {env['cpu']}  warp {env['versions']['warp-lang']}  torch {env['versions']['torch']}")
    print(f"B = {B} bodies, {args.frames} reference frames, {args.repeats} repeats, median ms per call, "
          f"torch CPU threads {torch.get_num_threads()}")

    results = [run_size(n, args, wp_device, torch_device) for n in args.worlds]

    names = ["torch"] + (["torch.compile"] if args.compile else [])
    header = ["worlds", "case", "warp ms"] + [h for nm in names for h in (f"{nm} ms", "speed-up")]
    rows = []
    for r in results:
        for case, row in r["cases"].items():
            rows.append([r["worlds"], case, row["warp"]["median_ms"]]
                        + [x for nm in names for x in (row[nm]["median_ms"], f"{row[f'speedup_vs_{nm}']:.1f}x")])
    print()
    _report.print_table(header, rows)
    print()
    ok = True
    for r in results:
        for nm, acc in r["accuracy"].items():
            ok &= acc["match"]
            print(f"{r['worlds']} worlds, warp vs {nm}: {'match' if acc['match'] else 'MISMATCH'}  "
                  f"obs {acc['obs_max_abs_diff']:.2e}  terms {acc['terms_max_abs_diff']:.2e}  "
                  f"energy {acc['energy_max_rel_diff']:.2e} rel  mpjpe {acc['mpjpe_max_abs_diff']:.2e} m  "
                  f"flag mismatches {acc['flag_mismatches']}  (terminated {acc['terminated_share']:.1%})")

    target = {"speedup": TARGET_SPEEDUP, "worlds": TARGET_WORLDS, "case": "both", "versus": "torch", "met": None}
    at_target = [r for r in results if r["worlds"] == TARGET_WORLDS]
    if at_target and torch_device.type == "cuda":
        got = at_target[0]["cases"]["both"]["speedup_vs_torch"]
        target.update(met=bool(got >= TARGET_SPEEDUP), measured=got)
        print(f"target: Warp fused >= {TARGET_SPEEDUP:.0f}x faster than torch at {TARGET_WORLDS} worlds "
              f"(observation + reward): {'MET' if target['met'] else 'NOT MET'} ({got:.1f}x on {env['card']})")
    else:
        print(f"target: Warp fused >= {TARGET_SPEEDUP:.0f}x faster than torch at {TARGET_WORLDS} worlds on a GPU "
              f"(observation + reward): not evaluated by this run ({torch_device.type}, worlds {args.worlds})")

    payload = {**env, "device": str(torch_device), "bodies": B, "frames": args.frames, "repeats": args.repeats,
               "warmup": args.warmup, "seed": args.seed,
               "torch_threads": torch.get_num_threads(), "layout": LAYOUT, "k_gains": K_GAINS,
               "max_mpjpe": MAX_MPJPE, "timing": "median ms per call, each call followed by device sync",
               "target": target, "results": results}
    path = _report.write_result(args.name, payload)
    print(f"wrote {path}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
