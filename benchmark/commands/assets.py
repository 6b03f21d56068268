"""``autoserl-bench assets build|check``: regenerate the task assets or verify them.

``build`` rebuilds the named assets (default: all) that are missing or stale — all of them with
``--force`` — showing a progress bar; ``check`` verifies every file against its manifest's sha256
and the parameters in ``benchmark/assets/specs.py``, and exits 1 naming each problem.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tqdm import tqdm

from benchmark.assets import ASSET_NAMES, AssetBuildError, build_asset, check_assets
from benchmark.assets.files import assets_root


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "assets", help="build or check the task assets (meshes, CoACD parts, URDFs, manifests)"
    )
    sub = parser.add_subparsers(dest="assets_command", metavar="ACTION")
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])

    build = sub.add_parser("build", help="rebuild missing or stale assets (all with --force)")
    build.add_argument(
        "names", nargs="*", metavar="NAME", help=f"assets ({', '.join(ASSET_NAMES)})"
    )
    build.add_argument("--force", action="store_true", help="rebuild even if up to date")
    build.add_argument(
        "--root",
        type=Path,
        default=None,
        help="folder to build into (default: the repository's assets/)",
    )
    build.set_defaults(func=run_build)

    check = sub.add_parser("check", help="verify the built assets against their manifests")
    check.add_argument("names", nargs="*", metavar="NAME", help="assets (default: all)")
    check.add_argument("--root", type=Path, default=None, help="folder to check")
    check.set_defaults(func=run_check)


def _names(names: list[str]) -> list[str]:
    unknown = [n for n in names if n not in ASSET_NAMES]
    if unknown:
        raise ValueError(f"unknown asset(s) {', '.join(unknown)}; known: {', '.join(ASSET_NAMES)}")
    return list(names) or list(ASSET_NAMES)


def run_build(args: argparse.Namespace) -> int:
    names = _names(args.names)
    root = args.root if args.root is not None else assets_root()
    todo = [n for n in names if args.force or check_assets([n], root)]
    for n in names:
        if n not in todo:
            print(f"{n}: up to date (use --force to rebuild)")
    failed = 0
    with tqdm(todo, desc="assets", unit="asset", disable=not todo) as bar:
        for name in bar:
            bar.set_postfix_str(name)
            try:
                result = build_asset(name, root)
            except AssetBuildError as exc:
                tqdm.write(f"{name}: FAILED: {exc}", file=sys.stderr)
                failed += 1
                continue
            q = result.manifest["quality"]
            extra = ""
            if "opening_intrusion_depth_mm" in q:
                extra = (
                    f", parts reach {q['opening_intrusion_depth_mm']:.3f} mm into the "
                    f"openings, inserted mate overlaps {q['inserted_mate_overlap_mm3']} mm³"
                )
            tqdm.write(f"{name}: {result.n_parts} convex parts in {result.seconds:.1f} s{extra}")
    print(f"assets in {root}")
    return 1 if failed else 0


def run_check(args: argparse.Namespace) -> int:
    names = _names(args.names)
    problems = check_assets(names, args.root)
    for p in problems:
        print(p, file=sys.stderr)
    if problems:
        print(
            f"{len(problems)} problem(s) in {len({p.name for p in problems})} asset(s)",
            file=sys.stderr,
        )
        return 1
    print(f"{len(names)} asset(s) up to date: {', '.join(names)}")
    return 0
