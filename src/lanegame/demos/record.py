"""A person drives: ``lanegame record ROAD --backend highway --out DIR``.

The road is :class:`lanegame.adapters.highway.TerrainHighwayEnv` (highway-env with the road's
terrain; docs/model.md section 8) in highway-env's own window (``EnvViewer``), with the
terrain blended onto the lanes (green paved, brown unpaved) and the episode and step shown
above the road. Keys are read through highway-env's own manual-control mapping
(``highway_env.envs.common.graphics.EventHandler`` for a lateral-only
``DiscreteMetaAction``): **Up** = change to the lane on the left (LANE_LEFT), **Down** = the
lane on the right (LANE_RIGHT), nothing = stay. Each grid decision (one per
``Geometry.decision_period`` of simulated time) takes the key pressed since the previous
decision, else the key held, else stay; the ego then drives exactly as the adapter drives a
policy (:func:`lanegame.adapters.base.drive`: a crash is counted and the drive goes on with
the traffic ahead carried over). **Esc** or closing the window ends the session; the
episodes completed so far are kept (the set is written when the session ends, into the run
directory's staging directory and moved into place: :mod:`lanegame.runio`).

**Headless** (tests, scripted sessions): ``--keys FILE`` posts timed key presses into
pygame's event queue with ``SDL_VIDEODRIVER=dummy``, and the same loop reads them back
through the same handler; nothing is drawn. The file is text with one press per line, in
time order, ``TIME KEY``:
``TIME`` in seconds of simulated time since the session began (decision ``i`` of the session
happens at ``i * decision_period``; a press is seen by the first decision at or after it),
``KEY`` one of ``left`` (Up), ``right`` (Down), ``hold-left`` / ``hold-right`` (key down
until a ``release``), ``release``, ``esc`` and ``close`` (the window's close button). ``#``
starts a comment. :func:`keys_from_actions` writes such a file from a sequence of grid
actions (e.g. a policy's, to replay it).

Seeding: episode ``e`` meets the traffic of ``lanegame demos ROAD --backend highway`` episode
``e`` with the same ``--seed`` (:func:`lanegame.demos.drive.episode_seeds`), so replaying the
expert's actions as keys reproduces the expert's set.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SettingError, UserError
from ..grid.space import LEFT, RIGHT, STAY, car_space, next_lane_map
from ..road import Road
from ..traffic import DEFAULT_TRAFFIC, Traffic
from .format import Demonstrations

__all__ = ["KEYS", "RecordConfig", "has_display", "keys_from_actions", "parse_keys", "record"]

#: key-file names -> what they post (pygame key names; "close" is the window's QUIT event)
KEYS = ("left", "right", "hold-left", "hold-right", "release", "esc", "close")


@dataclass(frozen=True)
class RecordConfig:
    """Settings of ``lanegame record``.

    episodes: episodes to record [1]
    steps: decisions per episode [steps] (one per second of simulated time)
    seed: master seed (traffic as ``lanegame demos ROAD --backend highway --seed``)
    keys: a key file (headless) or None (the window and the keyboard)
    fps: decisions per second of wall-clock time in the window (the person's pace; the
        simulated time is one ``decision_period`` per decision whatever the pace)
    traffic: highway-env traffic mode (lanegame.traffic)
    """

    episodes: int = 3
    steps: int = 200
    seed: int = 0
    keys: str | None = None
    fps: float = 1.0
    traffic: Traffic = DEFAULT_TRAFFIC


# -- key files -----------------------------------------------------------------------------------
def parse_keys(path: str | os.PathLike) -> list[tuple[float, str]]:
    """The presses of a key file as ``(time [s], key)``, in the file's order, which must be
    time order (presses at one time keep their order). Anything else (not text, a line that
    is not ``TIME KEY``, a time before the line above's) is a one-line :class:`UserError`
    naming the file and the line."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise UserError(f"{path}: {exc.strerror or exc}") from None
    bad = raw.find(b"\0")  # a NUL byte, or the first byte that is not UTF-8: binary
    try:
        text = raw.decode("utf-8-sig")  # a byte-order mark (some editors write one) is no press
    except UnicodeDecodeError as exc:
        bad = exc.start if bad < 0 else min(bad, exc.start)
    if bad >= 0:
        at = raw[:bad].count(b"\n") + 1
        raise UserError(f"{path}: line {at}: byte {bad} "
                        f"(0x{raw[bad]:02x}) is not text: a key file is UTF-8 text of "
                        f"'TIME KEY' lines")
    out: list[tuple[float, str]] = []
    previous: tuple[float, int] | None = None  # the time and line of the press before
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 2:
            raise UserError(f"{path}: line {n}: expected 'TIME KEY', got {line!r}")
        try:
            t = float(parts[0])
        except ValueError:
            raise UserError(f"{path}: line {n}: {parts[0]!r} is not a time in "
                            f"seconds") from None
        if not np.isfinite(t) or t < 0:
            raise UserError(f"{path}: line {n}: time {parts[0]} must be >= 0")
        if parts[1] not in KEYS:
            raise UserError(f"{path}: line {n}: unknown key {parts[1]!r} (keys: "
                            f"{', '.join(KEYS)})")
        if previous is not None and t < previous[0]:
            # a press before the one above it: a file edited by hand, or lines swapped
            raise UserError(f"{path}: line {n}: time {parts[0]} is before line "
                            f"{previous[1]}'s {previous[0]:g} (presses go in time order)")
        previous = (t, n)
        out.append((t, parts[1]))
    return out


def keys_from_actions(actions: Iterable[int], period: float = 1.0) -> str:
    """A key file that replays grid ``actions`` (0 left, 1 stay, 2 right), one decision per
    ``period`` seconds: a ``left`` / ``right`` press at each changing decision's time."""
    lines = ["# time [s] key: one press per lane change (lanegame record --keys)"]
    for i, a in enumerate(actions):
        if a == LEFT:
            lines.append(f"{i * period:g} left")
        elif a == RIGHT:
            lines.append(f"{i * period:g} right")
    return "\n".join(lines) + "\n"


# -- the display ---------------------------------------------------------------------------------
def has_display() -> bool:
    """Whether a window can be opened (an X11 or Wayland display, or not Linux)."""
    import platform

    if os.environ.get("SDL_VIDEODRIVER") == "dummy":
        return False
    if platform.system() == "Linux":
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


class _KeyCapture:
    """The key handling of a session: highway-env's ``EventHandler`` maps the key events to a
    ``DiscreteMetaAction``'s actions; this action type records them instead of steering (the
    grid decision is taken at the decision time)."""

    def __init__(self):
        import pygame
        from highway_env.envs.common.action import DiscreteMetaAction
        from highway_env.envs.common.graphics import EventHandler

        class Capture(DiscreteMetaAction):
            # lateral only, as TerrainHighwayEnv's action type; act() records the index
            def __init__(self):
                self.lateral, self.longitudinal = True, False
                self.actions = self.ACTIONS_LAT
                self.actions_indexes = {v: k for k, v in self.actions.items()}
                self.pressed: int | None = None

            def act(self, action):
                self.pressed = int(action)

        self.pygame = pygame
        self.handler = EventHandler
        self.capture = Capture()
        self.held: int | None = None
        self.quit = False
        self._up, self._down = pygame.K_UP, pygame.K_DOWN

    def handle(self, event) -> None:
        pg = self.pygame
        if event.type == pg.QUIT or (event.type == pg.KEYDOWN and event.key == pg.K_ESCAPE):
            self.quit = True
            return
        self.handler.handle_event(self.capture, event)  # highway-env's own key mapping
        if event.type == pg.KEYDOWN and event.key in (self._up, self._down):
            self.held = LEFT if event.key == self._up else RIGHT
        elif event.type == pg.KEYUP and event.key in (self._up, self._down):
            self.held = None

    def decision(self) -> int:
        """The grid action of this decision: the key pressed since the last one, else the key
        held, else stay; clears the press."""
        for event in self.pygame.event.get():
            self.handle(event)
        a, self.capture.pressed = self.capture.pressed, None
        if a is None:
            a = self.held if self.held is not None else STAY
        return int(a)


class _KeyFile:
    """Posts a key file's presses into pygame's event queue as the session's time passes."""

    def __init__(self, presses: list[tuple[float, str]]):
        import pygame

        self.pygame = pygame
        self.presses = presses
        self.i = 0

    def post_until(self, t: float) -> None:
        pg = self.pygame
        key = {"left": pg.K_UP, "right": pg.K_DOWN, "hold-left": pg.K_UP,
               "hold-right": pg.K_DOWN}
        while self.i < len(self.presses) and self.presses[self.i][0] <= t + 1e-9:
            name = self.presses[self.i][1]
            self.i += 1
            if name == "close":
                pg.event.post(pg.event.Event(pg.QUIT))
            elif name == "esc":
                pg.event.post(pg.event.Event(pg.KEYDOWN, key=pg.K_ESCAPE))
            elif name == "release":
                for k in (pg.K_UP, pg.K_DOWN):
                    pg.event.post(pg.event.Event(pg.KEYUP, key=k))
            else:
                pg.event.post(pg.event.Event(pg.KEYDOWN, key=key[name]))
                if not name.startswith("hold-"):
                    pg.event.post(pg.event.Event(pg.KEYUP, key=key[name]))


class _Window:
    """highway-env's window with the terrain and the episode/step line drawn on it."""

    def __init__(self, env):
        import pygame

        self.pygame = pygame
        self.env = env
        env.config["offscreen_rendering"] = False  # the viewer opens its window
        env.render_mode = "rgb_array"  # frames come back to be drawn on with the terrain
        from highway_env.envs.common.graphics import EnvViewer

        try:
            env.viewer = EnvViewer(env)
        except pygame.error as exc:
            raise UserError(f"no window for highway-env ({exc}); record headless with --keys "
                            f"FILE") from None
        # the window is open; from now on the viewer draws off screen, so that its render()
        # neither flips the window nor consumes the key events (its EventHandler would steer
        # the ego in the middle of a decision): the session's loop reads them
        env.viewer.offscreen = True
        pygame.display.set_caption("lanegame record: Up = left lane, Down = right lane, "
                                   "Esc = quit")
        self.font = pygame.font.Font(None, 22)

    def draw(self, episode: int, episodes: int, step: int, steps: int, collisions: int
             ) -> None:
        pg = self.pygame
        frame = self.env.render_with_terrain()  # (H, W, 3)
        screen = self.env.viewer.screen
        surf = pg.surfarray.make_surface(np.swapaxes(frame, 0, 1))
        screen.blit(surf, (0, 0))
        text = (f"episode {episode + 1}/{episodes}  step {step}/{steps}  collisions "
                f"{collisions}   green = paved, brown = unpaved")
        screen.blit(self.font.render(text, True, (0, 0, 0), (255, 255, 255)), (6, 4))
        pg.display.flip()


# -- the session ---------------------------------------------------------------------------------
@dataclass
class _Controls:
    """What drives a recording's decisions: the key state, the key file's feeder (headless)
    or the window, the clock, the decision period [s] and the decisions so far (the key
    file's clock)."""

    keys: Any
    feeder: Any
    window: Any
    clock: Any
    period: float
    decision: int = 0


def _record_episode(session, road: Road, cfg: RecordConfig, e: int, seed: int,
                    c: _Controls) -> tuple[dict[str, list], int, int | None]:
    """Episode ``e``, reset with ``env_seed(seed)``: its records (``lane``, ``row``,
    ``cars``, ``action``, ``collision``), its collisions and the step Esc / a closed window
    stopped it at (None: complete)."""
    from ..adapters.geometry import to_config
    from ..seeds import env_seed

    N = road.rows
    space = car_space(road.lanes, road.region_length)
    nxt = next_lane_map(road.lanes)
    session.reset(seed=env_seed(seed))
    ep: dict[str, list] = {k: [] for k in ("lane", "row", "cars", "action", "collision")}
    collisions = 0
    for t in range(cfg.steps + 1):  # the last observation closes the episode
        obs = session.observe()
        lane, row = int(obs.lane), int(obs.row) % N
        ep["lane"].append(lane)
        ep["row"].append(row)
        ep["cars"].append(space.configs[to_config(space, obs.cars, obs.dx)])
        if t == cfg.steps:
            break
        if c.window is not None:
            c.window.draw(e, cfg.episodes, t, cfg.steps, collisions)
            c.clock.tick(cfg.fps)
        if c.feeder is not None:
            c.feeder.post_until(c.decision * c.period)
        action = c.keys.decision()
        if c.keys.quit:
            return ep, collisions, t
        collided, done = session.act(action)
        c.decision += 1
        collisions += bool(collided)
        ep["action"].append(action)
        ep["collision"].append(bool(collided))
        if done:  # as lanegame.adapters.base.drive goes on (continue, traffic kept)
            session.reset(seed=None, start_row=(row + 1) % N,
                          start_lane=int(nxt[lane, action]))
    return ep, collisions, None


def record(road: Road, cfg: RecordConfig, progress: bool = False) -> Demonstrations:
    """Record ``cfg.episodes`` episodes of ``cfg.steps`` decisions driven by a person (or a key
    file) on highway-env; returns the set of the episodes completed before Esc / the window
    closed (module docstring). A missing display without a key file is a one-line
    :class:`SettingError` of ``keys``."""
    headless = cfg.keys is not None
    presses = parse_keys(cfg.keys) if cfg.keys is not None else []
    video = os.environ.get("SDL_VIDEODRIVER")
    if headless:
        os.environ["SDL_VIDEODRIVER"] = "dummy"  # restored when the session ends
    elif not has_display():
        raise SettingError("keys", "no display for highway-env's window (DISPLAY is not set); "
                                   "record headless with a key file (timed key presses)")
    from ..adapters.registry import get_backend
    from .drive import episode_seeds

    backend = get_backend("highway")
    hw = backend.load()
    options = None if cfg.traffic == DEFAULT_TRAFFIC else backend.options(cfg.traffic)
    import pygame

    pygame.display.init()
    session = hw.ADAPTER.session(road, options)
    env = session.env
    controls = _Controls(_KeyCapture(), _KeyFile(presses) if headless else None,
                         None if headless else _Window(env), pygame.time.Clock(),
                         env.geometry.decision_period)
    seeds = episode_seeds(cfg.seed, cfg.episodes)
    episodes: list[dict] = []
    stopped: tuple[int, int] | None = None
    try:
        for e in range(cfg.episodes):
            ep, collisions, at = _record_episode(session, road, cfg, e, int(seeds[e]),
                                                 controls)
            if at is not None:
                stopped = (e, at)
                break
            episodes.append(ep)
            if progress:
                print(f"episode {e + 1}/{cfg.episodes}: {cfg.steps} steps, {collisions} "
                      f"collision(s)")
    finally:
        hw.ADAPTER.close_session(session)
        pygame.display.quit()
        if headless:
            if video is None:
                os.environ.pop("SDL_VIDEODRIVER", None)
            else:
                os.environ["SDL_VIDEODRIVER"] = video
    if stopped is not None and progress:
        print(f"stopped in episode {stopped[0] + 1} at step {stopped[1]}: that episode is "
              f"not kept; {len(episodes)} complete episode(s) recorded")
    source = {"kind": "human", "policy": "human", "backend": "highway",
              "traffic": cfg.traffic.spec(), "human": True,
              "keys": str(Path(cfg.keys).resolve()) if cfg.keys else None, "trajectory": None}
    return Demonstrations.from_episodes(road, episodes, source, cfg.seed,
                                        {"requested_episodes": cfg.episodes,
                                         "stopped": list(stopped) if stopped else None,
                                         "recorded_at": time.strftime("%Y-%m-%dT%H:%M:%S")})
