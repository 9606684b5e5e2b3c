"""Write assets/smpl_humanoid.xml, the SMPL humanoid MJCF, from the skeleton and shape tables.

Usage: python scripts/make_humanoid.py [--check]

The output is deterministic; ``--check`` exits 1 (writing nothing) when the file on disk differs
from what the generator produces. tests/test_humanoid.py checks the same.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from morph_warp.sim.humanoid_asset import humanoid_spec, spec_to_mjcf

ASSET = Path(__file__).resolve().parents[1] / "assets" / "smpl_humanoid.xml"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only compare the file on disk with the generator output")
    parser.add_argument("--output", type=Path, default=ASSET, help=f"output path (default: {ASSET})")
    args = parser.parse_args(argv)
    spec = humanoid_spec()
    xml = spec_to_mjcf(spec)
    if args.check:
        same = args.output.is_file() and args.output.read_text() == xml
        print(f"{args.output}: {'up to date' if same else 'differs from the generator output'}")
        return 0 if same else 1
    args.output.write_text(xml)
    print(f"wrote {args.output}: {spec.body_count} bodies, {spec.shapes.count} geoms, {spec.total_mass_kg:.2f} kg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
