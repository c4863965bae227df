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
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

import jaxgen
from jaxgen._files import atomic_write_bytes, atomic_write_text
from jaxgen._signals import Interrupted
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
# Readable method names for table1.md and the figures; table1.csv and results.json keep the code
# names. The DDQN rows see only the 13 hand-made hint features (``jaxgen.env.constants.FEATURES``)
# unless ``DQNConfig.use_grid`` (then ``GRID_METHOD_LABELS``): not the paper's grid state.
METHOD_LABELS = {
    "random_walk": "random walk",
    "random_waypoints": "random waypoints",
    "ga": "GA (W* + follower)",
    "ddqn": "DDQN (hints obs.)",
    "ga_ddqn": "GA+DDQN (hints obs.)",
    "greedy": "greedy frontier",
    "lower_bound": "lower bound",
}
GRID_METHOD_LABELS = {"ddqn": "DDQN (grid + hints obs.)", "ga_ddqn": "GA+DDQN (grid + hints obs.)"}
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
    should_stop: Callable[[], bool] | None = None,
    keep_checkpoints: bool = False,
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
      should_stop: read before every piece and at every training chunk boundary (e.g.
        ``jaxgen._signals.StopRequest``); when True the run keeps what it has (finished pieces,
        a training checkpoint) and raises ``jaxgen._signals.Interrupted``.
      keep_checkpoints: keep each training piece's orbax checkpoints (``parts/ckpt-*``) after
        the piece is stored; by default they are deleted then (the piece holds the result).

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
    # Seconds per piece, kept in parts/ so that a resumed run still reports what each reused
    # piece took when it was computed.
    timings_path = out / "parts" / "timings.json"
    saved_timings = json.loads(timings_path.read_text()) if resume and timings_path.exists() else {}
    timings: dict[str, float] = {}
    reused: list[str] = []
    seeds = config.seeds
    num_pieces = len(config.num_agents) * 6
    with _Progress(progress, float(num_pieces)) as bar:

        def piece(name: str, n: int, fn: Callable[[], Any]) -> Any:
            tag = f"{name}-n{n}"
            value = parts.get(tag) if resume else None
            if value is None and should_stop is not None and should_stop():
                raise Interrupted(f"interrupted before n={n} {name}; finished pieces are kept")
            if value is None:
                bar.start(f"n={n} {name}")
                t0 = time.perf_counter()
                value = parts.put(tag, fn())
                timings[tag] = time.perf_counter() - t0
                saved_timings[tag] = timings[tag]
                atomic_write_text(timings_path, json.dumps(saved_timings, indent=1) + "\n")
                text = _describe(name, n, value, timings[tag])
            else:
                timings[tag] = float(saved_timings.get(tag, 0.0))
                reused.append(tag)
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
                            should_stop=should_stop, checkpoint_interval_s=60.0,
                        )  # fmt: skip
                    else:
                        tr = run_hybrid(
                            env_m, ga_config, dqn_config, fitness_fn, seeds, env_params=params,
                            ga_stage=stage, checkpoint_dir=ckpt, resume=True, progress=progress, mesh=mesh,
                            should_stop=should_stop, checkpoint_interval_s=60.0,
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
                if not keep_checkpoints:  # the stored piece holds the trained parameters
                    shutil.rmtree(ckpt, ignore_errors=True)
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
        "piece_wall_time_s": timings,  # reused pieces: the time they took when computed
        "pieces_reused": reused,
        "study_time_s": sum(timings.values()),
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


def _label(method: str, config: ReproduceConfig) -> str:
    """The readable name of ``method`` (``METHOD_LABELS``; DDQN rows say what they observe)."""
    if config.dqn.use_grid and method in GRID_METHOD_LABELS:
        return GRID_METHOD_LABELS[method]
    return METHOD_LABELS.get(method, method)


def _fmt_cov(row: dict[str, Any] | None) -> str:
    if row is None or row["coverage_mean"] is None or not math.isfinite(row["coverage_mean"]):
        return "—"
    low, high = row["coverage_ci"]
    return f"{row['coverage_mean']:.1f} [{low:.1f}, {high:.1f}]"


def _fmt_makespan(row: dict[str, Any] | None, unit: str = "") -> str:
    """``1.21x (37%)``: makespan / LB and the share of maps reaching 100%; "—" when none does."""
    share = row["reached_100"] if row else None
    ratio = row["makespan_over_lb"] if row else None
    if not share or ratio is None or not math.isfinite(ratio):
        return "— (no map at 100%)"
    percent = 100.0 * share
    share_text = f"{percent:.0f}%" if percent >= 1.0 else f"{percent:.2g}%"
    return f"{ratio:.2f}{unit} ({share_text})"


def table1_markdown(result: ReproduceResult) -> str:
    """Table 1 (coverage@T100) with the paper's ranges beside ours, then the tight protocol."""
    rows = {(r["method"], r["num_agents"], r["budget"]): r for r in result.rows()}
    config = result.config
    agents = config.num_agents
    meta = result.meta
    key = ", ".join(f"{_label(m, config)} (`{m}`)" for m in METHODS)
    if config.dqn.use_grid:
        obs = (
            "the DDQN rows (`ddqn`, `ga_ddqn`) observe the egocentric grid window and the 13"
            " hint features of `jaxgen.env.constants.FEATURES`"
        )
    else:
        obs = (
            '"hints obs.": the DDQN rows (`ddqn`, `ga_ddqn`) feed the Q-network only the 13'
            " hand-made hint features of `jaxgen.env.constants.FEATURES` (shortest-path hints"
            " towards the nearest uncovered cell and waypoint, their distances, position, share"
            " known covered; `DQNConfig.use_grid=False`), not the paper's grid state"
        )
    lines = [
        "# Table 1 — coverage (%) of the coverable cells, 10x10 paper family"
        if (config.height, config.width) == (10, 10)
        else f"# Table 1 — coverage (%), {config.height}x{config.width}",
        "",
        f"jaxgen {meta['jaxgen_version']}, jax {meta['jax_version']}; {config.num_maps}"
        f" held-out maps, SHA-256 `{meta['map_set_sha256']}`; knowledge"
        f" {config.knowledge}; seeds {list(config.seeds)} (learned methods: mean"
        f" over seeds, 95% bootstrap CI over seeds; others: CI over maps); eval seed"
        f" {config.eval_seed}; wall time {meta['wall_time_s']:.0f} s"
        + (
            f" (this run, which reused {len(meta['pieces_reused'])} finished pieces; all pieces"
            f" took {meta['study_time_s']:.0f} s when computed)."
            if meta.get("pieces_reused")
            else "."
        ),
        "",
        f"Methods (code name in the CSV and JSON): {key}; {obs}.",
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
        lines.append(f"| {_label(method, config)} | " + " | ".join(cells) + f" | {paper_text} |")
    lines.append(
        "| mean LB (steps) | "
        + " | ".join(f"{result.result('lower_bound', n).meta['lb_mean']:.1f}" for n in agents)
        + " | |"
    )
    if "tight" in config.budgets:
        # Per map, steps to 100% <= T = max(ceil(1.3 LB), 1), so makespan / LB <= ceil(1.3 LB) / LB:
        # above 1.3 whenever 1.3 LB is not a whole number (LB = 7: T = 10, up to 1.43).
        bounds = []
        for n in agents:
            lb = result.result("lower_bound", n)
            positive = lb.lower_bound > 0
            if np.any(positive):
                bounds.append(float(np.max(lb.tight_budget[positive] / lb.lower_bound[positive])))
        bound_text = f"; on these maps at most {max(bounds):.2f}" if bounds else ""
        lines += [
            "",
            "## Tight protocol (T = ceil(1.3 LB) per map)",
            "",
            "coverage % [95% CI]; then makespan / LB: the mean over the maps that reach 100%"
            " within the budget (learned methods: the mean of the seeds' means), with the share"
            " of maps that do in brackets (learned: mean over seeds); — where no map does. On one"
            " map makespan / LB <= ceil(1.3 LB) / LB, which is above 1.3 when 1.3 LB is not a"
            f" whole number (e.g. LB = 7 gives T = 10, up to 1.43{bound_text}), so values"
            " above 1.3 are possible.",
            "",
            "| method | " + " | ".join(f"n={n}" for n in agents) + " |",
            "|---|" + "---|" * len(agents),
        ]
        for method in METHODS[:-1]:
            cells = []
            for n in agents:
                row = rows.get((method, n, "tight"))
                cells.append(f"{_fmt_cov(row)}; {_fmt_makespan(row, 'x LB')}")
            lines.append(f"| {_label(method, config)} | " + " | ".join(cells) + " |")
        lines += [
            "",
            "Makespan / LB at T = 100 (mean over the maps reaching 100%; share of maps that do):",
            "",
        ]
        lines.append("| method | " + " | ".join(f"n={n}" for n in agents) + " |")
        lines.append("|---|" + "---|" * len(agents))
        for method in METHODS[:-1]:
            cells = [_fmt_makespan(rows.get((method, n, "T100"))) for n in agents]
            lines.append(f"| {_label(method, config)} | " + " | ".join(cells) + " |")
    grid_note = (
        ""
        if config.dqn.use_grid
        else " (this run: `DQNConfig.use_grid=False`, so the Q-network gets the waypoints through"
        " the shortest-path features only, not through a grid channel)"
    )
    lines += [
        "",
        f"Waypoints: {WAYPOINT_PROTOCOL}{grid_note}.",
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
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    from jaxgen.env import render
    from jaxgen.evaluate import bootstrap_ci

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
    methods = METHODS[:-1]
    colours = {m: f"C{i}" for i, m in enumerate(methods)}
    paths = []

    def episode(policy, waypoints, env=env_wp, record=False):
        rollout = make_rollout(env, policy, 100, record_states=record)
        return jax.jit(rollout)(key, grid_map, params, waypoints)

    for name, label, wp in (
        ("fig3_random_waypoints.png", f"{k} random waypoints + follower", None),
        ("fig4_ga_waypoints.png", f"GA W* (seed {config.seeds[0]}) + follower",
         result.ga_stages[n_fig].best[0]),
    ):  # fmt: skip
        _, final, _ = episode(follower, wp)
        cov = 100.0 * float(jaxgen.coverage(final))
        title = f"{label}\nheld-out map 0, n={n_fig}: coverage {cov:.1f}% at T=100"
        paths.append(render.save_png(final, out / name, title=title, legend=True))

    # fig5: GA fitness per generation, mean over seeds.
    fig = Figure(figsize=(7.0, 4.5), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    handles = []
    for n in config.num_agents:
        hist = result.ga_stages[n].history
        best = np.asarray(hist.best, np.float64).mean(0)  # (G + 1,), mean over seeds
        mean = np.asarray(hist.mean, np.float64).mean(0)
        generations = np.arange(best.shape[0])
        (line,) = ax.plot(generations, best, marker="o", markersize=3, label=f"n={n}")
        ax.plot(generations, mean, linestyle="--", color=line.get_color())
        handles.append(line)
    handles += [
        Line2D([], [], color="0.3", linestyle="-", label="best so far (solid)"),
        Line2D([], [], color="0.3", linestyle="--", label="population mean (dashed)"),
    ]
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("generation (0 = initial population)")
    ax.set_ylabel(
        f"fitness = {config.ga.alpha:g} coverage − {config.ga.beta:g} overlap (training maps)"
    )
    ax.set_title(f"GA fitness vs generation (mean over {len(config.seeds)} seeds)")
    ax.legend(handles=handles, fontsize=8, loc="lower right")
    path = out / "fig5_ga_fitness.png"
    _save_fig(fig, path)
    paths.append(path)

    # fig6: coverage vs n per budget; one legend for the figure, below the panels.
    rows = {(r["method"], r["num_agents"], r["budget"]): r for r in result.rows()}
    budgets = [b for b in ("T100", "tight") if b in config.budgets]
    budget_text = {"T100": "T = 100", "tight": "T = ceil(1.3 LB) per map"}
    fig = Figure(figsize=(5.5 * len(budgets), 4.8), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(budgets), sharey=True, squeeze=False)[0]
    for ax, budget in zip(axes, budgets, strict=True):
        for method in methods:
            mean = np.array([rows[method, n, budget]["coverage_mean"] for n in config.num_agents])
            ci = np.array([rows[method, n, budget]["coverage_ci"] for n in config.num_agents])
            ax.errorbar(config.num_agents, mean, yerr=[mean - ci[:, 0], ci[:, 1] - mean],
                        marker="o", capsize=3, color=colours[method],
                        label=_label(method, config))  # fmt: skip
        ax.set_xlabel("agents n")
        ax.set_xticks(list(config.num_agents))
        ax.set_title(f"budget {budget_text.get(budget, budget)}")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("coverage % (mean, 95% CI)")
    fig.suptitle(
        "Coverage vs team size (CI over seeds for GA, DDQN, GA+DDQN; over maps otherwise)",
        fontsize=10,
    )
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=3,
               fontsize=8, frameon=False)  # fmt: skip
    path = out / "fig6_coverage_vs_agents.png"
    _save_fig(fig, path)
    paths.append(path)

    # coverage_vs_steps: mean curve over maps and a 95% bootstrap band over maps. The rollouts
    # run to each n's longest budget (T = 100, or max ceil(1.3 LB) when larger), so all panels
    # share the x-range 0..100, the paper's budget.
    x_max = 100
    fig = Figure(figsize=(3.6 * len(config.num_agents) + 0.4, 4.2), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(config.num_agents), sharey=True, squeeze=False)[0]
    band_key = jax.random.key(config.eval_seed)
    for ax, n in zip(axes, config.num_agents, strict=True):
        for method in methods:
            r = result.result(method, n)
            curve = r.coverage_curve[:, : x_max + 1].astype(np.float64)  # (N, T + 1)
            steps = np.arange(curve.shape[1])
            low, high = bootstrap_ci(curve, jax.random.fold_in(band_key, n))
            ax.fill_between(steps, low, high, color=colours[method], alpha=0.2, linewidth=0)
            ax.plot(steps, curve.mean(0), color=colours[method], lw=1.3,
                    label=_label(method, config))  # fmt: skip
        if "tight" in config.budgets:
            tight = float(result.result("lower_bound", n).tight_budget.mean())
            if tight <= x_max:
                ax.axvline(tight, color="0.4", linestyle=":", lw=1.0)
            else:
                ax.text(0.98, 0.03, f"mean ceil(1.3 LB) = {tight:.0f} > {x_max}",
                        transform=ax.transAxes, ha="right", va="bottom", fontsize=7,
                        color="0.3")  # fmt: skip
        ax.set_title(f"n={n}")
        ax.set_xlabel("step t")
        ax.set_xlim(0, x_max)
        ax.set_ylim(0, 101)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("coverage % (mean over maps)")
    handles, labels = axes[0].get_legend_handles_labels()
    if "tight" in config.budgets:
        handles.append(Line2D([], [], color="0.4", linestyle=":", lw=1.0))
        labels.append("mean tight budget ceil(1.3 LB)")
    fig.suptitle(
        f"Coverage vs steps, {config.num_maps} held-out maps (x: steps 0..{x_max}, the paper's"
        " budget); bands: 95% bootstrap CI over maps\n(GA, DDQN, GA+DDQN: curve averaged over"
        f" {len(config.seeds)} seeds per map first; seed-to-seed spread is in Table 1)",
        fontsize=9,
    )
    fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=8, frameon=False)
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
    title = f"{_label('ga_ddqn', config)}, n={n_fig}, seed {config.seeds[0]}"
    path = render.animate(frames, out / "hybrid_episode.gif", fps=6, title=title, legend=True)
    paths.append(path)
    return paths


def _save_fig(fig: Any, path: Path) -> None:
    buffer = io.BytesIO()
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    fig.savefig(buffer, format="png")
    atomic_write_bytes(path, buffer.getvalue())


# Short names for the terminal table (80 columns); the key under it gives the full labels.
SHORT_LABELS = {
    "random_walk": "walk",
    "random_waypoints": "rand wp",
    "ga": "GA",
    "ddqn": "DDQN",
    "ga_ddqn": "GA+DDQN",
    "greedy": "greedy",
}


def _fmt_short(row: dict[str, Any] | None) -> str:
    """``mean±h`` with h the larger side of the 95% interval (bootstrap intervals need not be
    symmetric, so h never understates either side)."""
    if row is None or row["coverage_mean"] is None or not math.isfinite(row["coverage_mean"]):
        return "—"
    mean = row["coverage_mean"]
    low, high = row["coverage_ci"]
    return f"{mean:.1f}±{max(mean - low, high - mean):.1f}"


def summary_key(result: ReproduceResult) -> str:
    """The key of ``summary_table``'s short names, one line."""
    key = ", ".join(f"{SHORT_LABELS[m]} = {_label(m, result.config)}" for m in METHODS[:-1])
    return (
        f"Key: {key}; h = the larger side of the 95% CI (seeds for GA, DDQN, GA+DDQN; maps"
        " otherwise); paper = the range over n = 1..5 that the paper reports."
    )


def summary_table(result: ReproduceResult) -> Any:
    """A rich table of coverage@T100 (method x n) with the paper's ranges, for the terminal.

    Fits 80 columns for n = 1..5 (a log file or a narrow terminal gets no wrapped cells):
    short method names (``summary_key`` gives the full ones), cells ``mean±h`` (the exact
    intervals are in table1.md / results.json).
    """
    from rich import box
    from rich.table import Table

    rows = {(r["method"], r["num_agents"], r["budget"]): r for r in result.rows()}
    methods = METHODS[:-1]
    table = Table(
        title="Table 1: coverage % at T=100, mean±h",
        box=box.SIMPLE_HEAD,
        title_justify="left",
        pad_edge=False,
        show_edge=False,
        padding=(0, 1, 0, 0),  # one space + the divider: 5 agent counts fit 80 columns
    )
    table.add_column("method", no_wrap=True)
    for n in result.config.num_agents:
        table.add_column(f"n={n}", justify="right", no_wrap=True)
    table.add_column("paper", justify="right", no_wrap=True)
    for method in methods:
        paper = PAPER_TABLE1.get(method)
        table.add_row(
            SHORT_LABELS[method],
            *[_fmt_short(rows.get((method, n, "T100"))) for n in result.config.num_agents],
            f"{paper[0]:g}–{paper[1]:g}" if paper else "",
        )
    return table


__all__ = [
    "LEARNED",
    "METHODS",
    "METHOD_LABELS",
    "PAPER_TABLE1",
    "RESULTS_SCHEMA",
    "SCHEMA_DOC",
    "ReproduceConfig",
    "ReproduceResult",
    "quick_config",
    "results_json",
    "run_reproduce",
    "summary_key",
    "summary_table",
    "table1_csv",
    "table1_markdown",
    "write_outputs",
]
