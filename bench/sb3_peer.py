"""The training peer: Stable-Baselines3's DQN (torch, CPU), env-steps/s after its warm-up.

``DQN("MlpPolicy")`` with its default hyper-parameters (``learning_starts`` set to 100) on one
agent's 10x10 grid coverage: jaxgen's Gymnasium adapter ``CoverageEnv(10, 10, flatten=True)``
(``--env adapter``, the default: the same env as jaxgen's trainer) or the plain NumPy
``bench/numpy_grid_env.py`` (``--env numpy``). Torch's intra-op thread count is probed first (1
and torch's default; the faster one is kept); then a fresh model runs its first
``learning_starts`` steps untimed, and ``steps`` steps are timed in ``blocks`` calls of
``learn(..., reset_num_timesteps=False)``; the median block gives env-steps/s. The env alone,
stepped with uniform random actions, is timed for scale.

``bench.train_throughput`` runs this peer in its own process, before the jaxgen rows, and
reports jaxgen / SB3; this script answers the peer's question alone.

Usage (from the repository root): ``python -m bench.sb3_peer [--quick] [--env numpy]
[--out FILE.json]``. Needs ``pip install -e '.[peers]'`` (torch: the CPU build first); without it
the JSON says why the peer was not measured.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from rich.markup import escape

from bench._common import BenchRun, at_least, bench_parser, si

try:  # gymnasium is an optional dependency (the peers / gym extras); sb3_unavailable says so
    from bench.numpy_grid_env import NumpyGridCoverage
    from jaxgen.adapters.gymnasium_env import CoverageEnv
except ImportError:
    CoverageEnv = NumpyGridCoverage = None

SIDE = 10
ENVS = ("adapter", "numpy")
ENV_ONLY_STEPS = 5_000  # random-action steps of the env alone, for scale
PACKAGES = ("torch", "stable-baselines3", "gymnasium", "numpy")


@dataclass(frozen=True)
class Settings:
    learning_starts: int
    steps: int  # timed steps after learning_starts
    blocks: int  # the timed steps are run in this many learn() calls; median block reported
    probe_steps: int  # steps per torch thread count tried before the timed run
    env: str = "adapter"  # one of ENVS


FULL = Settings(learning_starts=100, steps=5_000, blocks=5, probe_steps=500)
QUICK = dataclasses.replace(FULL, steps=1_000, blocks=1, probe_steps=200)


def sb3_unavailable() -> str | None:
    """Why the SB3 peer cannot run (None if it can)."""
    try:
        import gymnasium  # noqa: F401
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError as err:
        missing = getattr(err, "name", None) or str(err)
        return f"not measured: {missing} not installed (pip install -e '.[peers]'; torch: the CPU build first)"
    return None


def make_env(kind: str) -> Any:
    """The env SB3 trains on: jaxgen's Gymnasium adapter (``adapter``) or the NumPy env."""
    if kind == "adapter":
        return CoverageEnv(SIDE, SIDE, num_agents=1, flatten=True)
    return NumpyGridCoverage(SIDE, SIDE)


def env_name(kind: str) -> str:
    if kind == "adapter":
        return f"jaxgen.adapters.gymnasium_env.CoverageEnv({SIDE}, {SIDE}, flatten=True)"
    return f"bench.numpy_grid_env.NumpyGridCoverage({SIDE}, {SIDE})"


def _model(settings: Settings, seed: int) -> Any:
    """A fresh SB3 DQN with its defaults except ``learning_starts``, past its warm-up."""
    from stable_baselines3 import DQN

    model = DQN(
        "MlpPolicy",
        make_env(settings.env),
        learning_starts=settings.learning_starts,
        seed=seed,
        device="cpu",
        verbose=0,
    )
    model.learn(total_timesteps=settings.learning_starts)
    return model


def _probe_threads(settings: Settings, seed: int) -> dict[int, float]:
    """Steps/s per torch thread count (1 and torch's default); leaves the fastest one set.

    A tiny MLP on a busy 2-core machine can be several times slower with two threads than with
    one, and the peer gets whichever is faster.
    """
    import torch

    probe = {}
    for threads in sorted({1, torch.get_num_threads()}):
        torch.set_num_threads(threads)
        model = _model(settings, seed)
        start = time.perf_counter()
        model.learn(total_timesteps=settings.probe_steps, reset_num_timesteps=False)
        probe[threads] = settings.probe_steps / (time.perf_counter() - start)
    torch.set_num_threads(max(probe, key=probe.get))
    return probe


def _env_only_steps_per_s(kind: str, seed: int) -> tuple[float, int]:
    """(steps/s of the env alone under uniform random actions, its observation size)."""
    rng = np.random.default_rng(seed)
    env = make_env(kind)
    env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(ENV_ONLY_STEPS):
        _, _, terminated, truncated, _ = env.step(int(rng.integers(4)))
        if terminated or truncated:
            env.reset()
    return ENV_ONLY_STEPS / (time.perf_counter() - start), int(env.observation_space.shape[0])


def measure_sb3(settings: Settings, seed: int = 0) -> dict[str, Any]:
    """SB3 DQN (defaults, small learning_starts): env-steps/s after warm-up (module docstring)."""
    import torch

    probe = _probe_threads(settings, seed)
    start = time.perf_counter()
    model = _model(settings, seed)
    setup_s = time.perf_counter() - start
    block = settings.steps // settings.blocks
    times = []
    for _ in range(settings.blocks):
        start = time.perf_counter()
        model.learn(total_timesteps=block, reset_num_timesteps=False)
        times.append(time.perf_counter() - start)
    median_s = statistics.median(times)
    env_only, observation_size = _env_only_steps_per_s(settings.env, seed)
    return {
        "algorithm": "stable_baselines3.DQN('MlpPolicy')",
        "env": env_name(settings.env),
        "observation_size": observation_size,
        "learning_starts": settings.learning_starts,
        "batch_size": model.batch_size,
        "train_freq": model.train_freq.frequency,
        "gradient_steps": model.gradient_steps,
        "samples_per_env_step": model.batch_size
        * model.gradient_steps
        / model.train_freq.frequency,
        "net_arch": list(model.policy.net_arch),
        "torch_threads": torch.get_num_threads(),
        "thread_probe": {str(t): v for t, v in probe.items()},  # threads -> steps/s
        "probe_steps": settings.probe_steps,
        "setup_and_warmup_s": setup_s,
        "timed_steps": block * settings.blocks,
        "block_steps": block,
        "repeat_s": times,
        "median_s": median_s,
        "env_steps_per_s": block / median_s,
        "num_timesteps": int(model.num_timesteps),
        "numpy_env_only_steps_per_s": env_only,
    }


def summary(sb3: dict[str, Any]) -> str:
    """One paragraph on a ``measure_sb3`` result, for the terminal."""
    probes = ", ".join(f"{t} threads {si(v)}" for t, v in sb3["thread_probe"].items())
    return (
        f"Peer: SB3 DQN (torch CPU, {sb3['torch_threads']} thread(s); probe: {probes} "
        f"steps/s) on {sb3['env']} (obs {sb3['observation_size']} floats): "
        f"[bold]{si(sb3['env_steps_per_s'])} env-steps/s[/bold], median of "
        f"{len(sb3['repeat_s'])} x {sb3['block_steps']} steps after learning_starts="
        f"{sb3['learning_starts']} (batch {sb3['batch_size']} every {sb3['train_freq']} "
        f"steps = {sb3['samples_per_env_step']:g} samples/env step). The env alone: "
        f"{si(sb3['numpy_env_only_steps_per_s'])} steps/s."
    )


def measure_or_skip(
    run: BenchRun, settings: Settings, skip: str | None = None
) -> tuple[dict[str, Any] | None, str | None]:
    """(``measure_sb3`` result or None, why it was not measured or None); prints which.

    ``skip``: a reason not to measure given by the caller (e.g. a command-line flag).
    """
    skipped = skip or sb3_unavailable()
    if skipped is not None:
        run.console.print(f"[yellow]SB3 peer {escape(skipped)}: the ratios and target checks are not measured.",
                          soft_wrap=True)  # fmt: skip
        return None, skipped
    with run.console.status("SB3 DQN peer"):
        return measure_sb3(settings), None


def add_arguments(parser: Any, *, prefix: str = "") -> None:
    """``--{prefix}steps`` and ``--{prefix}env`` (``prefix="sb3-"`` in train_throughput)."""
    parser.add_argument(f"--{prefix}steps", type=at_least(1), help="timed SB3 steps")
    parser.add_argument(
        f"--{prefix}env",
        choices=ENVS,
        default="adapter",
        help="SB3 trains on jaxgen's Gymnasium adapter (same env) or the plain NumPy env",
    )


def settings_for(quick: bool, steps: int | None, env: str, flag: str = "--steps") -> Settings:
    """QUICK or FULL with the command line's ``steps`` (if given; ``flag``) and ``env``."""
    settings = dataclasses.replace(QUICK if quick else FULL, env=env)
    if steps is not None:
        settings = dataclasses.replace(settings, steps=steps)
    if settings.steps < settings.blocks:
        raise SystemExit(f"need {flag} >= {settings.blocks}, got {settings.steps}")
    return settings


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, "sb3_peer", quick="1,000 timed steps in one block")
    add_arguments(parser)
    args = parser.parse_args(argv)
    settings = settings_for(args.quick, args.steps, args.env)
    run = BenchRun("sb3_peer", args.quick)
    sb3, skipped = measure_or_skip(run, settings)
    if sb3 is not None:
        run.console.print(summary(sb3), soft_wrap=True)
    fields = {"sb3_included": sb3 is not None, "sb3_skipped_reason": skipped, "sb3": sb3}
    run.finish(args.out, fields, settings=settings, packages=PACKAGES)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
