from morph_warp.cli.main import main

raise SystemExit(main())
