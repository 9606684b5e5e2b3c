"""Refine's per-clip host stages and, on CPU, its simulation batches in worker processes (``pipeline.clip_workers``):
the same results as in this process, in order, with progress; the automatic worker count; a bad ``--workers``."""

import os

import numpy as np
import pytest

from morph_warp.pipeline import clip_workers


def test_auto_workers_runs_small_inputs_here_and_honours_a_request():
    assert clip_workers.auto_workers(clip_workers.AUTO_MIN_CLIPS - 1, None) == 1
    assert 1 <= clip_workers.auto_workers(10_000, None) <= clip_workers.AUTO_MAX_WORKERS
    assert clip_workers.auto_workers(3, 5) == 5
    # on CPU, two batches or more: a process per batch (each simulates on a core of its own), up to the CPUs and 8
    # (from CPU_SPLIT_MIN_MOTION_S of motion on: worker start-up would cost more than a short input's simulation)
    cpus = len(os.sched_getaffinity(0))
    long = clip_workers.CPU_SPLIT_MIN_MOTION_S
    assert clip_workers.auto_workers(200, None, "cpu", 64, long) == min(cpus, 4, clip_workers.AUTO_MAX_WORKERS)
    assert clip_workers.auto_workers(200, None, "cpu", 64, long - 1) == 1  # too little motion: here
    assert clip_workers.auto_workers(64, None, "cpu", 64, 10 * long) == 1  # one batch: here
    assert clip_workers.auto_workers(200, None, "cuda", 64, long) == 1  # a GPU simulates all batches itself
    assert clip_workers.auto_workers(200, 1, "cpu", 64, long) == 1
    with pytest.raises(ValueError):
        clip_workers.auto_workers(3, 0)


def _clips(count: int = 3):
    from morph_warp.motion.procedural import build_clip, sample_spec

    return [build_clip(sample_spec(np.random.default_rng([i, 0]), label, 4.0, 20.0), name=f"{label}{i}")
            for i, label in zip(range(count), ("walk", "wave", "squat"))]


@pytest.fixture(scope="module")
def refined_both(tiny_checkpoint):
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.refine import refine_motions

    policy = load_policy(tiny_checkpoint)
    clips = _clips()
    seen = []
    # batches of 2 clips: on CPU the pool simulates the two batches too, each in an env of 2 worlds
    here = refine_motions(clips, policy, batch=2, workers=1)
    pooled = refine_motions(clips, policy, batch=2, workers=2, progress=lambda stage, n: seen.append((stage, n)))
    return here, pooled, seen


def test_two_processes_give_the_same_selection_and_metrics_in_order(refined_both):
    here, pooled, _ = refined_both
    assert here.stats["workers"] == 1 and pooled.stats["workers"] == 2
    assert [c.name for c in pooled.clips] == [c.name for c in here.clips] == ["walk0", "wave1", "squat2"]
    for a, b in zip(here.clips, pooled.clips):
        assert a.mpjpe_mm == b.mpjpe_mm and a.accepted == b.accepted and a.failed == b.failed
        assert a.metrics_before == b.metrics_before and a.metrics_after == b.metrics_after
        np.testing.assert_array_equal(a.refined_joints, b.refined_joints)
    for a, b in zip(here.simulated, pooled.simulated):
        np.testing.assert_array_equal(a.body_q, b.body_q)
    assert here.stats["worlds"] == pooled.stats["worlds"] == 2
    assert here.stats["overflow_world_steps"] == pooled.stats["overflow_world_steps"]
    assert pooled.timings["env_build_s"] == 0.0 < here.timings["env_build_s"]  # the pool built one env per batch


def test_progress_counts_every_clip_of_both_host_stages(refined_both):
    _, _, seen = refined_both
    for stage in ("prepare", "simulate", "select"):
        assert sum(n for s, n in seen if s == stage) == 3
    assert [n for s, n in seen if s == "simulate"] == [2, 1]  # one report per simulated batch


def test_bad_worker_count_is_an_input_error(tiny_checkpoint):
    from morph_warp.errors import InputError
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.refine import refine_motions

    with pytest.raises(InputError, match="--workers"):
        refine_motions(_clips(1), load_policy(tiny_checkpoint), workers=0)


def test_a_submitted_map_works_while_the_caller_does_and_keeps_order():
    """``ClipPool.submit`` starts the work at once in the worker processes (refine's input metrics run during the
    simulation): the caller is free while they sleep, and the results come back in order; without workers it runs
    when the result is asked for."""
    import time

    with clip_workers.ClipPool(2) as pool:
        pool.map(time.sleep, [(0.0,), (0.0,)])  # the processes are up
        t0 = time.perf_counter()
        pending = pool.submit(_slow_square, [(i,) for i in range(4)])
        submitted = time.perf_counter() - t0
        time.sleep(2.0)  # the caller's own work; meanwhile the workers sleep 4 x 0.3 s (1.2 s even in one process)
        ticks = []
        t1 = time.perf_counter()
        assert pending.result(lambda: ticks.append(1)) == [0, 1, 4, 9]
        waited = time.perf_counter() - t1
    assert submitted < 0.5 and waited < 0.5 and len(ticks) == 4
    with clip_workers.ClipPool(1) as pool:
        pending = pool.submit(_slow_square, [(3,), (4,)])
        assert pending.result() == [9, 16]


def test_a_timed_map_sums_the_seconds_of_its_calls_wherever_they_ran():
    """``ClipPool.timed_map``: the results of :meth:`map` and the calls' own seconds summed (4 x 0.3 s of sleep),
    in worker processes and in this one; refine reports it per host stage beside the stage's wall time."""
    for workers in (2, 1):
        with clip_workers.ClipPool(workers) as pool:
            results, compute_s = pool.timed_map(_slow_square, [(i,) for i in range(4)])
        assert results == [0, 1, 4, 9] and 1.2 <= compute_s < 2.0


def test_refine_reports_the_host_stages_work_beside_their_wall_time(refined_both):
    for result in refined_both[:2]:
        t = result.timings
        assert t["prepare_compute_s"] > 0 and t["input_metrics_compute_s"] > 0 and t["metrics_compute_s"] > 0
    here = refined_both[0].timings  # in this process the work is inside the stage's wall time
    assert here["prepare_compute_s"] <= here["prepare_s"] and here["metrics_compute_s"] <= here["metrics_s"]


def _slow_square(x):
    import time

    time.sleep(0.3)
    return x * x


def test_an_input_error_crosses_from_a_worker_unchanged():
    import pickle

    from morph_warp.errors import InputError

    err = pickle.loads(pickle.dumps(InputError("policy.pt", "the policy takes 3 observations")))
    assert isinstance(err, InputError) and err.path == "policy.pt" and str(err) == "policy.pt: the policy takes 3 observations"


def test_a_dead_worker_is_a_one_line_error():
    """A worker that dies (as when the kernel kills it for memory) ends the map with an InputError, not a traceback."""
    import os

    from morph_warp.errors import InputError

    with clip_workers.ClipPool(2) as pool:
        with pytest.raises(InputError, match="worker process of 2 died"):
            pool.map(os.abort, [(), ()])


def test_prepared_reference_arrays_travel_as_float32_and_join_to_the_same_reference():
    """``prepare_reference`` sends the reference arrays back from a worker as float32 (half the bytes to unpickle in
    the parent); joined, they are bit for bit the reference that ``build_reference`` makes from the float64 arrays."""
    from morph_warp.motion.preprocess import preprocess
    from morph_warp.pipeline.refine import prepare_reference
    from morph_warp.sim.reference import FRAME_ARRAYS, build_reference, join_clips

    clips = _clips(2)
    done = [prepare_reference(m, 10.0, 30.0) for m in clips]
    assert all(part[k].dtype == np.float32 for _, part in done for k in FRAME_ARRAYS)
    joined = join_clips([part for _, part in done], [pre.name for pre, _ in done], 30.0)
    direct = build_reference([preprocess(m, max_tilt_deg=10.0)[0] for m in clips], 30.0)
    for k in FRAME_ARRAYS:
        np.testing.assert_array_equal(getattr(joined, k), getattr(direct, k))
    np.testing.assert_array_equal(joined.clip_length, direct.clip_length)


def test_without_a_batch_the_python_api_uses_the_devices_default_as_the_cli_does(tiny_checkpoint, monkeypatch):
    from morph_warp.pipeline import refine
    from morph_warp.pipeline.policy import load_policy

    monkeypatch.setitem(refine.BATCH_BY_DEVICE, "cpu", 2)
    assert refine.default_batch("cpu") == 2
    result = refine.refine_motions(_clips(), load_policy(tiny_checkpoint), workers=1)
    assert result.stats["worlds"] == 2
