"""Write assets/CHECKSUMS.sha256: the sha256 of every bundled asset file.

Usage: python scripts/update_checksums.py [--check] [--assets DIR]

Covers every file under the asset directory except ``__init__.py``, ``__pycache__`` and the checksum
file itself (``morph_warp.doctor.asset_files``). ``--check`` writes nothing and exits 1 when the file
on disk differs from what would be written. ``morph-warp doctor`` verifies the files against it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from morph_warp.atomic import write_text_atomic
from morph_warp.doctor import CHECKSUM_FILE, compute_checksums, format_checksums

ASSETS = Path(__file__).resolve().parents[1] / "assets"


def checksum_text(asset_dir: Path) -> str:
    """The checksum-file text the asset directory's current files give."""
    return format_checksums(compute_checksums(asset_dir))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only compare the checksum file with the files")
    parser.add_argument("--assets", type=Path, default=ASSETS, help=f"asset directory (default: {ASSETS})")
    args = parser.parse_args(argv)
    text = checksum_text(args.assets)
    out = args.assets / CHECKSUM_FILE
    if args.check:
        same = out.is_file() and out.read_text(encoding="utf-8") == text
        print(f"{out}: {'up to date' if same else 'differs from the asset files'}")
        return 0 if same else 1
    write_text_atomic(out, text)
    print(f"wrote {out} ({len(text.splitlines())} files)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
