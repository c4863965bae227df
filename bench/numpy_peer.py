"""A plain NumPy implementation of jaxgen's core step (the same rules), as a speed peer.

Not imported by the library. One env is a handful of NumPy arrays; a batch of B envs is a Python
loop over envs (what a NumPy user without JAX writes); within an env the agents are vectorised
where NumPy allows and the move-resolution fixed point is a Python loop, as in the env's rules:

  1. a move off the grid or into an obstacle is blocked;
  2. a lower-index agent proposing the same target cell blocks the later ones;
  3. two agents swapping cells are both blocked;
  4. a move into a cell whose occupant stays is blocked, repeated until nothing changes.
  Then positions move, cells are covered, and every agent senses the (2v+1)^2 window around it
  into its private ``seen`` map (the knowledge update of jaxgen's core step).

``python -m bench.numpy_peer`` (from the repository root) checks it against jaxgen on random
episodes (same positions, coverage and collisions step by step), prints its env-steps/s and
writes them to ``--out``; ``bench.suite`` compares it with jaxgen's core step at B = 4096.
"""

from __future__ import annotations

import time
from collections import deque

import jax
import jax.numpy as jnp
import numpy as np

from bench._common import BenchRun, at_least, bench_parser
from jaxgen.env import FixedMaps, GridCoverage, GridMap

MOVES = np.array([(-1, 0), (1, 0), (0, -1), (0, 1)])


class NumpyTeam:
    """One env: obstacles (H, W), positions (n, 2), covered (H, W), seen (n, H, W)."""

    def __init__(self, obstacles: np.ndarray, positions: np.ndarray, view_radius: int = 1):
        self.obstacles = np.asarray(obstacles, bool)
        self.positions = np.asarray(positions, np.int64).copy()
        self.h, self.w = self.obstacles.shape
        self.n = len(self.positions)
        self.v = view_radius
        self.covered = np.zeros((self.h, self.w), bool)
        self.covered[self.positions[:, 0], self.positions[:, 1]] = True
        self.seen = np.zeros((self.n, self.h, self.w), bool)
        self.collisions = np.zeros(self.n, np.int64)
        self._sense()

    def _sense(self) -> None:
        v = self.v
        for i, (r, c) in enumerate(self.positions):
            self.seen[i, max(r - v, 0) : r + v + 1, max(c - v, 0) : c + v + 1] = True

    def step(self, actions: np.ndarray) -> None:
        pos = self.positions
        target = pos + MOVES[np.asarray(actions)]
        inside = (
            (target[:, 0] >= 0)
            & (target[:, 0] < self.h)
            & (target[:, 1] >= 0)
            & (target[:, 1] < self.w)
        )
        clipped = np.clip(target, 0, [self.h - 1, self.w - 1])
        blocked = ~inside | self.obstacles[clipped[:, 0], clipped[:, 1]]
        n = self.n
        same = np.all(target[:, None, :] == target[None, :, :], axis=-1)
        lower = np.tril(np.ones((n, n), bool), -1)  # j < i
        blocked |= np.any(same & lower & ~blocked[None, :], axis=1)
        swap = np.all(target[:, None, :] == pos[None, :, :], axis=-1) & np.all(
            target[None, :, :] == pos[:, None, :], axis=-1
        )
        np.fill_diagonal(swap, False)
        blocked |= np.any(swap, axis=1)
        into = np.all(target[:, None, :] == pos[None, :, :], axis=-1)  # i moves into j's cell
        np.fill_diagonal(into, False)
        while True:  # rule 4: occupant stays -> blocked, until nothing changes
            new = blocked | np.any(into & blocked[None, :], axis=1)
            if np.array_equal(new, blocked):
                break
            blocked = new
        self.positions = np.where(blocked[:, None], pos, target)
        self.collisions += blocked
        self.covered[self.positions[:, 0], self.positions[:, 1]] = True
        self._sense()


def corner_starts(obstacles: np.ndarray, n: int) -> np.ndarray:
    """n free cells nearest the bottom-left corner by BFS distance, ties row-major (the protocol)."""
    h, w = obstacles.shape
    dist = np.full((h, w), -1)
    start = (h - 1, 0)
    dist[start] = 0
    queue = deque([start])
    while queue:
        r, c = queue.popleft()
        for dr, dc in MOVES:
            rr, cc = r + dr, c + dc
            if 0 <= rr < h and 0 <= cc < w and not obstacles[rr, cc] and dist[rr, cc] < 0:
                dist[rr, cc] = dist[r, c] + 1
                queue.append((rr, cc))
    cells = sorted((dist[r, c], r, c) for r in range(h) for c in range(w) if dist[r, c] >= 0)
    return np.array([(r, c) for _, r, c in cells[:n]])


def steps_per_second(
    height: int, width: int, num_agents: int, num_envs: int, num_steps: int, seed: int = 0
) -> float:
    """Env-steps/s of ``num_envs`` NumPy envs stepped ``num_steps`` times (Python loop over envs)."""
    rng = np.random.default_rng(seed)
    envs = []
    while len(envs) < num_envs:
        obstacles = rng.random((height, width)) < 0.2
        obstacles[height - 1, 0] = False
        starts = corner_starts(obstacles, num_agents)
        if len(starts) == num_agents:  # redraw maps whose corner is walled in, as jaxgen does
            envs.append(NumpyTeam(obstacles, starts))
    actions = rng.integers(0, 4, (num_steps, num_envs, num_agents))
    start = time.perf_counter()
    for t in range(num_steps):
        for b, env in enumerate(envs):
            env.step(actions[t, b])
    return num_envs * num_steps / (time.perf_counter() - start)


def check_against_jaxgen(num_episodes: int = 20, num_steps: int = 30) -> int:
    """Steps jaxgen and the NumPy peer with the same actions; returns the number of mismatches."""
    rng = np.random.default_rng(1)
    mismatches = 0
    for episode in range(num_episodes):
        h, w, n = 6, 7, int(rng.integers(2, 6))
        obstacles = rng.random((h, w)) < 0.15
        obstacles[h - 1, 0] = False
        grid_map = GridMap(obstacles=jnp.asarray(obstacles), starts=jnp.zeros((h, w), bool))
        env = GridCoverage(h, w, n, map_generator=FixedMaps(grid_map))
        _, state = env.reset_to(jax.random.key(episode), grid_map, env.default_params)
        peer = NumpyTeam(np.asarray(state.obstacles), np.asarray(state.positions))
        for _ in range(num_steps):
            actions = rng.integers(0, 4, n)
            _, state, *_ = env.step(
                jax.random.key(0), state, jnp.asarray(actions), env.default_params
            )
            peer.step(actions)
            same = (
                np.array_equal(np.asarray(state.positions), peer.positions)
                and np.array_equal(np.asarray(state.covered), peer.covered)
                and np.array_equal(np.asarray(state.collisions), peer.collisions)
            )
            mismatches += not same
    return mismatches


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, "numpy_peer", quick="16 envs x 20 steps")
    parser.add_argument("--agents", type=at_least(1), default=3)
    parser.add_argument("--envs", type=at_least(1), default=64)
    parser.add_argument("--steps", type=at_least(1), default=50)
    parser.add_argument("--no-check", action="store_true", help="skip the check against jaxgen")
    args = parser.parse_args(argv)
    if args.quick:
        args.envs, args.steps = 16, 20
    run = BenchRun("numpy_peer", args.quick)
    bad = None
    if not args.no_check:
        bad = check_against_jaxgen()
        print(f"check against jaxgen: {bad} mismatching steps")
        if bad:
            return 1
    rate = steps_per_second(10, 10, args.agents, args.envs, args.steps)
    print(
        f"numpy peer, 10x10, n={args.agents}: {rate:.0f} env-steps/s ({rate * args.agents:.0f} agent-steps/s)"
    )
    row = {"num_agents": args.agents, "env_steps_per_s": rate, "agent_steps_per_s": rate * args.agents,
           "envs": args.envs, "steps": args.steps}  # fmt: skip
    run.finish(args.out, {"mismatching_steps": bad, "rows": [row]}, packages=("numpy",))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
