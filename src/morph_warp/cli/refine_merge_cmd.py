"""``morph-warp refine-merge SHARD... OUT``: join the shard files of a sharded refine into one output."""

from __future__ import annotations

import argparse

HELP = "merge the shard files of a sharded refine (refine --shard I/N, or under torchrun) into one refine output"

DESCRIPTION = HELP + """.

Checks that the shards are one complete run (the same shard count N, every shard 0..N-1 given
exactly once, the same inputs, tau, checkpoint, seed, batch and up axis recorded in their metadata),
puts the clips back in their global order and writes OUT atomically: the same file as an unsharded
refine with the same --batch (module morph_warp.pipeline.shards). Exit 2 with one line when a shard
is missing, duplicated or from another run."""


def add_parser(sub) -> None:
    p = sub.add_parser("refine-merge", help=HELP, description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("shards", nargs="+", metavar="SHARD", help="the shard files, OUT.shard-I-of-N.npz (any order)")
    p.add_argument("out", metavar="OUT", help="the merged refine output, a .npz (written atomically)")
    p.set_defaults(func=run)


def run(args) -> int:
    from morph_warp.pipeline.shards import merge_shards

    path, clips = merge_shards(args.shards, args.out)
    print(f"merged {clips} clips from {len(args.shards)} shards into {path}")
    return 0
