"""What ``morph-warp refine`` writes from a :class:`morph_warp.pipeline.refine.RefineResult`: the refined ``.npz``
(written last, so it exists only when every other output succeeded), the ``--json`` report, the rerun recording, the
UsdSkel animation, BVH files and the HumanML3D folder layout for fine-tuning a generator."""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from morph_warp.motion.formats.humanml3d import caption_line
from morph_warp.pipeline.names import unique_names

if TYPE_CHECKING:
    from morph_warp.pipeline.refine import RefineResult


def file_stems(names) -> list[str]:
    """Unique, filesystem-safe file stems for clip names (other characters become ``_``)."""
    return unique_names(re.sub(r"[^A-Za-z0-9._-]+", "_", str(name)).strip("._") or f"clip{i:04d}"
                        for i, name in enumerate(names))


def write_humanml3d(directory, motions, stems) -> list[Path]:
    """HumanML3D folder layout: ``new_joints/NAME.npy`` (T, 22, 3) float32 Y-up metres at 20 fps
    (resampled when a clip has another rate), ``texts/NAME.txt`` (its condition as one caption line; empty for a
    clip without one, so that a loader that opens the text of every name in ``all.txt`` finds it and, as HumanML3D's
    own loaders do with no caption, skips the clip) and ``all.txt`` (the names). Returns the files written."""
    from morph_warp.atomic import write_text_atomic
    from morph_warp.motion.formats import humanml3d
    from morph_warp.motion.resample import resample

    directory = Path(directory)
    written = []
    for stem, m in zip(stems, motions):
        m20 = resample(m, humanml3d.DEFAULT_FPS) if abs(m.fps - humanml3d.DEFAULT_FPS) > 1e-9 else m
        written.append(humanml3d.write(directory / "new_joints" / f"{stem}.npy", [m20]))
        text_path = directory / "texts" / f"{stem}.txt"
        write_text_atomic(text_path, caption_line(m.condition) + "\n" if m.condition else "")
        written.append(text_path)
    write_text_atomic(directory / "all.txt", "".join(f"{s}\n" for s in stems))
    written.append(directory / "all.txt")
    return written


def write_bvh(directory, motions, stems) -> list[Path]:
    """One ``DIR/NAME.bvh`` per clip (``motion.formats.bvh``: Y-up centimetres). Returns the files."""
    from morph_warp.motion.formats import write_motions

    return [write_motions(Path(directory) / f"{stem}.bvh", [m], format="bvh") for stem, m in zip(stems, motions)]


def _held(a: np.ndarray, t: int) -> np.ndarray:
    """``a`` (F, ...) extended to t frames by repeating its last frame."""
    return a[np.minimum(np.arange(t), a.shape[0] - 1)]


def rollout_trace(result: RefineResult):
    """All clips as one ``pipeline.recording.RolloutTrace`` at the policy rate (world i = clip i).

    The reference is the preprocessed, retargeted input; shorter clips (and failed ones after their
    last simulated frame) hold their last frame. Rewards and MPJPE at frame k are those of the step
    that produced it (zero at frame 0). Needs ``refine_motions(record=True)`` (``pipeline.refine``).
    """
    from morph_warp.motion.skeleton import smpl_skeleton
    from morph_warp.pipeline.recording import RolloutTrace
    from morph_warp.sim.env import ImitationEnv

    sims = result.simulated
    if any(s.terms is None for s in sims):
        raise ValueError("the refinement was run without record=True")
    t = max(max(s.reference_pos.shape[0], s.body_q.shape[0]) for s in sims)
    return RolloutTrace(
        reference_pos=np.stack([_held(s.reference_pos, t) for s in sims], 1).astype(np.float32),
        simulated_body_q=np.stack([_held(s.body_q, t) for s in sims], 1).astype(np.float32),
        rewards=np.stack([_held(s.terms, t) for s in sims], 1).astype(np.float32),
        reward_names=tuple(ImitationEnv.term_names) + ("total",),
        mpjpe_mm=1000.0 * np.stack([_held(s.mpjpe_m, t) for s in sims], 1).astype(np.float32),
        world_ids=tuple(range(len(sims))),
        parents=np.asarray(smpl_skeleton().parents),
        fps=result.control_hz,
    )


def report_dict(result: RefineResult) -> dict:
    """The ``--json`` report: per clip verdicts and metrics (``retry``: the floor move of the try that was kept, else
    None; ``pipeline.retry``), the summary, settings and timings."""
    clips = [{"name": c.name, "condition": c.condition, "frames": int(c.input_joints.shape[0]), "fps": c.fps,
              "refined_frames": int(c.refined_joints.shape[0]), "simulated_frames": c.simulated_frames,
              "accepted": c.accepted, "failed": c.failed, "mpjpe_mm": c.mpjpe_mm, "before": c.metrics_before,
              "after": c.metrics_after, "refined": c.metrics_refined,
              "retry": (c.source or {}).get("retry")} for c in result.clips]
    sim_s = result.simulated_seconds()
    speed = {"simulated_motion_s": sim_s, "simulate_wall_s": result.timings["simulate_s"],
             "real_time_factor": sim_s / result.timings["simulate_s"] if result.timings["simulate_s"] > 0 else None}
    return {"clips": clips, "summary": result.summary(), "settings": result.settings, "timings": result.timings,
            "simulation": result.stats, "speed": speed}


def write_outputs(result: RefineResult, out, up_axis: str = "Z", json_path=None, rerun=None, usd=None, bvh=None,
                  humanml3d=None, meta_extra: dict | None = None) -> dict:
    """Write the refine outputs; ``out`` (the refined ``.npz``) last, so it exists only if all succeeded.

    Args:
        result: what :func:`morph_warp.pipeline.refine.refine_motions` returned.
        out: the refined ``.npz`` (``motion.formats.refined`` schema), written atomically.
        up_axis: "Z" or "Y", the frame of ``out`` and of the USD stage (BVH and HumanML3D are Y-up by
            their formats; the rerun recording is Z-up).
        json_path: optional ``--json`` report (:func:`report_dict`).
        rerun: optional ``.rrd``: input and refined skeletons side by side, contacts, rewards, MPJPE.
        usd: optional ``.usda``/``.usdc``/``.usd`` UsdSkel animation of the selected motions.
        bvh: optional directory: one BVH per selected motion.
        humanml3d: optional directory: HumanML3D layout of the selected motions (:func:`write_humanml3d`).
        meta_extra: more entries for ``out``'s metadata (a shard's ``"shard"`` record, ``pipeline.shards``).

    Returns:
        {"out": path, "json"/"rerun"/"usd": path, "bvh"/"humanml3d": [paths]} of what was written.
    """
    import json

    from morph_warp import __version__
    from morph_warp.atomic import write_text_atomic
    from morph_warp.motion.formats import refined as refined_format

    selected = result.selected_motions()
    stems = file_stems(m.name for m in selected)
    written = {}
    if bvh is not None:
        written["bvh"] = write_bvh(bvh, selected, stems)
    if humanml3d is not None:
        written["humanml3d"] = write_humanml3d(humanml3d, selected, stems)
    if usd is not None:
        from morph_warp.pipeline.usd_export import write_usd

        infos = [{"accepted": c.accepted, "failed": c.failed, "mpjpe_mm": c.mpjpe_mm} for c in result.clips]
        written["usd"] = write_usd(usd, selected, up_axis=up_axis, infos=infos)
    if rerun is not None:
        from morph_warp.pipeline.recording import write_rrd

        written["rerun"] = write_rrd(rollout_trace(result), rerun, app_id="morph-warp-refine")
    if json_path is not None:
        report = refined_format.json_safe(report_dict(result))
        write_text_atomic(json_path, json.dumps(report, indent=2, allow_nan=False) + "\n")
        written["json"] = Path(json_path)
    meta = {**result.settings, "ifr": result.summary()["ifr"], "up_axis": up_axis, "morph_warp_version": __version__,
            **(meta_extra or {})}
    written["out"] = refined_format.write(out, result.clips, meta=meta, up_axis=up_axis)
    return written
