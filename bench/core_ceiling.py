"""How fast could a core step be on this CPU? A bit-packed sketch beside jaxgen's core and Cleaner.

Env v2's target: a core step >= 4x jumanji's Cleaner (10x10, n = 3, B = 4096, random actions).
This script times env v2's batch-native core (``jaxgen.env.batch``) against it, beside the vmapped
v1 core and a sketch that estimates how far an XLA-CPU step of the same kind could go: ``sketch_step`` is a stripped-down core step written for
speed, not the library's (no ``covered_by``, no waypoints, no info dict, no truncation), with
every (H, W) mask bit-packed into one uint32 per row (W <= 32) and the batch as the *last* axis
(no vmap), so XLA's loops vectorise across environments. It keeps the moves (rules 1-4 of
``GridCoverage``), coverage, private sensing of ``seen`` / ``known_covered`` and termination.

Before timing, the sketch is checked against ``GridCoverage.step_core``: both start from the same
states (jaxgen's reset pool, packed) and take the same 20 random steps; positions, coverage,
``seen`` and ``known_covered`` must agree in every env. All three are then timed in one run with the same action source (``bench._common.random_actions``),
batch, grid and agent count, through the same timing loop as ``env_throughput.py``, their repeats
in interleaved rounds (``bench._common.time_interleaved``; each row also gives its rate over
Cleaner's round by round):

  jaxgen-core    vmapped ``GridCoverage.step_core``
  jaxgen-v2-core ``jaxgen.env.batch.step_core``: env v2's batch-native core, every rule of
                 ``GridCoverage.step_core`` (checked against it here, and bit for bit in
                 ``tests/test_env_batch.py``)
  cleaner-raw    vmapped ``Cleaner.step``
  packed-sketch  the sketch (an upper-bound estimate, not an implementation of jaxgen's env)

    python -m bench.core_ceiling [--quick] [--agents 3] [--batch 4096] [--out FILE.json]

(from the repository root).
"""

from __future__ import annotations

import sys

import jax
import jax.numpy as jnp

from bench._common import (
    BenchRun,
    at_least,
    bench_parser,
    compile_timed,
    print_table,
    random_actions,
    si,
    time_interleaved,
)
from bench.env_throughput import (
    CleanerCase,
    JaxgenCase,
    cleaner_batch_step,
    jaxgen_batch_step,
    make_loop,
    total,
)
from jaxgen.env import batch as batch_core
from jaxgen.env import grid

U32 = jnp.uint32
SIDE = 10
TARGET_VS_CLEANER = 4.0  # env v2's acceptance: core step >= 4x Cleaner (10x10, n = 3, B = 4096)


def sketch_loop(num_agents: int, batch: int):
    """(state, num_steps, key) -> state: ``num_steps`` packed, batch-last steps."""
    n, h, w, v = num_agents, SIDE, SIDE, 1
    full = U32((1 << w) - 1)
    row_ids = jnp.arange(h, dtype=jnp.int32)[:, None]  # (H, 1)
    lower = jnp.tril(jnp.ones((n, n), bool), -1)[..., None]  # [i, j]: j < i

    def row_of(rows, r):  # rows uint32[H, B], r int32[n, B] -> the row each agent is on
        picked = jnp.where(row_ids[None] == r[:, None], rows[None], U32(0))
        return jax.lax.reduce(picked, U32(0), jax.lax.bitwise_or, (1,))

    def step(state, actions):  # actions int32[n, B]
        obstacles, covered, seen, known, r0, c0, checksum = state
        tr = r0 + jnp.where(actions == 0, -1, jnp.where(actions == 1, 1, 0))
        tc = c0 + jnp.where(actions == 2, -1, jnp.where(actions == 3, 1, 0))
        inside = (tr >= 0) & (tr < h) & (tc >= 0) & (tc < w)
        blocked_cell = (row_of(obstacles, tr) >> jnp.clip(tc, 0, w - 1).astype(U32)) & 1
        proposes = inside & (blocked_cell == 0)  # rule 1
        same = (tr[:, None] == tr[None]) & (tc[:, None] == tc[None])  # (n, n, B)
        moving = proposes & ~jnp.any(same & lower & proposes[None], 1)  # rule 2
        enters = (tr[:, None] == r0[None]) & (tc[:, None] == c0[None])
        moving = moving & ~jnp.any(enters & jnp.swapaxes(enters, 0, 1) & proposes[None], 1)

        def stay_blocks(_, moving):  # rule 4, to its fixed point (n rounds), as in the env
            return moving & ~jnp.any(enters & ~moving[None], 1)

        moving = jax.lax.fori_loop(0, n, stay_blocks, moving)
        r, c = jnp.where(moving, tr, r0), jnp.where(moving, tc, c0)
        was = (row_of(covered, r) >> c.astype(U32)) & 1
        mark = jnp.where(row_ids[None] == r[:, None], (U32(1) << c.astype(U32))[:, None], U32(0))
        covered = covered | jax.lax.reduce(mark, U32(0), jax.lax.bitwise_or, (0,))
        window, shift = U32((1 << (2 * v + 1)) - 1), c - v
        cols = jnp.where(
            shift >= 0,
            window << jnp.maximum(shift, 0).astype(U32),
            window >> jnp.maximum(-shift, 0).astype(U32),
        )
        view = jnp.where(jnp.abs(row_ids[None] - r[:, None]) <= v, (cols & full)[:, None], U32(0))
        seen = seen | view
        known = (known & ~view) | (covered[None] & view)
        terminated = jnp.all((covered | obstacles) == full, axis=0)
        reward = (1 - was).astype(jnp.float32) - 0.01 - 0.1 * ~moving
        checksum = checksum + jnp.sum(reward) + jnp.sum(terminated)
        return obstacles, covered, seen, known, r, c, checksum

    def loop(state, num_steps, key):
        def body(t, state):
            actions = random_actions(jax.random.fold_in(key, t), (n, batch))
            return step(state, actions)

        return jax.lax.fori_loop(0, num_steps, body, state)

    return loop


def pack(mask: jax.Array) -> jax.Array:
    """bool[..., H, W] -> uint32[..., H] (W <= 32): ``jaxgen.env.grid.pack_rows``' one word."""
    return jnp.vectorize(lambda m: grid.pack_rows(m)[:, 0], signature="(h,w)->(h)")(mask)


def sketch_state(states):
    """The sketch's batch-last packed state from a batch of jaxgen ``EnvState`` (leading B)."""
    last = lambda x: jnp.moveaxis(x, 0, -1)  # noqa: E731
    rows, cols = states.positions[..., 0], states.positions[..., 1]  # (B, n)
    return (
        last(pack(states.obstacles)),  # (H, B)
        last(pack(states.covered)),
        last(pack(states.seen)),  # (n, H, B)
        last(pack(states.known_covered)),
        last(rows),  # (n, B)
        last(cols),
        jnp.float32(0),
    )


def check_against_jaxgen(env, states, num_steps: int = 20) -> int:
    """Steps jaxgen's core and the sketch with the same actions; returns mismatching envs."""
    n, batch = env.num_agents, states.positions.shape[0]
    key = jax.random.key(7)
    sketch = jax.jit(sketch_loop(n, batch), static_argnums=1)(sketch_state(states), num_steps, key)

    def body(t, states):
        actions = random_actions(jax.random.fold_in(key, t), (n, batch)).T
        step = jax.vmap(env.step_core, in_axes=(None, 0, 0, None))
        return step(key, states, actions, env.default_params)[0]

    states = jax.jit(lambda s: jax.lax.fori_loop(0, num_steps, body, s))(states)
    expected = sketch_state(states)
    same = jnp.ones((batch,), bool)
    for got, want in zip(sketch[:6], expected[:6], strict=True):
        same &= jnp.all((got == want).reshape(-1, batch), axis=0)
    return int(batch - jnp.sum(same))


def v2_loop(env, batch: int):
    """(carry, num_steps, params) -> carry: ``num_steps`` steps of env v2's batch-native core with
    the same action source as the others; the carry is (state, key, checksum)."""
    spec = batch_core.CoreSpec.of(env)

    def loop(carry, num_steps, params):
        def body(t, carry):
            state, key, checksum = carry
            actions = random_actions(jax.random.fold_in(key, t), (env.num_agents, batch))
            state, reward, terminated, truncated, _ = batch_core.step_core(
                spec, state, actions, params
            )
            checksum = checksum + total(reward, terminated, truncated)
            return state, key, checksum

        return jax.lax.fori_loop(0, num_steps, body, carry)

    return loop


def check_v2(env, states, params, num_steps: int = 20) -> int:
    """Steps jaxgen's core and v2's batch core with the same actions; returns mismatching envs."""
    n, batch = env.num_agents, states.positions.shape[0]
    key = jax.random.key(7)
    carry = (batch_core.batch_last(states), key, jnp.float32(0))
    v2 = jax.jit(v2_loop(env, batch))(carry, jnp.int32(num_steps), params)[0]

    def body(t, states):
        actions = random_actions(jax.random.fold_in(key, t), (n, batch)).T
        step = jax.vmap(env.step_core, in_axes=(None, 0, 0, None))
        return step(key, states, actions, params)[0]

    states = jax.jit(lambda s: jax.lax.fori_loop(0, num_steps, body, s))(states)
    got = batch_core.batch_first(v2, env.width)
    same = jnp.ones((batch,), bool)
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(states), strict=True):
        same &= jnp.all((a == b).reshape(batch, -1), axis=1)
    return int(batch - jnp.sum(same))


def v2_case(env, states, params):
    """(compiled loop, carry, args) of v2's core, for ``time_interleaved``."""
    batch = states.positions.shape[0]
    carry = (batch_core.batch_last(states), jax.random.key(1), jnp.float32(0))
    compiled, _ = compile_timed(v2_loop(env, batch), carry, jnp.int32(1), params)
    return compiled, carry, (params,)


def sketch_case(states):
    """(compiled loop, carry, args) of the sketch, for ``time_interleaved``."""
    loop = sketch_loop(states.positions.shape[1], states.positions.shape[0])
    state, key = sketch_state(states), jax.random.key(1)
    compiled, _ = compile_timed(loop, state, jnp.int32(1), key)
    return compiled, state, (key,)


def measure_rates(n: int, batch: int, min_time: float, repeats: int) -> tuple[dict, int, dict]:
    """({step: env-steps/s} for jaxgen's core, Cleaner and the sketch, sketch mismatches,
    {step: per-round rate over Cleaner's}); the three are timed in interleaved rounds
    (``bench._common.time_interleaved``), the sketch only if it agrees with jaxgen."""
    key = jax.random.key(0)
    jaxgen_case = JaxgenCase(key, SIDE, n, 256)
    cleaner = CleanerCase(key, SIDE, n, 256)
    carry = jaxgen_case.initial_carry(key, batch)
    jaxgen_loop = make_loop(jaxgen_batch_step("core", jaxgen_case.env, batch))
    cleaner_loop = make_loop(cleaner_batch_step(cleaner.raw, batch, n))
    cleaner_carry = cleaner.initial_carry(key, batch)
    cases = {
        "jaxgen-core": (compile_timed(jaxgen_loop, carry, jnp.int32(1), *jaxgen_case.constants())[0],
                        carry, jaxgen_case.constants()),
        "cleaner-raw": (compile_timed(cleaner_loop, cleaner_carry, jnp.int32(1))[0],
                        cleaner_carry, ()),
    }  # fmt: skip
    v2_mismatches = check_v2(jaxgen_case.env, carry.state, jaxgen_case.params)
    if v2_mismatches:
        raise RuntimeError(f"env v2's core disagrees with GridCoverage on {v2_mismatches} envs")
    cases["jaxgen-v2-core"] = v2_case(jaxgen_case.env, carry.state, jaxgen_case.params)
    mismatches = check_against_jaxgen(jaxgen_case.env, carry.state)
    if not mismatches:
        cases["packed-sketch"] = sketch_case(carry.state)
    timed = time_interleaved(list(cases.values()), repeats=repeats, min_time=min_time,
                             long_call_s=10.0)  # fmt: skip
    timings = {name: timing for name, (timing, _) in zip(cases, timed, strict=True)}
    rates = {name: timing.rate(batch) for name, timing in timings.items()}
    cleaner_rates = timings["cleaner-raw"].rates(batch)
    per_round = {
        name: [a / b for a, b in zip(timing.rates(batch), cleaner_rates, strict=True)]
        for name, timing in timings.items()
    }
    return rates, mismatches, per_round


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, "core_ceiling", quick="B=256, short timings (CI)")
    parser.add_argument("--agents", type=at_least(1), default=3)
    parser.add_argument("--batch", type=at_least(1), default=4096)
    parser.add_argument("--min-time", type=float, default=0.5)
    parser.add_argument("--repeats", type=at_least(1), default=5)
    args = parser.parse_args(argv)
    if args.quick:
        args.batch, args.min_time, args.repeats = 256, 0.05, 1
    n, batch = args.agents, args.batch
    run = BenchRun("core_ceiling", args.quick)
    rates, mismatches, per_round = measure_rates(n, batch, args.min_time, args.repeats)
    if mismatches:
        print(f"error: the sketch disagrees with jaxgen's core step on {mismatches} envs",
              file=sys.stderr)  # fmt: skip
        return 1
    rows = [
        {
            "step": name,
            "env_steps_per_s": rate,
            "vs_cleaner": rate / rates["cleaner-raw"],
            "vs_cleaner_per_round": per_round[name],
        }
        for name, rate in rates.items()
    ]
    print_table(
        run.console,
        f"Core step at {SIDE}x{SIDE}, n={n}, B={batch} (same actions, same loop, interleaved)",
        ["step", "env-steps/s", "x Cleaner", "x Cleaner per round (min-max)"],
        [[r["step"], si(r["env_steps_per_s"]), f"{r['vs_cleaner']:.2f}x",
          f"{min(r['vs_cleaner_per_round']):.2f}-{max(r['vs_cleaner_per_round']):.2f}x"]
         for r in rows],
        numeric=("env-steps/s", "x Cleaner"),
    )  # fmt: skip
    target = TARGET_VS_CLEANER * rates["cleaner-raw"]
    v2 = rates["jaxgen-v2-core"] / rates["cleaner-raw"]
    run.console.print(
        f"target: core step >= {TARGET_VS_CLEANER:g}x Cleaner ({si(target)} env-steps/s): env v2's"
        f" core {v2:.2f}x, {'met' if v2 >= TARGET_VS_CLEANER else 'not met'}; the packed sketch"
        f" {rates['packed-sketch'] / rates['cleaner-raw']:.2f}x"
    )
    settings = {"grid": SIDE, "num_agents": n, "batch": batch, "min_time": args.min_time,
                "repeats": args.repeats}  # fmt: skip
    fields = {
        "settings": settings,
        "rows": rows,
        "sketch_mismatching_envs": mismatches,
        "target_vs_cleaner": TARGET_VS_CLEANER,
        "v2_vs_cleaner": v2,
        "target_met": bool(v2 >= TARGET_VS_CLEANER),
    }
    run.finish(args.out, fields, packages=("jumanji",))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
