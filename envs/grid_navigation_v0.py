"""Grid navigation for several robots: the world of the OSE-ARL paper as a PettingZoo env.

| Import             | `from envs import grid_navigation_v0`                           |
|--------------------|-----------------------------------------------------------------|
| Actions            | Discrete                                                        |
| Parallel API       | Yes (native; `env()` is the AEC conversion)                     |
| Manual Control     | No                                                              |
| Agents             | `agents = ['robot_0', ..., 'robot_{n-1}']` (the map's digits)   |
| Agents             | 3 on `paper`, 2 on `corridor`, 4 on `rooms`                     |
| Action Shape       | ()                                                              |
| Action Values      | Discrete(5): 0 N, 1 S, 2 W, 3 E, 4 STAY                         |
| Observation Shape  | ()                                                              |
| Observation Values | Discrete(H * W): the robot's own cell `row * W + col`           |
| State Shape        | (H, W) int8                                                     |
| State Values       | 0 free, 1 obstacle, 2 goal, 3 + i robot i                       |
| Registered as      | `pettingzoo.make("parallel", "ose/GridNavigation-v0")`          |

Every live robot moves at once; the move/collision rule is :func:`envs.core.resolve_moves`
(SPEC section 1), called by :meth:`raw_env.step` and by every other engine, so there is one
source of truth for it.
"""

from __future__ import annotations

import operator
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils import parallel_to_aec, wrappers

from envs.core import (
    N_ACTIONS,
    Action,
    Cell,
    action_targets,
    neighbours,
    resolve_moves,
    step_rewards,
)
from envs.maps import GridMap, load_map
from envs.palette import FREE_COLOUR, GOAL_COLOUR, OBSTACLE_COLOUR, robot_colour

#: Side of one grid cell in ``rgb_array`` frames, in pixels.
CELL_PIXELS = 16

metadata = {
    "name": "grid_navigation_v0",
    "render_modes": ["ansi", "rgb_array"],
    "is_parallelizable": True,
    "render_fps": 4,
}


def parallel_env(**kwargs: Any) -> raw_env:
    """The native parallel environment; keyword arguments as for :class:`raw_env`."""
    return raw_env(**kwargs)


def env(**kwargs: Any) -> wrappers.OrderEnforcingWrapper:
    """The AEC environment: robots act one after the other, the world steps after the last.

    Action checks happen in the parallel env (its messages name the robot and the fix), so a
    bad action surfaces when the last live robot of the cycle has acted.
    """
    return wrappers.OrderEnforcingWrapper(parallel_to_aec(raw_env(**kwargs)))


class raw_env(ParallelEnv):
    """Several robots look for one goal on a grid, all moving at once (OSE-ARL, 2014).

    ## Description
    A rectangular grid of free cells, obstacles and goals. Every robot starts on its own cell
    and has to reach a goal; the robots move simultaneously and never share a tile. A robot
    that reaches the goal leaves the grid, freeing the goal for the others. The built-in map
    ``"paper"`` is our reconstruction of the paper's world (its figures are lost): 10 x 10, a
    pocket of nine obstacles around the goal open only from below, three robots::

        0........1
        ..........
        ..........
        ...###....
        ...#G#....
        ...#.#....
        ...#.#....
        ..........
        ..........
        .........2

    ## Action Space
    ``Discrete(5)`` per robot (:class:`envs.core.Action`): 0 N (row - 1), 1 S (row + 1),
    2 W (col - 1), 3 E (col + 1), 4 STAY. Actions are Python or numpy integers.

    ## Observation Space
    ``Discrete(H * W)``: the robot's own cell ``row * W + col`` as a numpy ``int64`` scalar
    (the paper's S = {p_agent}). A robot does not observe the others.

    ## State
    ``state()`` is the whole grid, ``(H, W)`` int8: 0 free, 1 obstacle, 2 goal, 3 + i robot i
    (finished robots are gone). ``state_space`` is the matching ``Box(0, 2 + n_robots)``.

    ## Starting State
    Every robot on its start cell as the map's digits say. Nothing is random: ``reset(seed=...)``
    is accepted for the API and changes nothing, because the dynamics are deterministic.

    ## Rewards
    Paper eq. 19, per robot and step, configurable with ``rewards=(move, goal, bump)``:
    ``goal`` (+10) for entering a goal, ``bump`` (-2) for a move that is blocked by the edge, an
    obstacle or another robot, ``move`` (-1) for any other move and for STAY.

    ## Episode End
    - Termination: a robot that enters a goal is terminated; its last observation is the goal
      cell, then it leaves the grid (its tile is free from the next step on) and ``agents``.
      The others go on.
    - Truncation: when the episode's step count reaches ``max_cycles``, every live robot is
      truncated (a robot that reaches the goal on that very step is terminated, not truncated).

    After the last robot is done ``agents`` is empty; call ``reset()`` for a new episode.

    ## Arguments
    - ``map="paper"``: a built-in name (``envs.maps.MAPS``: ``paper``, ``corridor``,
      ``rooms``), a path to a map text file, the map text itself, or an ``envs.maps.GridMap``.
    - ``max_cycles=500``: steps per episode before truncation (the paper's 500).
    - ``rewards=(-1.0, 10.0, -2.0)``: ``(move, goal, bump)``.
    - ``render_mode=None``: ``"ansi"`` (the map text with robots as digits) or ``"rgb_array"``
      (``(H * 16, W * 16, 3)`` uint8; free, obstacle, goal and each robot in its own colour).

    ## Collision rule
    Each step every live robot proposes the cell its action aims at (SPEC section 1):

    1. A move off the grid or into an obstacle is blocked: the robot stays and is bumped.
    2. Two or more robots proposing the same cell are all blocked (also at the goal).
    3. Two robots proposing each other's cells (a swap) are both blocked.
    4. A robot whose target is held by a robot that ends the step in place is blocked; this is
       repeated until nothing changes, so a robot may follow one that moves away, and a ring of
       robots each moving into the next one's cell all move.
    5. A robot that enters the goal terminates and leaves the grid at once.

    The rule is :func:`envs.core.resolve_moves`, shared with every other engine.

    ## Geometry for learners
    ``grid_shape``, ``action_targets`` (``(H * W, 5)``: the cell each action aims at, clamped at
    the border) and ``neighbours(connectivity)`` describe the grid, not its obstacles or goals;
    ``cells`` maps each live robot to its cell. Through the AEC wrappers use ``env.unwrapped``.

    ## Version History
    - v0: initial version.
    """

    metadata = metadata

    def __init__(
        self,
        map: str | GridMap = "paper",
        max_cycles: int = 500,
        rewards: tuple[float, float, float] = (-1.0, 10.0, -2.0),
        render_mode: str | None = None,
    ) -> None:
        self.grid_map = load_map(map)
        if isinstance(max_cycles, bool) or not isinstance(max_cycles, (int, np.integer)):
            raise TypeError(f"max_cycles must be an integer, got {max_cycles!r}")
        if max_cycles < 1:
            raise ValueError(f"max_cycles must be >= 1, got {max_cycles}")
        if len(rewards) != 3:
            raise ValueError(f"rewards must be (move, goal, bump), got {rewards!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"unknown render_mode {render_mode!r} (use one of "
                f"{self.metadata['render_modes']} or None)"
            )
        self.max_cycles = int(max_cycles)
        # (move, goal, bump), paper eq. 19.
        self.reward_values = tuple(float(r) for r in rewards)
        self.render_mode = render_mode

        grid = self.grid_map
        height, width, n_robots = grid.height, grid.width, grid.n_robots
        self.possible_agents = [f"robot_{i}" for i in range(n_robots)]
        self._index = {agent: i for i, agent in enumerate(self.possible_agents)}
        self._observation_spaces = {
            a: spaces.Discrete(height * width) for a in self.possible_agents
        }
        self._action_spaces = {a: spaces.Discrete(N_ACTIONS) for a in self.possible_agents}
        self.state_space = spaces.Box(
            low=0, high=Cell.ROBOT + n_robots - 1, shape=(height, width), dtype=np.int8
        )
        self._base_state = grid.cell_grid()
        self._action_targets = action_targets(height, width)
        # Per-cell values handed out every step, built once so that a step allocates little.
        self._cell_obs = [np.int64(cell) for cell in range(height * width)]
        self._cell_position = [divmod(cell, width) for cell in range(height * width)]

        self.agents: list[str] = []
        self._cells = grid.starts.copy()
        self._live = np.zeros(n_robots, dtype=np.bool_)
        self._actions = np.full(n_robots, Action.STAY, dtype=np.int64)
        self._steps = 0
        self._has_reset = False

    # -- spaces -------------------------------------------------------------------------------

    def observation_space(self, agent: str) -> spaces.Discrete:
        # One object per agent, like functools.lru_cache but without keeping the env alive.
        try:
            return self._observation_spaces[agent]
        except KeyError:
            raise KeyError(self._unknown_agent(agent)) from None

    def action_space(self, agent: str) -> spaces.Discrete:
        try:
            return self._action_spaces[agent]
        except KeyError:
            raise KeyError(self._unknown_agent(agent)) from None

    # -- geometry for learners ----------------------------------------------------------------

    @property
    def grid_shape(self) -> tuple[int, int]:
        """``(height, width)`` of the grid."""
        return self.grid_map.height, self.grid_map.width

    @property
    def action_targets(self) -> np.ndarray:
        """``(H * W, 5)`` int64: the cell each action aims at (a fresh copy)."""
        return self._action_targets.copy()

    def neighbours(self, connectivity: int = 4) -> np.ndarray:
        """``(H * W, connectivity)`` int64: every cell's neighbours within bounds, -1 padded."""
        return neighbours(self.grid_map.height, self.grid_map.width, connectivity)

    @property
    def cells(self) -> dict[str, int]:
        """The current cell of every live robot."""
        return {agent: int(self._cells[self._index[agent]]) for agent in self.agents}

    # -- the episode --------------------------------------------------------------------------

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.int64], dict[str, dict]]:
        """Put every robot on its start cell. ``seed`` and ``options`` change nothing."""
        self.agents = self.possible_agents[:]
        self._cells = self.grid_map.starts.copy()
        self._live[:] = True
        self._steps = 0
        self._has_reset = True
        observations = {}
        infos = {}
        for agent, cell in zip(self.agents, self._cells.tolist(), strict=True):
            observations[agent] = self._cell_obs[cell]
            infos[agent] = {
                "position": self._cell_position[cell],
                "bumped": False,
                "reached_goal": False,
            }
        return observations, infos

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Move every live robot at once; ``actions`` holds one action per live robot."""
        if not self.agents:
            if not self._has_reset:
                raise RuntimeError("step() called before reset() (call env.reset() first)")
            raise RuntimeError(
                "step() called after the episode ended: every robot is done "
                "(call env.reset() to start a new episode)"
            )
        index = self._index
        chosen = self._actions
        live = self._live
        for agent, action in actions.items():
            i = index.get(agent)
            if i is None or not live[i]:
                raise ValueError(self._not_live(agent))
            if type(action) is not int:
                action = self._as_action(agent, action)
            if not 0 <= action < N_ACTIONS:
                raise ValueError(
                    f"action {action} for {agent} is outside Discrete({N_ACTIONS}) "
                    f"(use 0 N, 1 S, 2 W, 3 E or 4 STAY)"
                )
            chosen[i] = action
        if len(actions) != len(self.agents):
            missing = [agent for agent in self.agents if agent not in actions]
            raise ValueError(
                f"no action for live robot(s) {missing} (give every robot in env.agents an "
                f"action, e.g. {int(Action.STAY)} STAY)"
            )

        grid = self.grid_map
        cells, bumped, reached = resolve_moves(self._cells, chosen, live, grid.obstacle, grid.goal)
        reward_array = step_rewards(bumped, reached, *self.reward_values)
        self._cells = cells
        self._steps += 1
        truncate = self._steps >= self.max_cycles

        observations, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        cell_list, bumped_list = cells.tolist(), bumped.tolist()
        reached_list, reward_list = reached.tolist(), reward_array.tolist()
        cell_obs, cell_position = self._cell_obs, self._cell_position
        still_live = []
        for agent in self.agents:
            i = index[agent]
            cell, done = cell_list[i], reached_list[i]
            observations[agent] = cell_obs[cell]
            rewards[agent] = reward_list[i]
            terminations[agent] = done
            truncations[agent] = truncate and not done
            infos[agent] = {
                "position": cell_position[cell],
                "bumped": bumped_list[i],
                "reached_goal": done,
            }
            if done:
                live[i] = False
            elif not truncate:
                still_live.append(agent)
        if truncate:
            live[:] = False
        self.agents = still_live
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The whole grid, ``(H, W)`` int8: 0 free, 1 obstacle, 2 goal, 3 + i robot i."""
        self._require_reset("state")
        grid = self._base_state.copy()
        flat = grid.reshape(-1)
        for i in np.flatnonzero(self._live).tolist():
            flat[self._cells[i]] = Cell.ROBOT + i
        return grid

    # -- rendering ----------------------------------------------------------------------------

    def render(self) -> str | np.ndarray | None:
        """The current grid as map text (``ansi``) or an RGB image (``rgb_array``)."""
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() called without a render mode; pass render_mode='ansi' or "
                "'rgb_array' to the env"
            )
            return None
        self._require_reset("render")
        if self.render_mode == "ansi":
            return self.grid_map.to_text(np.where(self._live, self._cells, -1))
        return self._rgb_frame()

    def _rgb_frame(self) -> np.ndarray:
        robots = [robot_colour(i) for i in range(self.grid_map.n_robots)]
        palette = np.array((FREE_COLOUR, OBSTACLE_COLOUR, GOAL_COLOUR, *robots), dtype=np.uint8)
        frame = palette[self.state()]
        return np.repeat(np.repeat(frame, CELL_PIXELS, axis=0), CELL_PIXELS, axis=1)

    def close(self) -> None:
        """Nothing to release; present for the PettingZoo API."""

    # -- errors -------------------------------------------------------------------------------

    def _require_reset(self, method: str) -> None:
        if not self._has_reset:
            raise RuntimeError(f"{method}() called before reset() (call env.reset() first)")

    def _unknown_agent(self, agent: object) -> str:
        return f"unknown agent {agent!r} (this map's agents are {self.possible_agents})"

    def _not_live(self, agent: object) -> str:
        if agent not in self._index:
            return f"action for {self._unknown_agent(agent)}"
        return (
            f"action for {agent}, which is done (terminated or truncated) and has left the "
            f"grid (send actions only for robots in env.agents: {self.agents})"
        )

    @staticmethod
    def _as_action(agent: str, action: object) -> int:
        if isinstance(action, (bool, np.bool_)):
            raise TypeError(f"action for {agent} is a bool {action!r} (use an integer 0..4)")
        try:
            return operator.index(action)
        except TypeError:
            raise TypeError(
                f"action for {agent} must be an integer 0..4, got {action!r} of type "
                f"{type(action).__name__} (cast it with int())"
            ) from None
