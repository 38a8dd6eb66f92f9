"""``lanegame roads``: validate the roads, print their table
(:func:`lanegame.pipeline.roads.roads_table`) and, with ``--png``, draw them into a run
directory."""

from __future__ import annotations

import argparse

from ..fmt import fixed
from ..pipeline import roads as pipeline
from ..pipeline.roads import roads_table, unique_roads
from ..runio import run_directory
from ..scenarios import builtin_road_names, resolve_roads
from .options import add_out_options


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "roads", help="validate and list roads; draw them with --png",
        description=pipeline.__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("items", nargs="*", metavar="NAME|FILE|SUITE",
                   help="built-in road or suite name, or a .toml road/suite file "
                        "(default: all built-in roads)")
    p.add_argument("--png", metavar="DIR", help="write one terrain PNG per road into DIR")
    add_out_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    roads = unique_roads(resolve_roads(args.items or builtin_road_names()))
    table = roads_table(roads)
    print(table.to_string(index=False, float_format=fixed(2), na_rep="-"))
    print("lane k: fraction of the lane's cells that are paved (terrain > 0); states, memory: "
          "the exact model's states and estimated peak memory")
    from ..scenarios.sumocfg import describe_network_road  # SUMO networks: the rows seen

    for road in roads:
        for line in describe_network_road(road):
            print(line)
    if args.png is not None:
        from ..evaluation.figures import save_terrain_png  # matplotlib only when drawing

        with run_directory(args.png, "roads", option="--png", overwrite=args.overwrite) as rd:
            for road in roads:
                save_terrain_png(road, rd.staging / f"{road.name}.png")
        print(f"wrote {len(roads)} PNG file(s) to {rd.path}/")
    return 0

