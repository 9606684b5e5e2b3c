"""Output paths and files of the commands: unwritable outputs refused before any work (exit 2, one line, nothing
written), written files readable as open() would make them, bad devices and too-short clips refused in one line."""

import os
import stat
import sys

import numpy as np
import pytest

from morph_warp.assets import asset_path
from morph_warp.cli.main import main

SAMPLE = asset_path("samples/run_in_circle_results.npy")


def _one_line_error(capsys, *words) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, err
    return err


def test_atomic_files_get_the_mode_of_the_umask(tmp_path):
    from morph_warp.atomic import write_text_atomic

    old = os.umask(0o022)
    try:
        write_text_atomic(tmp_path / "a.txt", "x")
        os.umask(0o077)
        write_text_atomic(tmp_path / "b.txt", "y")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o644
    assert stat.S_IMODE((tmp_path / "b.txt").stat().st_mode) == 0o600


def test_check_writable_refuses_what_cannot_be_written_and_leaves_nothing(tmp_path):
    from morph_warp.cli.common import check_writable
    from morph_warp.errors import InputError

    afile = tmp_path / "afile"
    afile.write_text("")
    check_writable(tmp_path / "new" / "deeper" / "o.npz", "OUT")  # missing folders are made when it is written
    check_writable(tmp_path / "bvh", "--bvh", directory=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]  # the probe file is gone, no folder made
    for path, flag, directory, problem in ((afile / "o.npz", "OUT", False, "is not a directory"),
                                           (tmp_path, "OUT", False, "is a directory"),
                                           (afile, "--bvh", True, "is not a directory")):
        with pytest.raises(InputError, match=problem) as info:
            check_writable(path, flag, directory)
        assert flag in str(info.value) and "\n" not in str(info.value)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc takes no new files (even from root) on Linux")
def test_check_writable_refuses_a_folder_that_takes_no_files():
    from morph_warp.cli.common import check_writable
    from morph_warp.errors import InputError

    with pytest.raises(InputError, match="cannot write in /proc"):
        check_writable("/proc/o.npz", "OUT")


@pytest.mark.parametrize("extra", [[], ["--json", "{bad}/r.json"], ["--usd", "{bad}/u.usda"],
                                   ["--humanml3d", "{bad}/h"], ["--rerun", "{bad}/r.rrd"]])
def test_refine_refuses_an_unwritable_output_before_simulating(tmp_path, capsys, extra):
    afile = tmp_path / "afile"
    afile.write_text("")
    out = tmp_path / "o.npz" if extra else afile / "o.npz"
    args = [a.replace("{bad}", str(afile)) for a in extra]
    assert main(["refine", str(SAMPLE), str(out), "--device", "cpu", *args]) == 2
    _one_line_error(capsys, "is not a directory")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_eval_refuses_a_bad_device_a_short_clip_and_an_unwritable_json(tmp_path, capsys):
    assert main(["eval", str(SAMPLE), "--device", "nonsense"]) == 2
    _one_line_error(capsys, "--device", "nonsense")
    short = tmp_path / "short.npy"
    np.save(short, np.zeros((2, 22, 3), np.float32))
    assert main(["eval", str(short)]) == 2
    _one_line_error(capsys, "2 frames", "at least 4")
    afile = tmp_path / "afile"
    afile.write_text("")
    assert main(["eval", str(SAMPLE), "--json", str(afile / "m.json")]) == 2
    _one_line_error(capsys, "--json", "is not a directory")


def test_a_bad_device_names_this_machines_devices(capsys):
    from morph_warp.errors import InputError
    from morph_warp.devices import check_device

    with pytest.raises(InputError, match="this machine has") as info:
        check_device("nonsense")
    assert "privateuseone" not in str(info.value)


def test_doctor_refuses_an_unwritable_json_before_its_checks(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("")
    assert main(["doctor", "--json", str(afile / "d.json")]) == 2
    _one_line_error(capsys, "--json", "is not a directory")


def test_view_needs_a_display_on_linux():
    from morph_warp.cli.view_cmd import has_display

    assert not has_display({}, "linux")
    assert has_display({"DISPLAY": ":0"}, "linux") and has_display({"WAYLAND_DISPLAY": "wayland-0"}, "linux")
    assert has_display({}, "darwin") and has_display({}, "win32")


def test_help_says_each_default_once_and_none_for_required_flags(capsys):
    import re

    for argv in (["generate", "--help"], ["loop", "--help"], ["train", "--help"]):
        with pytest.raises(SystemExit):
            main(argv)
        text = " ".join(capsys.readouterr().out.split())
        assert not re.search(r"\(default: [^)]*\) \(default:", text), argv
        assert "(default: )" not in text
    with pytest.raises(SystemExit):
        main(["generate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: None)" not in text
    assert "--count N number of clips --seed" in text and "(default: 0)" in text


def test_humanml3d_export_writes_a_text_for_every_name_empty_without_a_condition(tmp_path):
    from morph_warp.motion.formats import read_motions
    from morph_warp.pipeline.refine_outputs import write_humanml3d

    clip = read_motions(SAMPLE)[0]
    written = write_humanml3d(tmp_path, [clip, clip.copy(condition="")], ["with", "without"])
    assert (tmp_path / "all.txt").read_text().split() == ["with", "without"]
    assert (tmp_path / "texts" / "with.txt").read_text().split("#")[0] == clip.condition != ""
    assert (tmp_path / "texts" / "without.txt").read_text() == ""
    assert {p.name for p in written} == {"with.npy", "without.npy", "with.txt", "without.txt", "all.txt"}


def test_a_shards_own_output_names_are_the_ones_checked(tmp_path, capsys):
    (tmp_path / "o.shard-1-of-2.npz").mkdir()  # where shard 1 of 2 of OUT would go
    assert main(["refine", str(SAMPLE), str(tmp_path / "o.npz"), "--device", "cpu", "--shard", "1/2"]) == 2
    _one_line_error(capsys, "o.shard-1-of-2.npz", "is a directory")


def test_check_writable_refuses_a_link_to_nothing_on_the_way(tmp_path):
    from morph_warp.cli.common import check_writable
    from morph_warp.errors import InputError

    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere" / "dir")
    for path, directory in ((tmp_path / "dangling" / "o.npz", False), (tmp_path / "dangling" / "bvh", True)):
        with pytest.raises(InputError, match="a link to nothing"):
            check_writable(path, "OUT", directory)
