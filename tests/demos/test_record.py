"""``lanegame record``, headless: a key file posted as pygame events (``SDL_VIDEODRIVER=dummy``)
through the recording loop. Replaying the expert's actions as keys reproduces the expert's
highway set; Esc keeps the complete episodes; no display without ``--keys`` is one line."""

from __future__ import annotations

import numpy as np
import pytest

from lanegame import cli
from lanegame.errors import UserError

pytestmark = pytest.mark.highway
pytest.importorskip("minari")  # the demos extra; highway-env itself is the marker's

from lanegame.demos import load  # noqa: E402
from lanegame.demos.drive import DriveConfig, drive_demos  # noqa: E402
from lanegame.demos.record import (  # noqa: E402
    RecordConfig,
    keys_from_actions,
    parse_keys,
    record,
)
from lanegame.scenarios import load_road  # noqa: E402

FIELDS = ("episode", "step", "lane", "row", "cars", "action", "features", "collision",
          "final_lane", "final_row", "final_cars")


@pytest.fixture(autouse=True)
def headless(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setattr(cli, "_COMMANDS", ("lanegame.cli.record",))


def test_key_file_replaying_the_expert_reproduces_its_set(tmp_path, capsys):
    road = load_road("R3")
    expert = drive_demos(road, DriveConfig(backend="highway", episodes=2, steps=60, seed=2))
    assert (expert.action != 1).sum() > 5  # the expert does change lanes here
    keys = tmp_path / "keys.txt"
    keys.write_text(keys_from_actions(expert.action))
    code = cli.main(["record", "R3", "--keys", str(keys), "--episodes", "2", "--steps", "60",
                     "--seed", "2", "--out", str(tmp_path / "rec")])
    out, err = capsys.readouterr()
    assert code == 0, err
    got = load(tmp_path / "rec")
    for f in FIELDS:
        assert np.array_equal(getattr(got, f), getattr(expert, f)), f
    assert got.source["human"] is True and got.source["backend"] == "highway"


def test_held_keys_and_esc_keep_complete_episodes(tmp_path):
    keys = tmp_path / "keys.txt"
    # hold Up (left) from 2 s to 6 s; Esc during the second episode (decision 15 of 10 + 10)
    keys.write_text("2 hold-left\n6 release\n15 esc  # quit\n")
    road = load_road("R1")
    d = record(road, RecordConfig(episodes=3, steps=10, seed=0, keys=str(keys)))
    assert d.n_episodes == 1 and d.n_steps == 10
    assert d.meta["stopped"] == [1, 5]
    a = d.action
    assert a[2:6].tolist() == [0, 0, 0, 0] and set(a[:2]) == {1} and set(a[6:]) == {1}


def test_close_event_ends_the_session(tmp_path, capsys):
    keys = tmp_path / "keys.txt"
    keys.write_text("0 close\n")
    code = cli.main(["record", "R1", "--keys", str(keys), "--out", str(tmp_path / "r")])
    _, err = capsys.readouterr()
    assert code == 2 and "no episode was completed" in err
    assert not (tmp_path / "r").exists()


def test_no_display_names_keys(tmp_path, capsys, monkeypatch, one_line_error):
    monkeypatch.delenv("SDL_VIDEODRIVER")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    code = cli.main(["record", "R1", "--out", str(tmp_path / "r")])
    one_line_error(code, capsys.readouterr()[1], "no display", "--keys")


def test_bad_key_file(tmp_path):
    p = tmp_path / "k.txt"
    p.write_text("1 left\n2 jump\n")
    with pytest.raises(UserError, match=r"line 2: unknown key 'jump'"):
        parse_keys(p)
    p.write_text("x left\n")
    with pytest.raises(UserError, match="line 1: 'x' is not a time"):
        parse_keys(p)


def test_window_draws_terrain_and_the_step_line():
    # the window's drawing under SDL's dummy driver (a display surface without a screen)
    import pygame

    from lanegame.adapters import highway as hw
    from lanegame.demos.record import _Window

    pygame.display.init()
    try:
        env = hw.make_env(load_road("R3"))
        env.reset(seed=0)
        window = _Window(env)
        window.draw(0, 3, 7, 200, 1)
        frame = pygame.surfarray.array3d(env.viewer.screen).swapaxes(0, 1)
        assert frame.shape[:2] == (env.config["screen_height"], env.config["screen_width"])
        # the terrain blend puts both green (paved) and brown (unpaved) on the road
        r, g, b = (frame[..., i].astype(int) for i in range(3))
        assert np.any((g > r + 20) & (g > b + 20)) and np.any((r > g + 20) & (g > b + 10))
        assert np.all(frame[4:20, 6:200] >= 0) and (frame[4:20, 6:200] < 100).any()  # text
        env.close()
    finally:
        pygame.display.quit()


def test_window_session_runs_the_same_loop(monkeypatch):
    # the interactive path (window, pacing) on SDL's dummy driver: no key pressed = stay
    import lanegame.demos.record as R

    monkeypatch.setattr(R, "has_display", lambda: True)
    d = record(load_road("R1"), RecordConfig(episodes=1, steps=5, fps=60))
    assert d.n_steps == 5 and d.action.tolist() == [1] * 5
    assert d.source["keys"] is None and d.source["human"] is True


def test_key_files_are_text_in_time_order(tmp_path):
    """Presses at one time keep their order; a byte-order mark is no press; a press before
    the line above it, or a binary file, is refused naming the file and the line."""
    keys = tmp_path / "k.txt"
    keys.write_bytes(b"\xef\xbb\xbf1 left\n1 right  # same time: in file order\n\n3 esc\n")
    assert parse_keys(keys) == [(1.0, "left"), (1.0, "right"), (3.0, "esc")]
    keys.write_text("1 left\n4 right\n2 left\n")
    with pytest.raises(UserError, match=r"k\.txt: line 3: time 2 is before line 2's 4"):
        parse_keys(keys)
    keys.write_bytes(b"1 left\n2 ri\xffght\n")
    with pytest.raises(UserError, match=r"k\.txt: line 2: byte 11 \(0xff\) is not text"):
        parse_keys(keys)
