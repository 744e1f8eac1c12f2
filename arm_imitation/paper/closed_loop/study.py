"""Closed-loop study: record → train → roll out over shapes × variants × methods × seeds × folds.

The jobs of the study; :mod:`.report` adds the command line, the markdown report and the plots.
A *fold* is a held-out demo index k (0..6): the policy trains on the other demos of the shape and
is rolled out from demo k. A *method spec* is ``name[:key=val,...]`` with name a policy
preset (``learn.policies.PRESETS``) and each key a TrainSettings field (``m2_linear:c1=10``).

Layout under ``work``: ``demos/<variant>/<Shape>/demo_*.mcap`` (recorded once, marked by
``.recorded.json``), ``runs/<variant>/<Shape>/<spec>/s<seed>_f<fold>/`` (the training run and its
``eval/metrics.json``) and ``jobs/<key>.json`` (the sweep store: one record per finished job).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from arm_imitation.atomic import atomic_write_json
from arm_imitation.errors import ConfigError, PlantCheckError
from arm_imitation.eval.scenarios import SCENARIOS, ScenarioConfig
from arm_imitation.learn.policies import PRESETS, preset
from arm_imitation.paper.closed_loop.summary import summarize_metrics
from arm_imitation.settings import parse_value, settings_to_dict

RESERVED = ("demo_dir", "method", "alpha", "holdout", "seed", "out", "threads", "progress", "stop_after")
"""TrainSettings fields a method spec cannot set (the study sets them per job)."""
MARKER = ".recorded.json"


@dataclass(frozen=True)
class MethodSpec:
    """A parsed spec: ``label`` (the spec text), ``name`` (a policy preset), ``options`` ((field, value), ...)."""

    label: str
    name: str
    options: tuple[tuple[str, object], ...] = ()

    def __post_init__(self) -> None:
        from arm_imitation.paths import check_slug

        check_slug(self.slug, f"folder name of method spec {self.label!r}")  # before any work

    @property
    def slug(self) -> str:
        """File-system-safe form of the label, e.g. 'm2_linear-c1=10' (checked when the spec is made); a
        longer one than a folder name may be keeps its start and ends in a hash of the whole label."""
        import hashlib

        from arm_imitation.paths import MAX_SLUG

        slug = self.label.replace(":", "-").replace(",", "-")
        if len(slug) <= MAX_SLUG:
            return slug
        return f"{slug[: MAX_SLUG - 13]}-{hashlib.sha256(self.label.encode()).hexdigest()[:12]}"


def parse_method(spec: str) -> MethodSpec:
    """``name[:key=val,...]`` → MethodSpec; name a policy preset, keys TrainSettings fields (ConfigError lists them)."""
    from arm_imitation.learn.config import TrainSettings

    name, _, rest = spec.partition(":")
    if name not in PRESETS:
        raise ConfigError(f"unknown method {name!r} in spec {spec!r}; valid: {list(PRESETS)}")
    valid = sorted(f.name for f in dataclasses.fields(TrainSettings) if f.name not in RESERVED)
    options: list[tuple[str, object]] = []
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, val = item.partition("=")
        dest = key.strip().replace("-", "_")
        if not eq or dest not in valid:
            raise ConfigError(f"bad option {item!r} in spec {spec!r}; use key=val with key one of {valid}")
        options.append((dest, parse_value(TrainSettings, dest, val.strip())))
    return MethodSpec(spec, name, tuple(options))


@dataclass(frozen=True)
class StudyConfig:
    """What to run. max_iters, round_iters (the first fit's and each aggregation round's Adam
    iterations) None: train-policy's defaults; threads: torch and MuJoCo threads."""

    shapes: tuple[str, ...]
    variants: tuple[str, ...]
    methods: tuple[MethodSpec, ...]
    seeds: tuple[int, ...] = (0,)
    folds: tuple[int, ...] = (6,)
    scenarios: tuple[str, ...] = SCENARIOS
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    max_iters: int | None = None
    threads: int = 1
    round_iters: int | None = None

    def __post_init__(self) -> None:
        bad = [s for s in self.scenarios if s not in SCENARIOS]
        if bad or not self.scenarios:
            raise ConfigError(f"unknown scenarios {bad}; valid: {list(SCENARIOS)}")
        if [v for v in self.variants if v not in ("vertical", "table")]:
            raise ConfigError(f"variants must be among ['vertical', 'table'], got {list(self.variants)}")
        if [k for k in self.folds if not 0 <= k <= 6]:
            raise ConfigError(f"folds are held-out demo indices 0..6, got {list(self.folds)}")
        if not (self.shapes and self.methods and self.seeds and self.folds):
            raise ConfigError("need at least one shape, variant, method, seed and fold")


@dataclass(frozen=True)
class Job:
    shape: str
    variant: str
    method: MethodSpec
    seed: int
    fold: int

    def run_dir(self, work: Path) -> Path:
        return work / "runs" / self.variant / self.shape / self.method.slug / f"s{self.seed}_f{self.fold}"


def jobs(cfg: StudyConfig) -> list[Job]:
    """Every (shape, variant, method, seed, fold), variant-major so demos are recorded in order."""
    return [
        Job(s, v, m, seed, k)
        for v in cfg.variants
        for s in cfg.shapes
        for m in cfg.methods
        for seed in cfg.seeds
        for k in cfg.folds
    ]


def ensure_demos(root: Path, variant: str, shape: str) -> Path:
    """``root/<variant>/<shape>`` with the 7 demos + excitation episodes (record-demos defaults),
    recorded unless an earlier complete recording left its marker file there."""
    from arm_imitation.data.recording import record
    from arm_imitation.data.settings import RecordConfig
    from arm_imitation.sim.arm import ArmConfig

    folder = root / variant / shape
    if not (folder / MARKER).exists():
        t0 = time.perf_counter()
        done = record(
            RecordConfig(arm=ArmConfig(variant=variant)),
            [shape],
            list(range(7)),
            root / variant,
            workers=1,
            progress=False,
        )
        atomic_write_json(
            folder / MARKER,
            {"shape": shape, "variant": variant, "n_files": len(done.rows), "wall_s": time.perf_counter() - t0},
        )
    return folder


def train_settings(job: Job, folder: Path, cfg: StudyConfig):
    """The TrainSettings of ``job`` (spec options last, so they override the study's iteration budget)."""
    from arm_imitation.learn.config import TrainSettings

    fields = {
        **preset(job.method.name),
        "holdout": (job.fold,),
        "seed": job.seed,
        "threads": cfg.threads,
        "out": job.run_dir(folder.parents[2]),
        "progress": False,
    }
    budget = {"max_iters": cfg.max_iters, "round_iters": cfg.round_iters}
    fields.update({k: v for k, v in budget.items() if v is not None})
    return TrainSettings(demo_dir=folder, **{**fields, **dict(job.method.options)})


def _train(job: Job, folder: Path, cfg: StudyConfig) -> dict:
    from arm_imitation.learn.training import finished_training, train

    settings = train_settings(job, folder, cfg)
    m = finished_training(settings)
    reused = m is not None
    if not reused:
        code, m = train(settings, overwrite=True)
        if code != 0:
            raise ConfigError(f"training exited {code} for {job}")
    return {
        "training_reused": reused,
        "status": m["status"],
        "iterations": m["iterations"],
        "train_s": m["wall_time_s"],
        "cpu_time_s": m.get("cpu_total_s", m["cpu_time_s"]),
        "heldout_torque_rmse_nm": m["imitation"]["heldout"]["all"]["rmse_nm"],
        "selected": m.get("selected"),
        "rounds": m.get("rounds"),
    }


def eval_config(cfg: StudyConfig):
    """The strict EvalConfig of every job's evaluation (defaults besides the study's scenarios)."""
    from arm_imitation.eval.config import EvalConfig

    return EvalConfig(scenarios=cfg.scenarios, scenario=cfg.scenario, threads=cfg.threads, strict=True)


def _evaluate(run: Path, folder: Path, cfg: StudyConfig) -> dict:
    """Strict evaluation of one run: a failed plant check is not passed over but recorded as the
    job's ``strict_failure`` (and reported on stderr); the metrics are written either way."""
    from arm_imitation.eval.evaluate import evaluate_runs

    try:
        metrics = evaluate_runs([run], folder, eval_config(cfg))
    except PlantCheckError as exc:
        print(f"closed_loop_study: {run}: {exc}", file=sys.stderr)
        metrics = dict(exc.metrics, strict_failure=str(exc))
    atomic_write_json(run / "eval" / "metrics.json", metrics)
    return metrics


def job_config(job: Job, cfg: StudyConfig) -> dict:
    """Everything a job's result depends on besides its data (JSON-ready; paths relative to the work folder)."""
    settings = train_settings(job, Path("D/v/s"), cfg)
    evaluation = eval_config(cfg)
    return {
        "train": settings_to_dict(dataclasses.replace(settings, demo_dir=Path("D"))),
        "scenarios": list(cfg.scenarios),
        "scenario": json.loads(json.dumps(cfg.scenario.__dict__)),
        "handover": {"on": evaluation.handover, **dataclasses.asdict(evaluation.supervisor)},
    }


def record_shape(root: Path, variant: str, shape: str) -> str:
    """Record ``root/<variant>/<shape>`` (unless done) and return the fingerprint of its files."""
    from arm_imitation.learn.dataset import file_hashes

    return file_hashes(ensure_demos(root, variant, shape))[1]


def run_job(job: Job, work: Path, cfg: StudyConfig) -> dict:
    """Train and evaluate one job on its recorded demos; returns its results.json record."""
    run = job.run_dir(work)
    folder = work / "demos" / job.variant / job.shape
    t0 = time.perf_counter()
    train_info = _train(job, folder, cfg)
    summary = summarize_metrics(_evaluate(run, folder, cfg))
    return {
        "shape": job.shape,
        "variant": job.variant,
        "method": job.method.label,
        "seed": job.seed,
        "fold": job.fold,
        **train_info,
        **summary,
        "job_s": time.perf_counter() - t0,
        "run_dir": str(run),
    }


def untimed(value):
    """``value`` (a job record) without its wall-clock fields (keys ending in ``_s``, at any depth)
    and its run folder: what two runs of the same job must agree on."""
    if isinstance(value, dict):
        return {k: untimed(v) for k, v in value.items() if not k.endswith("_s") and k != "run_dir"}
    if isinstance(value, list):
        return [untimed(v) for v in value]
    return value


def study_from_dict(values: dict) -> StudyConfig:
    """StudyConfig of a grid file's contents: shapes, variants, methods (spec strings), seeds, folds
    (or "all"), scenarios, n_perturbed, n_pushes, max_iters, round_iters, threads (ConfigError on
    anything else)."""
    known = {
        "shapes",
        "variants",
        "methods",
        "seeds",
        "folds",
        "scenarios",
        "n_perturbed",
        "n_pushes",
        "max_iters",
        "round_iters",
        "threads",
    }
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(f"unknown grid keys {unknown}; valid: {sorted(known)}")
    missing = [k for k in ("shapes", "methods") if k not in values]
    if missing:
        raise ConfigError(f"grid lacks {missing}")
    v = dict(values)
    folds = tuple(range(7)) if v.get("folds") == "all" else tuple(int(k) for k in v.get("folds", (6,)))
    scenario = ScenarioConfig(**{k: int(v.pop(k)) for k in ("n_perturbed", "n_pushes") if k in v})
    return StudyConfig(
        shapes=tuple(v["shapes"]),
        variants=tuple(v.get("variants", ("vertical", "table"))),
        methods=tuple(parse_method(m) for m in v["methods"]),
        seeds=tuple(int(x) for x in v.get("seeds", (0,))),
        folds=folds,
        scenarios=tuple(v.get("scenarios", SCENARIOS)),
        scenario=scenario,
        max_iters=v.get("max_iters"),
        threads=int(v.get("threads", 1)),
        round_iters=v.get("round_iters"),
    )
