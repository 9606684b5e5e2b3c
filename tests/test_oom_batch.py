"""Out-of-memory fallback (``pipeline.batching``): real allocation failures are recognised, the batch of
worlds is halved down to 1, and refine's simulation after a retry equals a run with the smaller batch.

The memory limits are real allocations: an attempt above the limit asks numpy, torch or Warp for a
petabyte, which the allocator refuses (MemoryError / torch's and Warp's RuntimeError), as a GPU
refuses a batch too large for its memory.
"""

import numpy as np
import pytest
import torch

from morph_warp.pipeline.batching import is_out_of_memory, shrink_on_oom

PETABYTE = 2 ** 50


def _raised(fn) -> BaseException:
    try:
        fn()
    except BaseException as err:  # noqa: BLE001
        return err
    raise AssertionError("no error raised")


def _numpy_oom():
    np.empty(PETABYTE, np.uint8)


def _torch_oom():
    torch.empty(PETABYTE, dtype=torch.uint8)


def _warp_oom():
    import warp as wp

    wp.empty((2 ** 25, 2 ** 25), dtype=wp.uint8, device="cpu")


def test_real_allocation_failures_are_recognised():
    for fn in (_numpy_oom, _torch_oom, _warp_oom):
        err = _raised(fn)
        assert is_out_of_memory(err), repr(err)
    # what CUDA raises through torch and Warp (the message texts of torch 2.11 and Warp 1.19)
    assert is_out_of_memory(torch.cuda.OutOfMemoryError("CUDA out of memory. Tried to allocate 20.00 GiB"))
    assert is_out_of_memory(RuntimeError("Failed to allocate 1073741824 bytes on device 'cuda:0'"))
    assert is_out_of_memory(RuntimeError("CUDA error: out of memory"))
    # an OOM that another error was raised from (or during) counts
    try:
        try:
            _numpy_oom()
        except MemoryError as inner:
            raise RuntimeError("env build failed") from inner
    except RuntimeError as outer:
        assert is_out_of_memory(outer)


def test_other_errors_are_not_out_of_memory():
    from morph_warp.errors import InputError

    for err in (ValueError("bad shape"), RuntimeError("index 3 is out of bounds"), KeyError("memory"),
                InputError("--batch", "must be >= 1"), _raised(lambda: torch.empty(-1)),
                RuntimeError("Failed to allocate memory during graph capture because memory pools are not enabled "
                             "on device 'cuda:0'")):
        assert not is_out_of_memory(err), repr(err)


def _limited(limit: int, alloc=_numpy_oom, calls=None):
    """A batch attempt that runs out of memory above ``limit`` worlds and returns n otherwise."""
    def attempt(n):
        if calls is not None:
            calls.append(n)
        if n > limit:
            alloc()
        return n * 10
    return attempt


@pytest.mark.parametrize("alloc", [_numpy_oom, _torch_oom, _warp_oom])
def test_batch_halves_until_it_fits(alloc):
    calls, lines = [], []
    result, n = shrink_on_oom(_limited(5, alloc, calls), 24, warn=lines.append)
    assert (result, n) == (30, 3) and calls == [24, 12, 6, 3]
    assert len(lines) == 3 and all(line.count("\n") == 0 for line in lines)
    assert lines[0].startswith("warning: out of memory with 24 worlds (") and lines[0].endswith("retrying with 12")
    # fits at once: no retry, no warning
    assert shrink_on_oom(_limited(64), 16, warn=lines.append) == (160, 16) and len(lines) == 3


def test_batch_stops_at_one_world_and_other_errors_pass_through():
    calls = []
    with pytest.raises(MemoryError):
        shrink_on_oom(_limited(0, calls=calls), 5, warn=lambda line: None)
    assert calls == [5, 2, 1]

    def broken(n):
        calls.append(n)
        raise ValueError("not a memory problem")

    calls.clear()
    with pytest.raises(ValueError):
        shrink_on_oom(broken, 8, warn=lambda line: None)
    assert calls == [8]


# ------------------------------------------------------------------------- refine's simulation, retried


@pytest.fixture(scope="module")
def tiny(tiny_checkpoint):
    """A tiny checkpoint (1 training iteration) and 5 short clips: 3 standing, 2 of the MDM sample's start."""
    from morph_warp.motion.formats import read_motions
    from morph_warp.pipeline.policy import load_policy
    from test_refine import SAMPLE, standing_motion

    run = read_motions(SAMPLE)[0]
    clips = [standing_motion(12, name=f"stand_{k}") for k in range(3)] + [run.frames(0, 14), run.frames(20, 30)]
    return load_policy(tiny_checkpoint), clips


def test_refine_simulation_after_oom_equals_the_smaller_batch(tiny):
    from morph_warp.pipeline import refine
    from morph_warp.sim.reference import build_reference

    policy, clips = tiny
    reference = build_reference(clips, policy.env_config.control_hz)
    tried, progress, lines = [], [], []

    def simulate_within_memory(reference, policy, **kw):
        """The real simulation on a 'device' that holds at most 2 worlds: more is refused by the allocator."""
        worlds = kw["world_count"] or min(kw["batch"], reference.clip_count)
        tried.append(worlds)
        if worlds > 2:
            _torch_oom()
        return refine.simulate(reference, policy, **kw)

    sims, info, worlds, retries = refine._simulate_with_fallback(
        reference, policy, "cpu", 8, 0, False, None, len(clips), progress.append, lines.append,
        simulate_fn=simulate_within_memory)
    assert tried == [5, 2] and worlds == 2 and retries == 1 and info["worlds"] == 2
    assert lines == [lines[0]] and "out of memory with 5 worlds" in lines[0] and lines[0].endswith("retrying with 2")
    assert sum(progress) == len(clips)
    direct, direct_info = refine.simulate(reference, policy, batch=2)
    assert direct_info["worlds"] == 2 and len(direct) == len(sims) == 5
    for a, b in zip(sims, direct):
        assert a.failed == b.failed
        np.testing.assert_array_equal(a.body_q, b.body_q)
    # and it is what refine --batch 2 simulates
    result = refine.refine_motions(clips, policy, batch=2)
    for a, clip in zip(sims, result.clips):
        assert clip.simulated_frames == a.body_q.shape[0]
    assert result.settings["worlds"] == 2 and result.stats["oom_retries"] == 0


def test_prebuilt_worlds_go_to_the_first_attempt_only(tiny):
    """The prebuilt humanoid worlds are handed to the first attempt and leave the caller's list; the retry after an
    out-of-memory error builds its own (and may not be given worlds of the first attempt's count)."""
    from morph_warp.pipeline import refine
    from morph_warp.sim.reference import build_reference

    policy, clips = tiny
    reference = build_reference(clips, policy.env_config.control_hz)
    given = []

    def simulate_within_memory(reference, policy, **kw):
        given.append(kw.get("humanoid_worlds"))
        if len(given) == 1:
            _torch_oom()
        return refine.simulate(reference, policy, **kw)

    prebuilt = [refine.simulation_humanoid_worlds(policy, "cpu", 5)]
    marker = prebuilt[0]
    _, info, worlds, retries = refine._simulate_with_fallback(
        reference, policy, "cpu", 8, 0, False, None, len(clips), lambda n: None, lambda line: None,
        simulate_fn=simulate_within_memory, prebuilt=prebuilt)
    assert given[0] is marker and given[1:] == [None] and prebuilt == []
    assert worlds == info["worlds"] == 2 and retries == 1


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_refine_on_cuda_shrinks_when_the_gpu_is_short_of_memory(tiny):
    """On a GPU whose torch allocator may use only 60 MiB more, refine halves its worlds instead of crashing.

    1,000 standing clips of 120 frames at 30 Hz: the trajectory buffer of 1,000 worlds is 80.6 MB
    (does not fit), that of 500 worlds 40.3 MB (fits, with the policy's activations).
    """
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.refine import refine_motions
    from test_refine import standing_motion

    policy = load_policy(tiny[0].path, device="cuda")
    clips = [standing_motion(80, name=f"s{k}") for k in range(1000)]
    torch.cuda.empty_cache()
    total = torch.cuda.mem_get_info()[1]
    torch.cuda.set_per_process_memory_fraction((torch.cuda.memory_reserved() + 60 * 2 ** 20) / total)
    try:
        lines = []
        result = refine_motions(clips, policy, device="cuda", batch=1000, warn=lines.append)
    finally:
        torch.cuda.set_per_process_memory_fraction(1.0)
    assert len(lines) == result.stats["oom_retries"] >= 1 and "out of memory with 1000 worlds" in lines[0]
    assert result.settings["worlds"] == 1000 // 2 ** len(lines) and result.stats["trajectory_frames"] <= 500 * 120
    assert len(result.clips) == 1000 and all(c.simulated_frames == 120 for c in result.clips)
