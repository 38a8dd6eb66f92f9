"""``lanegame roads``: validate the roads, print their table
(:func:`lanegame.pipeline.roads.roads_table`) and, with ``--png``, draw them into a run
directory."""

from __future__ import annotations

import argparse

from ..fmt import fixed
from ..pipeline.roads import roads_table, unique_roads
from ..runio import run_directory
from ..scenarios import builtin_road_names, resolve_roads
from .options import add_out_options

# --help: what the command does and writes, then examples (docs/cli.md is built from these)
DESCRIPTION = """\
Checks roads and lists them: rows x lanes, regions, spawn probability, each lane's paved
share, the size of each road's exact model (states = car configurations x lanes x rows) and
the memory it is estimated to need, computed without building it. With no arguments it lists
every built-in road. Each item is a built-in road name, a suite name (its evaluation roads)
or a path to a road file (TOML, a SUMO .net.xml with terrain lane parameters, or a .sumocfg
scenario) or a suite file. Every road is checked before anything is written; --png DIR then
draws one terrain picture per road, DIR/<name>.png. `lanegame examples` shows where the
built-in files are and copies them out for editing.
"""

EPILOG = """\
examples:
  lanegame roads
  lanegame roads thesis --png runs/roads
  lanegame roads my_road.toml
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "roads", help="validate and list roads; draw them with --png",
        description=DESCRIPTION, epilog=EPILOG,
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

        with run_directory(args.png, "roads", setting="png", overwrite=args.overwrite) as rd:
            for road in roads:
                save_terrain_png(road, rd.staging / f"{road.name}.png")
        print(f"wrote {len(roads)} PNG file(s) to {rd.path}/")
    return 0

