"""``lanegame sumo-net ROAD --out DIR``: write a road as a SUMO network
(:func:`lanegame.adapters.sumo.write_road_net`: SUMO's own files, the one writer outside
:mod:`lanegame.evaluation`) into a run directory, checked to read back as
the road (:func:`lanegame.scenarios.net.discretise_net`)."""

from __future__ import annotations

import argparse
import time

import numpy as np

from ..adapters.sumo import sumo_geometry, write_road_net
from ..evaluation.files import write_sumo_net_manifest
from ..runio import run_directory
from ..scenarios import load_road
from ..scenarios.net import discretise_net

# --help: what the command does and writes, then examples (docs/cli.md is built from these)
DESCRIPTION = """\
Writes ROAD as a SUMO network: node and edge XML and the network netconvert builds from them,
DIR/<name>.net.xml. One edge per terrain row; each lane carries its terrain as
<param key="terrain"/>, and the edges carry the region length. SUMO numbers lanes from the
right: grid lane k of L is SUMO lane L - k. `lanegame roads DIR/<name>.net.xml` reads the
network back as the same road.
"""

EPILOG = """\
examples:
  lanegame sumo-net road6 --out runs/net
  lanegame roads runs/net/road6.net.xml
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sumo-net", help="write a road as a SUMO network (terrain as lane parameters)",
        description=DESCRIPTION, epilog=EPILOG)
    p.add_argument("road", metavar="ROAD", help="built-in road name or .toml road file")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--overwrite", action="store_true",
                   help="replace a previous run in the output directory as a whole")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    started = time.time()
    road = load_road(args.road)
    geometry = sumo_geometry()
    # the run-directory rule (lanegame.runio): written in a staging directory, then moved
    with run_directory(args.out, "sumo-net", overwrite=args.overwrite) as rd:
        net = write_road_net(road, rd.staging, geometry)
        back = discretise_net(net)  # the written network must read back as the road
        if not np.array_equal(back.terrain, road.terrain):  # pragma: no cover - self-check
            raise RuntimeError(f"{net}: terrain does not round-trip")
        write_sumo_net_manifest(rd.staging, road.name, geometry.as_dict(), net, started)
    net = rd.path / net.name
    print(f"{net}: {road.rows} edges x {road.lanes} lanes, "
          f"{geometry.row_length:g} m per row")
    return 0

