"""The Table 1 study: every method of the protocol on the same held-out maps, n = 1..5.

``run_reproduce(config, out)`` runs, for each agent count n, on ONE held-out map set:

  * ``random_walk``, ``random_waypoints``, ``greedy``: as in ``jaxgen.study`` (one run each; their
    CIs are bootstrap CIs over maps).
  * ``ga``: Stage 1 of Algorithm 1 for every seed (one vmapped GA; follower-rollout fitness on M
    fixed training maps, scored over ``jaxgen.study.ga_horizon(n)`` steps), then the waypoint
    follower with that seed's W* on every held-out map.
  * ``ddqn``: the Double DQN with no waypoints, S seeds vmapped.
  * ``ga_ddqn``: the hybrid (``jaxgen.pipeline``): Stage 2 trained with each seed's W* (the same
    Stage 1 as ``ga``), evaluated with that W* on every held-out map.
  * ``lower_bound``: the makespan lower bound of each map (``jaxgen.study.lower_bound_result``).

Learned methods (``ga``, ``ddqn``, ``ga_ddqn``) report the mean over seeds and a 95% bootstrap CI
over seeds (``jaxgen.evaluate.combine_seeds``), as the protocol asks; their per-seed numbers are
in ``results.json``. All methods at one n share the per-map rollout keys (common random numbers).
Q-policies act greedily (epsilon 0, invalid moves masked).

Output folder (``write_outputs``): ``table1.md``, ``table1.csv``, ``results.json`` (schema
``RESULTS_SCHEMA``, documented in ``SCHEMA_DOC``), ``fig3_random_waypoints.png``,
``fig4_ga_waypoints.png``, ``fig5_ga_fitness.png``, ``fig6_coverage_vs_agents.png``,
``coverage_vs_steps.png``, ``hybrid_episode.gif``, and ``parts/`` (one file per finished piece, so
an interrupted run resumes where it stopped; training pieces also keep orbax checkpoints there).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import pickle
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

import jaxgen
from jaxgen._files import atomic_write_bytes, atomic_write_text
from jaxgen.baselines import make_rollout
from jaxgen.dqn import DQNConfig, QNetwork, q_policy, run_training
from jaxgen.env import EnvParams
from jaxgen.evaluate import (
    BUDGETS,
    DEFAULT_HELDOUT,
    EvalResult,
    combine_seeds,
    evaluate_policy,
    evaluate_seeds,
    result_rows,
)
from jaxgen.evaluate.report import _clean
from jaxgen.ga import GAConfig
from jaxgen.pipeline import WAYPOINT_PROTOCOL, GAStage, run_ga_stage, run_hybrid
from jaxgen.study import (
    _controllers,
    _fitness,
    _follower,
    _load_maps,
    _Progress,
    eval_key,
    ga_horizon,
    lower_bound_result,
    waypoints_for,
)

METHODS = ("random_walk", "random_waypoints", "ga", "ddqn", "ga_ddqn", "greedy", "lower_bound")
LEARNED = ("ga", "ddqn", "ga_ddqn")
RESULTS_SCHEMA = "jaxgen-reproduce-v1"
# The paper's Table 1 (10x10, coverage % at T = 100): ranges over n = 1..5 as the brief gives
# them; per-n values are not given, so none are invented here.
PAPER_TABLE1 = {"ga": (63.0, 72.0), "ddqn": (72.0, 83.0), "ga_ddqn": (86.3, 94.5)}
SCHEMA_DOC = {
    "schema": RESULTS_SCHEMA,
    "rows": "list, one object per (method, num_agents, budget)",
    "method": list(METHODS),
    "budget": list(BUDGETS),
    "coverage_mean": "% of coverable cells covered at the budget, mean (over seeds for learned "
    "methods, over maps otherwise); null for lower_bound",
    "coverage_ci": "[low, high] 95% bootstrap CI in % (over seeds for ga/ddqn/ga_ddqn, over maps "
    "otherwise)",
    "ci_over": "'seeds' or 'maps'",
    "steps_to_90, steps_to_100": "mean steps to 90% / 100% coverage, censored at the budget",
    "reached_90, reached_100": "share of maps reaching 90% / 100% within the budget",
    "overlap": "agent-steps ending on an already covered cell / (n T)",
    "collisions": "blocked moves per episode",
    "makespan_over_lb": "steps to 100% / LB on the maps that reach 100% (null if none)",
    "meta": "run metadata: config, seeds, map-set SHA-256, versions, wall times, waypoint protocol",
}
TRAIN_ENV_STEPS_EXPONENT = 0.35


def _ga_default() -> GAConfig:
    return GAConfig(population_size=16, generations=10, num_maps=4, rollout_steps=100)


@dataclasses.dataclass(frozen=True)
class ReproduceConfig:
    """What ``jaxgen reproduce`` runs (defaults: the protocol's full study).

    Attributes:
      num_agents: agent counts n.
      seeds: training seeds of every learned method (5 in the protocol).
      num_maps: held-out maps (the first N of the protocol's held-out stream).
      knowledge: "private" (the paper's) or "shared".
      height, width, density, family: the map family (default: the paper family).
      budgets: budget names (must include T100).
      ga: Stage 1 settings; ``num_waypoints`` becomes k(n) and ``rollout_steps`` the GA horizon.
      dqn: Stage 2 settings; ``total_env_steps`` becomes ``train_env_steps(n)``.
      train_env_steps: env steps per seed at n = 1; n agents get
        ``train_env_steps / n ** 0.35`` (rounded to whole chunks): each env step gives n
        transitions to the shared network, but a larger team needs a policy that also handles
        the other agents (measured: DDQN-only n = 3 needs ~2.8M env steps for 99%, n = 5 ~1M).
      eval_seed: seed of the held-out rollout keys (shared by all methods at one n).
    """

    num_agents: tuple[int, ...] = (1, 2, 3, 4, 5)
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    num_maps: int = 1000
    knowledge: str = "private"
    height: int = DEFAULT_HELDOUT["height"]
    width: int = DEFAULT_HELDOUT["width"]
    density: float = DEFAULT_HELDOUT["density"]
    family: str = DEFAULT_HELDOUT["family"]
    budgets: tuple[str, ...] = BUDGETS
    ga: GAConfig = dataclasses.field(default_factory=_ga_default)
    dqn: DQNConfig = dataclasses.field(default_factory=DQNConfig)
    train_env_steps: int = 3_000_000
    eval_seed: int = 0

    def __post_init__(self) -> None:
        agents = tuple(self.num_agents)
        if not agents or any(
            isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1 for n in agents
        ):
            raise ValueError(f"num_agents must be integers >= 1, got {self.num_agents!r}")
        if len(set(agents)) != len(agents):
            raise ValueError(f"num_agents must be distinct, got {self.num_agents!r}")
        cells = self.height * self.width
        if max(agents) > cells // 2:
            raise ValueError(
                f"num_agents={max(agents)} is too many for a {self.height}x{self.width} grid"
                f" (at most {cells // 2}, half its cells)"
            )
        seeds = tuple(self.seeds)
        if (
            not seeds
            or len(set(seeds)) != len(seeds)
            or any(
                isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0 for s in seeds
            )
        ):
            raise ValueError(f"seeds must be distinct integers >= 0, got {self.seeds!r}")
        for name in ("num_maps", "train_env_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if self.knowledge not in ("private", "shared"):
            raise ValueError(f"knowledge must be 'private' or 'shared', got {self.knowledge!r}")
        if "T100" not in self.budgets or any(b not in BUDGETS for b in self.budgets):
            raise ValueError(
                f"budgets must be among {BUDGETS} and include 'T100', got {self.budgets}"
            )
        if not isinstance(self.ga, GAConfig) or self.ga.fitness != "rollout":
            raise ValueError("ga must be a GAConfig with fitness='rollout'")
        if not isinstance(self.dqn, DQNConfig):
            raise ValueError(f"dqn must be a DQNConfig, got {type(self.dqn).__name__}")
        object.__setattr__(self, "num_agents", tuple(int(n) for n in agents))
        object.__setattr__(self, "seeds", tuple(int(s) for s in seeds))
        object.__setattr__(self, "budgets", tuple(self.budgets))
        for n in self.num_agents:
            self.dqn_config(n)  # a budget too small for one chunk fails here, not after the GA

    def dqn_config(self, num_agents: int) -> DQNConfig:
        """Stage 2 config for n agents (``total_env_steps`` scaled, whole chunks)."""
        return self.dqn.with_env_steps(self.train_env_steps / num_agents**TRAIN_ENV_STEPS_EXPONENT)

    def ga_config(self, num_agents: int) -> GAConfig:
        """Stage 1 config for n agents (k(n), the GA horizon)."""
        k = waypoints_for(num_agents, self.height, self.width)
        horizon = ga_horizon(
            num_agents, self.height, self.width, self.density, self.ga.rollout_steps
        )
        return self.ga.replace(num_waypoints=k, rollout_steps=horizon)

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["ga"] = dataclasses.asdict(self.ga)
        out["dqn"] = self.dqn.to_dict()
        out["num_agents"] = list(self.num_agents)
        out["seeds"] = list(self.seeds)
        out["budgets"] = list(self.budgets)
        return out


def quick_config(**overrides: Any) -> ReproduceConfig:
    """The ``--quick`` study: n = 1, 3, 5, 2 seeds, 100 maps, a small GA, short training.

    A first look in a few minutes; its learned methods are far from converged (see the full run).
    """
    settings: dict[str, Any] = dict(
        num_agents=(1, 3, 5),
        seeds=(0, 1),
        num_maps=100,
        ga=GAConfig(population_size=8, generations=4, num_maps=2, rollout_steps=100),
        dqn=DQNConfig(chunk_iterations=100, learning_starts=5_000, epsilon_decay_steps=100_000),
        train_env_steps=600_000,
    )
    settings.update(overrides)
    return ReproduceConfig(**settings)


# ------------------------------------------------------------------------------------ pieces


class _Parts:
    """One pickle per finished piece in ``out/parts`` (written atomically), for ``--resume``."""

    def __init__(self, out: Path):
        self.dir = out / "parts"
        self.dir.mkdir(parents=True, exist_ok=True)

    def path(self, name: str) -> Path:
        return self.dir / f"{name}.pkl"

    def get(self, name: str) -> Any:
        path = self.path(name)
        if not path.exists():
            return None
        with open(path, "rb") as f:
            return pickle.load(f)

    def put(self, name: str, value: Any) -> Any:
        atomic_write_bytes(self.path(name), pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL))
        return value


@dataclasses.dataclass
class ReproduceResult:
    """Everything the study made (``write_outputs`` turns it into files)."""

    config: ReproduceConfig
    results: list[EvalResult]
    ga_stages: dict[int, GAStage]
    params: dict[tuple[str, int], Any]  # (method, n) -> Q-network params with a seed axis
    meta: dict[str, Any]

    def result(self, method: str, num_agents: int) -> EvalResult:
        for r in self.results:
            if r.method == method and r.num_agents == num_agents:
                return r
        raise KeyError(f"no result for method={method!r}, num_agents={num_agents}")

    def rows(self) -> list[dict[str, Any]]:
        rows = result_rows(self.results)
        for row in rows:
            row["ci_over"] = "seeds" if row["method"] in LEARNED else "maps"
        return rows


_FACTORIES: dict[tuple, Callable] = {}


def _q_factory(network: QNetwork, mask_actions: bool) -> Callable:
    """One policy factory object per network shape, so evaluations share compilations."""
    key = (network.num_actions, tuple(network.hidden), tuple(network.conv_channels),
           network.use_grid, mask_actions)  # fmt: skip
    if key not in _FACTORIES:
        _FACTORIES[key] = lambda p: q_policy(network, p, mask_actions)
    return _FACTORIES[key]


def _network(env, config: DQNConfig) -> QNetwork:
    return QNetwork(env.num_actions, config.hidden, config.conv_channels, config.use_grid)


def run_reproduce(
    config: ReproduceConfig,
    out: str | Path,
    *,
    resume: bool = False,
    progress: bool = True,
    cache_dir: str | Path | None = None,
    log: Callable[[str], None] | None = None,
    mesh: Any = None,
) -> ReproduceResult:
    """Runs the study into ``out`` (pieces in ``out/parts``; see the module docstring).

    Args:
      config: what to run.
      out: the results folder (must exist; the CLI checks it may be written).
      resume: reuse finished pieces in ``out/parts`` and resume training from its checkpoints;
        the saved config must equal ``config``.
      progress: rich progress bars.
      cache_dir: held-out map cache (default ``$JAXGEN_CACHE_DIR/mapsets``).
      log: called with one line per finished piece (default: the progress console).
      mesh: a ``jaxgen.distributed.make_mesh`` mesh: training seeds are split across its devices
        (the numbers do not depend on it, up to float32 round-off).

    Raises:
      ValueError: ``resume`` with a different saved config, or pieces left from another run
        without ``resume``.
    """
    wall_start = time.perf_counter()
    out = Path(out)
    parts = _Parts(out)
    config_path = out / "parts" / "config.json"
    config_json = json.dumps(_clean(config.to_dict()), sort_keys=True)
    if config_path.exists():
        if not resume:
            raise ValueError(f"{out} holds pieces of an earlier run; pass resume to continue it")
        if config_path.read_text() != config_json:
            raise ValueError(
                f"{out} holds a run with another config; resume needs the same options"
                f" (saved: {config_path})"
            )
    else:
        atomic_write_text(config_path, config_json)

    maps, map_meta, sha256 = _load_maps(
        config.family, config.height, config.width, config.density, config.num_maps, cache_dir
    )
    params = EnvParams(obstacle_density=float(config.density), max_steps=100)
    common = dict(map_set_sha256=sha256, budgets=config.budgets)
    results: dict[tuple[str, int], EvalResult] = {}
    ga_stages: dict[int, GAStage] = {}
    trained: dict[tuple[str, int], Any] = {}
    timings: dict[str, float] = {}
    seeds = config.seeds
    num_pieces = len(config.num_agents) * 6
    with _Progress(progress, float(num_pieces)) as bar:

        def piece(name: str, n: int, fn: Callable[[], Any]) -> Any:
            tag = f"{name}-n{n}"
            value = parts.get(tag) if resume else None
            if value is None:
                bar.start(f"n={n} {name}")
                t0 = time.perf_counter()
                value = parts.put(tag, fn())
                timings[tag] = time.perf_counter() - t0
                text = _describe(name, n, value, timings[tag])
            else:
                timings[tag] = 0.0
                text = f"n={n} {name}: reused from {parts.path(tag).name}"
            bar.done(1.0, text)
            if log is not None:
                log(text)
            return value

        for n in config.num_agents:
            key = eval_key(config.eval_seed, n)
            k = waypoints_for(n, config.height, config.width)
            env, walk, greedy = _controllers(config.height, config.width, n, config.knowledge)
            env_wp, follower = _follower(config.height, config.width, n, k, config.knowledge)
            ga_config = config.ga_config(n)
            dqn_config = config.dqn_config(n)
            extra = {"study": "reproduce", "family": config.family, "density": config.density}

            def baselines(n=n, key=key, env=env, walk=walk, greedy=greedy, env_wp=env_wp,
                          follower=follower, k=k, extra=extra):  # fmt: skip
                found = {}
                for method, e, policy, more in (
                    ("random_walk", env, walk, {}),
                    ("random_waypoints", env_wp, follower, {"num_waypoints": k}),
                    ("greedy", env, greedy, {}),
                ):
                    found[method] = evaluate_policy(
                        e, policy, maps, params, key, method=method, seed=config.eval_seed,
                        extra_meta={**extra, **more}, **common,
                    )  # fmt: skip
                found["lower_bound"] = lower_bound_result(found["random_walk"], key)
                return found

            for method, result in piece("baselines", n, baselines).items():
                results[method, n] = result

            fitness_fn = _fitness(
                env_wp, ga_config, seeds[0], config.family, config.height, config.width, params
            )

            def ga_search(fitness_fn=fitness_fn, ga_config=ga_config, n=n):
                return run_ga_stage(fitness_fn, ga_config, seeds, n)

            stage = piece("ga_search", n, ga_search)
            ga_stages[n] = stage

            def ga_eval(stage=stage, env_wp=env_wp, follower=follower, key=key, k=k, extra=extra):
                per_seed = [
                    evaluate_policy(
                        env_wp,
                        follower,
                        maps,
                        params,
                        key,
                        stage.best[i],
                        method="ga",
                        seed=s,
                        extra_meta={**extra, "num_waypoints": k, "ga_best": stage.best[i].tolist()},
                        **common,
                    )  # fmt: skip
                    for i, s in enumerate(seeds)
                ]
                return combine_seeds(per_seed, key)

            results["ga", n] = piece("ga", n, ga_eval)

            for method in ("ddqn", "ga_ddqn"):
                env_m = env if method == "ddqn" else env_wp
                ckpt = out / "parts" / f"ckpt-{method}-n{n}"

                def train(method=method, env_m=env_m, ckpt=ckpt, stage=stage, n=n,
                          dqn_config=dqn_config, ga_config=ga_config, fitness_fn=fitness_fn):  # fmt: skip
                    t0 = time.perf_counter()
                    if method == "ddqn":
                        tr = run_training(
                            env_m, dqn_config, seeds, env_params=params, checkpoint_dir=ckpt,
                            resume=True, progress=progress, tag={"method": "ddqn"}, mesh=mesh,
                        )  # fmt: skip
                    else:
                        tr = run_hybrid(
                            env_m, ga_config, dqn_config, fitness_fn, seeds, env_params=params,
                            ga_stage=stage, checkpoint_dir=ckpt, resume=True, progress=progress, mesh=mesh,
                        ).training  # fmt: skip
                    return {
                        "params": jax.device_get(tr.params),
                        "env_steps": tr.env_steps,
                        "compile_s": tr.compile_s,
                        "run_s": tr.run_s,
                        "env_steps_per_s": tr.env_steps * len(seeds) / max(tr.run_s, 1e-9),
                        "final_train_coverage": np.asarray(tr.metrics["episode_coverage"][-1]),
                        "wall_time_s": time.perf_counter() - t0,
                    }

                training = piece(f"train_{method}", n, train)
                trained[method, n] = training

                def learned_eval(method=method, env_m=env_m, training=training, stage=stage,
                                 dqn_config=dqn_config, key=key, k=k, extra=extra):  # fmt: skip
                    factory = _q_factory(_network(env_m, dqn_config), dqn_config.mask_actions)
                    per_seed = evaluate_seeds(
                        env_m, factory, training["params"], maps, params, key,
                        None if method == "ddqn" else stage.best, method=method, seeds=seeds,
                        extra_meta={**extra, "num_waypoints": env_m.num_waypoints,
                                    "epsilon": 0.0,
                                    "train_env_steps_per_seed": training["env_steps"],
                                    "train_run_s": training["run_s"]}, **common,
                    )  # fmt: skip
                    return combine_seeds(per_seed, key)

                results[method, n] = piece(method, n, learned_eval)

    ordered = [results[m, n] for m in METHODS for n in config.num_agents]
    meta = {
        "schema": RESULTS_SCHEMA,
        "command": "reproduce",
        "config": config.to_dict(),
        "seeds": list(seeds),
        "eval_seed": config.eval_seed,
        "map_set_sha256": sha256,
        "map_set": map_meta,
        "num_maps": config.num_maps,
        "knowledge": config.knowledge,
        "waypoint_protocol": WAYPOINT_PROTOCOL,
        "num_waypoints": {
            str(n): waypoints_for(n, config.height, config.width) for n in config.num_agents
        },  # fmt: skip
        "ga_horizon": {str(n): config.ga_config(n).rollout_steps for n in config.num_agents},
        "train_env_steps_per_seed": {
            str(n): config.dqn_config(n).env_steps for n in config.num_agents
        },  # fmt: skip
        "training": {
            f"{m}-n{n}": {k: v for k, v in t.items() if k != "params"}
            for (m, n), t in trained.items()
        },
        "ga": {str(n): s.to_dict() for n, s in ga_stages.items()},
        "piece_wall_time_s": timings,
        "resumed": resume,
        "ci": "95% bootstrap; over seeds for ga, ddqn, ga_ddqn; over maps for the others",
        "q_policy": "greedy (epsilon 0), invalid moves masked",
        "paper_table1": {
            "coverage_T100_range_over_n_1_to_5": {m: list(v) for m, v in PAPER_TABLE1.items()},
            "note": "the paper's numbers (ranges over n = 1..5), not ours",
        },
        "jaxgen_version": jaxgen.__version__,
        "jax_version": jax.__version__,
        "backend": jax.default_backend(),
        "wall_time_s": time.perf_counter() - wall_start,
    }
    return ReproduceResult(config, ordered, ga_stages, {k: v["params"] for k, v in trained.items()},
                           meta)  # fmt: skip


def _describe(name: str, n: int, value: Any, seconds: float) -> str:
    if isinstance(value, EvalResult):
        s = value.summary["T100"]
        return (
            f"n={n} {name}: coverage@T100 {s.coverage_mean:.1f}% [{s.coverage_ci[0]:.1f},"
            f" {s.coverage_ci[1]:.1f}] ({seconds:.1f} s)"
        )
    if isinstance(value, dict) and "random_walk" in value:
        text = ", ".join(
            f"{m} {r.summary['T100'].coverage_mean:.1f}%"
            for m, r in value.items()
            if m != "lower_bound"
        )
        return f"n={n} baselines: {text} ({seconds:.1f} s)"
    if isinstance(value, GAStage):
        return f"n={n} GA: best training fitness {value.best_fitness.mean():.3f} ({seconds:.1f} s)"
    if isinstance(value, dict) and "env_steps" in value:
        return (
            f"n={n} {name}: {value['env_steps']} env steps/seed,"
            f" {value['env_steps_per_s']:.0f} env-steps/s ({seconds:.1f} s)"
        )
    return f"n={n} {name} ({seconds:.1f} s)"


# ------------------------------------------------------------------------------------ outputs


def _fmt_cov(row: dict[str, Any] | None) -> str:
    if row is None or row["coverage_mean"] is None or not math.isfinite(row["coverage_mean"]):
        return "—"
    low, high = row["coverage_ci"]
    return f"{row['coverage_mean']:.1f} [{low:.1f}, {high:.1f}]"


def table1_markdown(result: ReproduceResult) -> str:
    """Table 1 (coverage@T100) with the paper's ranges beside ours, then the tight protocol."""
    rows = {(r["method"], r["num_agents"], r["budget"]): r for r in result.rows()}
    agents = result.config.num_agents
    meta = result.meta
    lines = [
        "# Table 1 — coverage (%) of the coverable cells, 10x10 paper family"
        if (result.config.height, result.config.width) == (10, 10)
        else f"# Table 1 — coverage (%), {result.config.height}x{result.config.width}",
        "",
        f"jaxgen {meta['jaxgen_version']}, jax {meta['jax_version']}; {result.config.num_maps}"
        f" held-out maps, SHA-256 `{meta['map_set_sha256']}`; knowledge"
        f" {result.config.knowledge}; seeds {list(result.config.seeds)} (learned methods: mean"
        f" over seeds, 95% bootstrap CI over seeds; others: CI over maps); eval seed"
        f" {result.config.eval_seed}; wall time {meta['wall_time_s']:.0f} s.",
        "",
        "## Paper protocol (T = 100)",
        "",
        "| method | " + " | ".join(f"n={n}" for n in agents) + " | paper (n=1..5) |",
        "|---|" + "---|" * (len(agents) + 1),
    ]
    for method in METHODS:
        if method == "lower_bound":
            continue
        paper = PAPER_TABLE1.get(method)
        paper_text = f"{paper[0]:g}–{paper[1]:g} (paper)" if paper else ""
        cells = [_fmt_cov(rows.get((method, n, "T100"))) for n in agents]
        lines.append(f"| {method} | " + " | ".join(cells) + f" | {paper_text} |")
    lines.append(
        "| mean LB (steps) | "
        + " | ".join(f"{result.result('lower_bound', n).meta['lb_mean']:.1f}" for n in agents)
        + " | |"
    )
    if "tight" in result.config.budgets:
        lines += [
            "",
            "## Tight protocol (T = ceil(1.3 LB) per map)",
            "",
            "coverage % [95% CI]; makespan / LB on the maps reaching 100% within the budget (<= 1.3"
            " by construction) and the share of maps that do.",
            "",
            "| method | " + " | ".join(f"n={n}" for n in agents) + " |",
            "|---|" + "---|" * len(agents),
        ]
        for method in METHODS[:-1]:
            cells = []
            for n in agents:
                row = rows.get((method, n, "tight"))
                ratio = row["makespan_over_lb"] if row else None
                ratio_text = (
                    f"{ratio:.2f}x LB ({100 * row['reached_100']:.0f}%)"
                    if ratio is not None and math.isfinite(ratio)
                    else "— (0%)"
                )
                cells.append(f"{_fmt_cov(row)}; {ratio_text}")
            lines.append(f"| {method} | " + " | ".join(cells) + " |")
        lines += ["", "Makespan / LB at T = 100 (maps reaching 100%):", ""]
        lines.append("| method | " + " | ".join(f"n={n}" for n in agents) + " |")
        lines.append("|---|" + "---|" * len(agents))
        for method in METHODS[:-1]:
            cells = []
            for n in agents:
                row = rows.get((method, n, "T100"))
                ratio = row["makespan_over_lb"] if row else None
                cells.append(f"{ratio:.2f}" if ratio is not None and math.isfinite(ratio) else "—")
            lines.append(f"| {method} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Waypoints: {WAYPOINT_PROTOCOL}.",
        "",
        "The paper's numbers are the ranges over n = 1..5 given for its Table 1; they come from"
        " the paper, not from this run.",
        "",
    ]
    return "\n".join(lines)


def table1_csv(result: ReproduceResult) -> str:
    fields = [
        "method", "num_agents", "budget", "coverage_mean", "coverage_ci_low", "coverage_ci_high",
        "ci_over", "steps_to_90", "steps_to_100", "reached_90", "reached_100", "overlap",
        "collisions", "makespan_over_lb",
    ]  # fmt: skip
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    for row in result.rows():
        flat = {k: row.get(k) for k in fields}
        flat["coverage_ci_low"], flat["coverage_ci_high"] = row["coverage_ci"]
        writer.writerow({k: ("" if v is None or (isinstance(v, float) and not math.isfinite(v))
                             else v) for k, v in flat.items()})  # fmt: skip
    return buffer.getvalue()


def results_json(result: ReproduceResult) -> str:
    per_seed = {
        f"{r.method}-n{r.num_agents}": r.meta.get("per_seed")
        for r in result.results
        if r.method in LEARNED
    }
    document = {
        "schema": RESULTS_SCHEMA,
        "schema_doc": SCHEMA_DOC,
        "meta": result.meta,
        "rows": result.rows(),
        "per_seed": per_seed,
    }
    return json.dumps(_clean(document), indent=1, allow_nan=False) + "\n"


def write_outputs(result: ReproduceResult, out: str | Path, figures: bool = True) -> list[Path]:
    """Writes the tables, results.json and (``figures``) the PNGs and the GIF, each atomically."""
    out = Path(out)
    paths = []
    for name, text in (
        ("table1.md", table1_markdown(result)),
        ("table1.csv", table1_csv(result)),
        ("results.json", results_json(result)),
    ):
        atomic_write_text(out / name, text)
        paths.append(out / name)
    if figures:
        paths += _figures(result, out)
    return paths


def _figures(result: ReproduceResult, out: Path) -> list[Path]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from jaxgen.env import render

    config = result.config
    maps, _, _ = _load_maps(
        config.family, config.height, config.width, config.density, config.num_maps, None
    )
    grid_map = jax.tree.map(lambda x: x[0], maps)
    params = EnvParams(obstacle_density=float(config.density), max_steps=100)
    n_fig = config.num_agents[len(config.num_agents) // 2]
    k = waypoints_for(n_fig, config.height, config.width)
    env_wp, follower = _follower(config.height, config.width, n_fig, k, config.knowledge)
    key = jax.random.fold_in(eval_key(config.eval_seed, n_fig), 0)
    paths = []

    def episode(policy, waypoints, env=env_wp, record=False):
        rollout = make_rollout(env, policy, 100, record_states=record)
        return jax.jit(rollout)(key, grid_map, params, waypoints)

    for name, label, wp in (
        ("fig3_random_waypoints.png", "random waypoints", None),
        ("fig4_ga_waypoints.png", f"GA W* (seed {config.seeds[0]})",
         result.ga_stages[n_fig].best[0]),
    ):  # fmt: skip
        _, final, _ = episode(follower, wp)
        cov = 100.0 * float(jaxgen.coverage(final))
        title = f"{label}\nn={n_fig}, k={k}: coverage {cov:.1f}% at T=100"
        paths.append(render.save_png(final, out / name, title=title))

    fig = Figure(figsize=(7.0, 4.5), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for n in config.num_agents:
        hist = result.ga_stages[n].history
        best = np.asarray(hist.best, np.float64)  # (S, G + 1)
        (line,) = ax.plot(best.mean(0), label=f"n={n} best")
        ax.plot(np.asarray(hist.mean, np.float64).mean(0), linestyle="--", color=line.get_color())
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness (training maps)")
    ax.set_title(
        f"GA fitness vs generation (solid: best so far, dashed: mean; {len(config.seeds)} seeds)"
    )
    ax.legend(fontsize=8)
    path = out / "fig5_ga_fitness.png"
    _save_fig(fig, path)
    paths.append(path)

    rows = {(r["method"], r["num_agents"], r["budget"]): r for r in result.rows()}
    budgets = [b for b in ("T100", "tight") if b in config.budgets]
    fig = Figure(figsize=(6.0 * len(budgets), 4.5), dpi=120)
    FigureCanvasAgg(fig)
    for i, budget in enumerate(budgets):
        ax = fig.add_subplot(1, len(budgets), i + 1)
        for method in METHODS[:-1]:
            mean = np.array([rows[method, n, budget]["coverage_mean"] for n in config.num_agents])
            ci = np.array([rows[method, n, budget]["coverage_ci"] for n in config.num_agents])
            ax.errorbar(config.num_agents, mean, yerr=[mean - ci[:, 0], ci[:, 1] - mean],
                        marker="o", capsize=3, label=method)  # fmt: skip
        ax.set_xlabel("agents n")
        ax.set_ylabel(f"coverage % at {budget}")
        ax.set_xticks(list(config.num_agents))
        ax.set_title(f"coverage vs agents ({budget}, 95% CI)")
        ax.legend(fontsize=7)
    path = out / "fig6_coverage_vs_agents.png"
    _save_fig(fig, path)
    paths.append(path)

    fig = Figure(figsize=(4.0 * len(config.num_agents), 3.8), dpi=100)
    FigureCanvasAgg(fig)
    for i, n in enumerate(config.num_agents):
        ax = fig.add_subplot(1, len(config.num_agents), i + 1)
        for method in METHODS[:-1]:
            ax.plot(result.result(method, n).mean_coverage_curve(), label=method)
        ax.axvline(100, color="0.6", linestyle=":")
        ax.set_title(f"n={n}")
        ax.set_xlabel("step")
        ax.set_ylim(0, 101)
        if i == 0:
            ax.set_ylabel("mean coverage %")
            ax.legend(fontsize=7)
    path = out / "coverage_vs_steps.png"
    _save_fig(fig, path)
    paths.append(path)

    params_q = result.params["ga_ddqn", n_fig]
    policy = q_policy(
        _network(env_wp, config.dqn),
        jax.tree.map(lambda x: x[0], params_q),
        config.dqn.mask_actions,
    )
    initial, _, trace = episode(policy, result.ga_stages[n_fig].best[0], record=True)
    frames = jax.tree.map(
        lambda a, b: np.concatenate([np.asarray(a)[None], np.asarray(b)]), initial, trace.states
    )
    path = render.animate(frames, out / "hybrid_episode.gif", fps=6,
                          title=f"GA+DDQN, n={n_fig}, seed {config.seeds[0]}")  # fmt: skip
    paths.append(path)
    return paths


def _save_fig(fig: Any, path: Path) -> None:
    buffer = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buffer, format="png")
    atomic_write_bytes(path, buffer.getvalue())


def summary_table(result: ReproduceResult) -> Any:
    """A rich table of coverage@T100 (method x n) with the paper's ranges, for the terminal."""
    from rich.table import Table

    rows = {(r["method"], r["num_agents"], r["budget"]): r for r in result.rows()}
    table = Table(title="Table 1 — coverage % at T=100 [95% CI]")
    table.add_column("method")
    for n in result.config.num_agents:
        table.add_column(f"n={n}", justify="right")
    table.add_column("paper (n=1..5)", justify="right")
    for method in METHODS[:-1]:
        paper = PAPER_TABLE1.get(method)
        table.add_row(
            method,
            *[_fmt_cov(rows.get((method, n, "T100"))) for n in result.config.num_agents],
            f"{paper[0]:g}–{paper[1]:g}" if paper else "",
        )
    return table


__all__ = [
    "LEARNED",
    "METHODS",
    "PAPER_TABLE1",
    "RESULTS_SCHEMA",
    "SCHEMA_DOC",
    "ReproduceConfig",
    "ReproduceResult",
    "quick_config",
    "results_json",
    "run_reproduce",
    "summary_table",
    "table1_csv",
    "table1_markdown",
    "write_outputs",
]
