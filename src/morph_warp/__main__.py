from morph_warp.cli.main import run

run()
