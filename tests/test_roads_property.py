"""Property: ``lanegame roads FILE`` either lists the road or refuses it with one line.

Hypothesis writes road files, well-formed and not (keys missing or of the wrong type, lane
counts and region lengths out of range, terrain rows of other widths, unknown cells, numbers
outside [-1, 1], random text) and random bytes; for every one the command exits 0 with the
road's name in its listing, or exits 2 with exactly one ``lanegame: error:`` line, and never
shows a traceback. The example counts keep it to a few seconds.
"""

from __future__ import annotations

import contextlib
import io
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lanegame import cli

CELLS = st.sampled_from([".", "#", ".", "#", "0.5", "-1", "0", "2", "x", " ", "1e9", "nan"])
NAMES = st.one_of(st.from_regex(r"[A-Za-z][A-Za-z0-9_]{0,8}", fullmatch=True),
                  st.text(max_size=6))


GOOD_CELLS = st.sampled_from([".", "#", "0.5", "-1", "0", "0.25"])


@st.composite
def road_text(draw) -> str:
    """``(good, text)``: about half well-formed roads (which must be listed), half with faults."""
    good = draw(st.booleans())
    if good:
        lanes, d = draw(st.integers(2, 6)), draw(st.integers(2, 5))
        rows, width, cells = d * draw(st.integers(1, 3)), lanes, GOOD_CELLS
    else:
        lanes, d = draw(st.integers(-1, 7)), draw(st.integers(-1, 6))
        rows = draw(st.integers(0, 12))
        width = draw(st.sampled_from([max(lanes, 1), draw(st.integers(1, 8))]))
        cells = CELLS
    compact = good and draw(st.booleans())  # "#..#" rather than "# . . #"
    row_cells = st.sampled_from([".", "#"]) if compact else cells
    terrain = "\n".join(("" if compact else " ").join(
        draw(st.lists(row_cells, min_size=width, max_size=width))) for _ in range(rows))
    name = draw(st.from_regex(r"[A-Za-z][A-Za-z0-9_]{0,8}", fullmatch=True) if good else NAMES)
    fields = {
        "name": '"' + name.replace("\\", "").replace('"', "") + '"',
        "lanes": str(lanes),
        "region_length": str(d),
        "spawn_probability": draw(st.sampled_from(["0.5", "0", "1"] if good else
                                                  ["0.5", "1.5", "-0.1", '"half"'])),
        "terrain": f'"""\n{terrain}\n"""',
    }
    if draw(st.booleans()):
        n = lanes if good else draw(st.integers(0, 8))
        fields["lane_weights"] = "[" + ", ".join(["1"] * n) + "]"
    dropped = set() if good else draw(st.sets(st.sampled_from(sorted(fields)), max_size=1))
    lines = [f"{k} = {v}" for k, v in fields.items() if k not in dropped]
    if not good and draw(st.booleans()):
        lines.append(draw(st.sampled_from(["extra = 1", "[table]", "lanes = 3", "= 2"])))
    return good, "\n".join(lines) + "\n"


def _roads(data: bytes) -> tuple[int, str, str]:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "road.toml"
        path.write_bytes(data)
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = cli.main(["roads", str(path)])
    return code, out.getvalue(), err.getvalue()


def _check(data: bytes, good: bool = False) -> None:
    code, out, err = _roads(data)
    if good:  # a well-formed road is listed
        assert code == 0, err
    assert "Traceback" not in err and "internal error" not in err, err
    if code == 0:
        assert err == "" and "road.toml" in out
    else:
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and lines[0].startswith("lanegame: error: "), err


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(road_text())
def test_generated_road_files(case):
    good, text = case
    _check(text.encode(), good)


@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes(data):
    _check(data)


def test_a_good_road_is_listed():
    code, out, _ = _roads(b'name = "ok"\nlanes = 3\nregion_length = 2\nspawn_probability = 0.5\n'
                          b'terrain = """\n#..\n..#\n"""\n')
    assert code == 0 and "ok" in out and "2 x 3" in out
