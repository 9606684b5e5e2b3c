from morph_warp.pipeline.names import unique_names


def test_unique_names_numbers_repeats_and_skips_taken_names():
    assert unique_names(["a", "b", "a", "a", "a_2"]) == ["a", "b", "a_2", "a_3", "a_2_2"]
    assert unique_names([]) == []


def test_file_stems_and_prim_names_stay_unique():
    from morph_warp.pipeline.refine_outputs import file_stems
    from morph_warp.pipeline.usd_export import prim_names

    assert file_stems(["walk/1", "walk 1", "", "..x"]) == ["walk_1", "walk_1_2", "clip0002", "x"]
    assert prim_names(["1a", "a-b", "a_b", ""]) == ["_1a", "a_b", "a_b_2", "clip"]
