"""The ``rhf-opt`` command line: parse, call the Python API, print or write files."""

from __future__ import annotations

import argparse
import json
import sys

from . import __version__
from .errors import FormationError, MissionError


def _cmd_info(args) -> int:
    from .shapes import SHAPES, named_shape
    from .topology import viable_leader_sets, viable_role_permutations

    r = named_shape(args.shape, args.size)
    n, d = r.shape
    n_l = d + 1 if args.leaders is None else args.leaders
    sets = viable_leader_sets(r, n_l)
    perms = viable_role_permutations(r)
    info = {
        "shape": args.shape,
        "description": SHAPES[args.shape][2],
        "agents": n,
        "dimension": d,
        "nominal": r.round(6).tolist(),
        "n_leaders": n_l,
        "viable_leader_sets": [list(s) for s in sets],
        "role_permutations": [list(p) for p in perms],
    }
    if args.json:
        print(json.dumps(info))
        return 0
    print(f"rhf-opt {__version__}")
    print(f"shape {args.shape}: {info['description']}; {n} agents in R^{d}")
    for i, row in enumerate(info["nominal"]):
        print(f"  slot {i}: {row}")
    print(f"viable leader sets of {n_l} (Theorem 1): {len(sets)} of {_binom(n, n_l)}")
    for s in sets:
        print(f"  {list(s)}")
    print(f"viable role permutations (Theorem 2, affine symmetries): {len(perms)}")
    for p in perms:
        print(f"  {list(p)}")
    return 0


def _binom(n: int, k: int) -> int:
    from math import comb

    return comb(n, k)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rhf-opt", description="Plan affine drone formations with hierarchical reorganization."
    )
    parser.add_argument("--version", action="version", version=f"rhf-opt {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("info", help="viable leader sets and role permutations of a bundled shape")
    p.add_argument("shape", help="a bundled shape: triangle, square, pentagon, hexagon, zhao7, pyramid")
    p.add_argument("--size", type=float, default=None, help="side length (default: the shape's own)")
    p.add_argument("--leaders", type=int, default=None, help="leader-set size (default d+1)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_info)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (FormationError, MissionError) as exc:
        print(f"rhf-opt: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
