"""scenarios.net: SUMO .net.xml networks read as roads with plain XML (no SUMO needed), in the
format ``lanegame sumo-net`` writes; the SUMO-built round trip is in tests/adapters/test_sumo.py."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from lanegame.errors import UserError
from lanegame.scenarios import discretise_net, load_road, resolve_roads
from lanegame.scenarios.net import grid_to_sumo_lane, sumo_to_grid_lane

# two rows of three lanes; SUMO lane 0 is the rightmost, so each row reads reversed
NET = """\
<net>
  <edge id=":n1_0" function="internal"><lane id=":n1_0_0" index="0"/></edge>
  <edge id="row2" from="n1" to="n2">
    <param key="region_length" value="2"/>
    <lane id="row2_0" index="0"><param key="terrain" value="0.5"/></lane>
    <lane id="row2_1" index="1"><param key="terrain" value="-1"/></lane>
    <lane id="row2_2" index="2"><param key="terrain" value="0.25"/></lane>
  </edge>
  <edge id="row1" from="n0" to="n1">
    <param key="region_length" value="2"/>
    <lane id="row1_0" index="0"><param key="terrain" value="-1"/></lane>
    <lane id="row1_1" index="1"><param key="terrain" value="0.5"/></lane>
    <lane id="row1_2" index="2"><param key="terrain" value="0.5"/></lane>
  </edge>
</net>
"""


@pytest.fixture
def net(tmp_path):
    path = tmp_path / "two.net.xml"
    path.write_text(NET)
    return path


def test_chain_order_and_mirrored_lanes(net):
    road = discretise_net(net)
    # rows follow the from/to chain (row1 first though it is listed second), lanes mirrored
    np.testing.assert_array_equal(road.terrain, [[0.5, 0.5, -1.0], [0.25, -1.0, 0.5]])
    assert (road.name, road.region_length, road.spawn_probability) == ("two", 2, 0.5)
    np.testing.assert_allclose(road.lane_weights, 1 / 3)
    assert load_road(str(net)) == road and resolve_roads([str(net)]) == [road]


def test_lane_maps_mirror():
    assert [grid_to_sumo_lane(k, 3) for k in range(3)] == [2, 1, 0]
    assert all(sumo_to_grid_lane(grid_to_sumo_lane(k, 4), 4) == k for k in range(4))


@pytest.mark.parametrize("old, new, message", [
    ('<param key="terrain" value="0.25"/>', '<param key="terrain" value="2"/>',
     r"edge row2 lane row2_2: terrain 2 outside \[-1, 1\]"),
    ('<param key="terrain" value="0.25"/>', '<param key="terrain" value="x"/>',
     r"edge row2 lane row2_2: terrain 'x' is not a number"),
    ('<param key="terrain" value="0.25"/>', "", r'edge row2 lane row2_2: no <param key="terrain">'),
    ('from="n0" to="n1"', 'from="n5" to="n6"', r"the edges do not form one chain"),
    ('<param key="region_length" value="2"/>\n    <lane id="row1_0"',
     '<param key="region_length" value="1"/>\n    <lane id="row1_0"',
     r"edges disagree on region_length"),
])
def test_bad_networks_name_the_place(tmp_path, old, new, message):
    assert NET.count(old) == 1
    path = tmp_path / "bad.net.xml"
    path.write_text(NET.replace(old, new))
    with pytest.raises(UserError, match=rf"^{path}: {message}"):
        discretise_net(path)


def test_reading_a_network_imports_no_simulator_nor_adapter(net):
    code = textwrap.dedent(f"""
        import sys
        from lanegame.scenarios import load_road
        road = load_road({str(net)!r})
        print(road.rows, sorted(m for m in sys.modules
                                if m.startswith(("lanegame.adapters", "libsumo", "sumolib"))))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "2 []"
