"""Sharded ``morph-warp refine`` (``--shard I/N`` or torchrun's RANK/WORLD_SIZE) and ``refine-merge`` on CPU.

Inputs (the tiny-checkpoint approach of ``tests/test_refine.py``): a 40-frame standing clip, the
bundled MDM sample and three 8-frame standing clips, 5 clips in all, refined with ``--batch 2``:
blocks [0, 1], [2, 3], [4]; with 2 shards shard 0 refines clips 0, 1, 4 and shard 1 clips 2, 3.
"""

import contextlib
import io
import json
import os
import shutil

import numpy as np
import pytest

from morph_warp.cli.main import main
from test_refine import SAMPLE, standing_motion


def _run(*argv) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(list(argv))
    return code, out.getvalue()


@contextlib.contextmanager
def _env(**values):
    old = {k: os.environ.get(k) for k in values}
    os.environ.update({k: str(v) for k, v in values.items()})
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _arrays(path) -> dict:
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def _assert_same_file(a, b):
    x, y = _arrays(a), _arrays(b)
    assert sorted(x) == sorted(y)
    for key in x:
        np.testing.assert_array_equal(x[key], y[key], err_msg=key)


@pytest.fixture(scope="module")
def runs(tmp_path_factory, tiny_checkpoint):
    """Tiny checkpoint; an unsharded refine and a 2-shard refine (shard 1 via torchrun's env vars) merged."""
    from morph_warp.motion.formats import write_motions

    root = tmp_path_factory.mktemp("shards")
    write_motions(root / "stand.npz", [standing_motion(40)])
    write_motions(root / "short.npz", [standing_motion(8, name=f"short_{c}") for c in "abc"])
    ckpt = str(tiny_checkpoint)
    inputs = [str(root / "stand.npz"), SAMPLE, str(root / "short.npz")]
    common = ["--checkpoint", ckpt, "--batch", "2"]
    code, text = _run("refine", *inputs, str(root / "full.npz"), *common)
    assert code == 0, text
    code, text = _run("refine", *inputs, str(root / "out.npz"), *common, "--shard", "0/2", "--json", str(root / "r.json"))
    assert code == 0, text
    with _env(RANK=1, WORLD_SIZE=2, LOCAL_RANK=1):
        code, text = _run("refine", *inputs, str(root / "out.npz"), *common)
    assert code == 0, text
    shards = [root / "out.shard-0-of-2.npz", root / "out.shard-1-of-2.npz"]
    code, text = _run("refine-merge", str(shards[1]), str(shards[0]), str(root / "merged.npz"))
    assert code == 0 and "merged 5 clips from 2 shards" in text, text
    return {"root": root, "inputs": inputs, "common": common, "shards": shards, "full": root / "full.npz",
            "merged": root / "merged.npz"}


def test_merged_shards_equal_the_unsharded_run(runs):
    from morph_warp.motion.formats.refined import read_refined

    # every array, the metadata string included (settings, IFR over all clips, device)
    _assert_same_file(runs["merged"], runs["full"])
    merged = read_refined(runs["merged"])
    assert [c.name for c in merged.clips][:1] == ["stand"] and [c.name for c in merged.clips][2:] == [
        "short_a", "short_b", "short_c"]
    assert "shard" not in merged.meta and merged.meta["batch"] == 2
    records = [json.loads(str(_arrays(p)["meta_json"]))["shard"] for p in runs["shards"]]
    assert [r["clip_indices"] for r in records] == [[0, 1, 4], [2, 3]]
    assert [(r["index"], r["count"], r["clips"]) for r in records] == [(0, 2, 5), (1, 2, 5)]
    assert records[0]["inputs_sha256"] == records[1]["inputs_sha256"]
    # a shard's other outputs are renamed like OUT
    report = json.loads((runs["root"] / "r.shard-0-of-2.json").read_text())
    assert [c["name"] for c in report["clips"]] == [merged.clips[k].name for k in (0, 1, 4)]
    assert not (runs["root"] / "r.json").exists() and not (runs["root"] / "out.npz").exists()


def test_rerunning_one_shard_alone_reproduces_its_file(runs, tmp_path):
    kept = tmp_path / "kept.npz"
    shutil.copy(runs["shards"][1], kept)
    runs["shards"][1].unlink()  # as if shard 1 crashed (it writes atomically: no file)
    code, text = _run("refine", *runs["inputs"], str(runs["root"] / "out.npz"), *runs["common"], "--shard", "1/2")
    assert code == 0, text
    _assert_same_file(runs["shards"][1], kept)


def _forged(src, dst, **meta_changes):
    arrays = _arrays(src)
    meta = json.loads(str(arrays["meta_json"]))
    meta.update(meta_changes)
    arrays["meta_json"] = np.array(json.dumps(meta))
    np.savez(dst, **arrays)
    return dst


@pytest.mark.parametrize("case, problem", [
    ("missing", "shard 1 of 2 missing (rerun refine --shard 1/2)"),
    ("duplicated", "shard 0 of 2 is given twice"),
    ("other tau", "its tau_m (0.3) differs"),
    ("other checkpoint", "its checkpoint ('other.pt') differs"),
    ("not a shard", "not a shard file"),
    ("other count", "is shard 1 of 3"),
])
def test_merge_refuses_incomplete_or_inconsistent_shards(runs, tmp_path, capsys, case, problem):
    s0, s1 = map(str, runs["shards"])
    args = {"missing": [s0],
            "duplicated": [s0, s0, s1],
            "other tau": [s0, str(_forged(s1, tmp_path / "t.npz", tau_m=0.3))],
            "other checkpoint": [s0, str(_forged(s1, tmp_path / "c.npz", checkpoint="other.pt"))],
            "not a shard": [s0, s1, str(runs["full"])],
            "other count": [s0, str(_forged(s1, tmp_path / "n.npz", shard={
                **json.loads(str(_arrays(s1)["meta_json"]))["shard"], "count": 3}))]}[case]
    out = tmp_path / "never.npz"
    assert main(["refine-merge", *args, str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("morph-warp refine-merge: error:") and problem in err and "\n" not in err, err
    assert not out.exists()


def test_shards_without_clips_write_empty_files_and_merge(runs, tmp_path):
    # 3 clips in blocks of 2 over 4 shards: shards 2 and 3 hold none
    short, ckpt = runs["inputs"][2], runs["common"][1]
    code, text = _run("refine", short, str(tmp_path / "full.npz"), "--checkpoint", ckpt, "--batch", "2")
    assert code == 0, text
    for i in range(4):
        code, text = _run("refine", short, str(tmp_path / "o.npz"), "--checkpoint", ckpt, "--batch", "2", "--shard", f"{i}/4")
        assert code == 0, text
    assert "holds no clips" in text and int(_arrays(tmp_path / "o.shard-3-of-4.npz")["clip_count"]) == 0
    shards = [str(tmp_path / f"o.shard-{i}-of-4.npz") for i in range(4)]
    code, text = _run("refine-merge", *shards, str(tmp_path / "merged.npz"))
    assert code == 0, text
    _assert_same_file(tmp_path / "merged.npz", tmp_path / "full.npz")


def test_shard_helpers(tmp_path):
    from morph_warp.errors import InputError
    from morph_warp.pipeline import shards

    assert shards.parse_shard("1/4") == (1, 4) and shards.parse_shard(" 0 / 1 ") == (0, 1)
    for bad in ("4/4", "-1/2", "1", "a/b", "0/0"):
        with pytest.raises(InputError, match="--shard"):
            shards.parse_shard(bad)
    assert shards.shard_from_env({}) is None and shards.shard_from_env({"RANK": "0"}) is None
    assert shards.shard_from_env({"RANK": "2", "WORLD_SIZE": "3"}) == (2, 3)
    with pytest.raises(InputError):
        shards.shard_from_env({"RANK": "3", "WORLD_SIZE": "3"})
    assert shards.local_device("cuda", {"LOCAL_RANK": "3"}) == "cuda:3"
    assert shards.local_device("cuda:1", {"LOCAL_RANK": "3"}) == "cuda:1" and shards.local_device("cpu", {}) == "cpu"
    # blocks of the batch size, round robin; every clip in exactly one shard
    assert [shards.shard_indices(7, i, 2, 2) for i in range(2)] == [[0, 1, 4, 5], [2, 3, 6]]
    assert shards.shard_indices(7, 1, 3, 256) == []
    parts = [shards.shard_indices(1000, i, 7, 16) for i in range(7)]
    assert sorted(sum(parts, [])) == list(range(1000))
    assert shards.shard_path(tmp_path / "out.npz", 2, 8) == tmp_path / "out.shard-2-of-8.npz"
    assert shards.shard_path(tmp_path / "bvh", 0, 2, directory=True) == tmp_path / "bvh" / "shard-0-of-2"


def test_bad_shard_argument_exits_2_with_one_line(runs, capsys, tmp_path):
    out = tmp_path / "never.npz"
    assert main(["refine", runs["inputs"][0], str(out), "--checkpoint", runs["common"][1], "--shard", "2/2"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("morph-warp refine: error: --shard:") and "\n" not in err, err
    assert not list(tmp_path.iterdir())


def test_sharded_refine_of_the_shared_clips_merges_to_the_unsharded_result(runs, shared_data, tmp_path):
    inputs = [str(shared_data / "mdm_dance"), str(shared_data / "mdm_text")]
    common = ["--checkpoint", runs["common"][1], "--batch", "4"]
    code, text = _run("refine", *inputs, str(tmp_path / "full.npz"), *common)
    assert code == 0, text
    for i in range(3):
        code, text = _run("refine", *inputs, str(tmp_path / "out.npz"), *common, "--shard", f"{i}/3")
        assert code == 0, text
    shards = [str(tmp_path / f"out.shard-{i}-of-3.npz") for i in range(3)]
    code, text = _run("refine-merge", *shards, str(tmp_path / "merged.npz"))
    assert code == 0 and "merged 14 clips from 3 shards" in text, text
    _assert_same_file(tmp_path / "merged.npz", tmp_path / "full.npz")
