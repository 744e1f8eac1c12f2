"""Fuzzing the inputs: MCAP files, demo metadata, config.json / certificate.json and the command lines.

Each property: any input gives a typed error (ArmImitationError, or an exit code from a command) or
success, never another exception (a traceback), and nothing is written outside the output root.
Examples are few and deadlines off, so the whole module runs in seconds.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
from pathlib import Path

import pytest
from hostile_fixtures import clean_demos, rewrite
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rollout_fixtures import demo_dir, m2_run
from train_fixtures import SHAPE, tiny_demos

from arm_imitation.cli.record_demos import main as record_main
from arm_imitation.cli.rollout_policy import main as rollout_main
from arm_imitation.cli.train_policy import main as train_main
from arm_imitation.data.writer import read_demo
from arm_imitation.errors import ArmImitationError
from arm_imitation.learn.checkpoint import seal
from arm_imitation.learn.dataset import DatasetConfig, load_dataset
from arm_imitation.learn.deploy import load_policy

FUZZ = dict(deadline=None, database=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
json_leaf = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["../../x", "/etc", "Angle", "x" * 300, "\0"]),
)
json_value = st.recursive(
    json_leaf,
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=6), kids, max_size=4),
    max_leaves=12,
)


# ---------------------------------------------------------------- MCAP files
@pytest.fixture(scope="module")
def demo_bytes() -> bytes:
    return (tiny_demos() / SHAPE / "demo_0_goal0.mcap").read_bytes()


@settings(max_examples=120, **FUZZ)
@given(data=st.data())
def test_mcap_reader_gives_a_record_or_a_typed_error(tmp_path, demo_bytes, data):
    blob = bytearray(demo_bytes)
    for _ in range(data.draw(st.integers(1, 4), label="edits")):
        kind = data.draw(st.sampled_from(["flip", "cut", "insert", "repeat"]))
        at = data.draw(st.integers(0, len(blob) - 1))
        if kind == "flip":
            blob[at] ^= data.draw(st.integers(1, 255))
        elif kind == "cut":
            del blob[at:]
            if not blob:
                break
        elif kind == "insert":
            blob[at:at] = data.draw(st.binary(min_size=1, max_size=64))
        else:
            blob[at:at] = blob[at : at + data.draw(st.integers(1, 512))]
    path = tmp_path / "demo_0.mcap"
    path.write_bytes(bytes(blob))
    try:
        read_demo(path)
    except ArmImitationError:
        pass


# ---------------------------------------------------------------- demo metadata -> dataset
META_KEYS = ["shape", "demo_index", "episode", "control_period", "q_goal", "goal_xy", "torque_limits", "joint_names"]


@settings(max_examples=20, **FUZZ)
@given(key=st.sampled_from(META_KEYS), value=json_value, which=st.sampled_from(["demo_0.mcap", "demo_2.mcap"]))
def test_dataset_from_fuzzed_metadata_is_typed(tmp_path_factory, key, value, which):
    root = tmp_path_factory.mktemp("meta")
    demos = clean_demos(root)
    try:
        rewrite(demos / which, meta={key: value})
        load_dataset(demos, DatasetConfig())
    except ArmImitationError:
        pass
    assert sorted(p.name for p in root.rglob("*")) == sorted(["Angle", "demo_0.mcap", "demo_1.mcap", "demo_2.mcap"])


# ---------------------------------------------------------------- config.json / certificate.json
def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(obj, list) and len(obj) <= 6:
        for i, v in enumerate(obj):
            yield from _paths(v, (*prefix, i))


def _mutate(obj, path, op, value):
    if not path:
        return value if op != "delete" else {}
    node = obj
    for key in path[:-1]:
        node = node[key]
    if op == "delete" and isinstance(node, dict):
        del node[path[-1]]
    elif op == "deep":
        node[path[-1]] = DEEP
    else:
        node[path[-1]] = value
    return obj


DEEP = "<nested 5000 deep>"


@pytest.fixture(scope="module")
def run_files() -> dict:
    return {n: json.loads((m2_run() / n).read_text()) for n in ("config.json", "certificate.json")}


@settings(max_examples=80, **FUZZ)
@given(data=st.data())
def test_loading_fuzzed_config_or_certificate_is_typed(tmp_path_factory, run_files, data):
    run = tmp_path_factory.mktemp("run")
    for name in ("policy.safetensors", "config.json", "certificate.json"):
        shutil.copy(m2_run() / name, run / name)
    name = data.draw(st.sampled_from(["config.json", "certificate.json"]))
    obj = json.loads(json.dumps(run_files[name]))
    for _ in range(data.draw(st.integers(1, 3))):
        paths = list(_paths(obj))
        path = data.draw(st.sampled_from(paths))
        obj = _mutate(obj, path, data.draw(st.sampled_from(["replace", "delete", "deep"])), data.draw(json_value))
    if name == "config.json" and isinstance(obj, dict) and data.draw(st.booleans()):
        with contextlib.suppress(ArmImitationError):
            obj = seal(obj)  # a matching digest: now the fields themselves are judged
    (run / name).write_text(json.dumps(obj).replace(json.dumps(DEEP), "[" * 5000 + "]" * 5000))
    try:
        load_policy(run)
    except ArmImitationError:
        pass


# ---------------------------------------------------------------- command lines
OUTS = ["out", "out/deeper", "../escape", "ABS", "afile", "afile/x", "x" * 300, "", ".", "runs/../r"]
SETTINGS_FILES = {"deep.json": "[" * 100_000 + "]" * 100_000, "list.json": "[1]", "bad.toml": "lr = 'x'\n"}
CONFIGS = [*SETTINGS_FILES, "none.json", "afile"]


def _snapshot(root: Path) -> set[Path]:
    return {p for p in root.rglob("*")}


def _allowed(root: Path, cwd: Path, outs: list[str], new: set[Path]) -> list[Path]:
    """New paths that lie under none of the chosen output roots (the --out values, or the defaults),
    and are not a folder made on the way to one."""
    roots = [(cwd / o).resolve() for o in outs] + [(cwd / "runs").resolve(), (cwd / "demos").resolve()]
    bad = []
    for p in new:
        r = p.resolve()
        under = any(r == q or q in r.parents for q in roots)
        if not under and not (p.is_dir() and any(r in q.parents for q in roots)):
            bad.append(p)
    return bad


def _run_cli(tmp_path: Path, main, argv: list[str]) -> None:
    root = tmp_path / "sandbox"
    cwd = root / "cwd"
    cwd.mkdir(parents=True, exist_ok=True)
    (cwd / "afile").write_text("mine")
    for name, text in SETTINGS_FILES.items():
        (cwd / name).write_text(text)
    argv = [a.replace("ABS", str(root / "abs")) for a in argv]
    outs = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a in ("--out", "--rrd", "--summary-json")]
    before = _snapshot(root)
    old = Path.cwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            code = main(argv)
    finally:
        os.chdir(old)
    assert code in (0, 1, 2, 130), code
    assert (cwd / "afile").read_text() == "mine"
    new = _snapshot(root) - before
    assert not _allowed(root, cwd, outs, new), sorted(map(str, new))
    shutil.rmtree(root)


def _options(pairs: dict) -> st.SearchStrategy:
    flag = st.sampled_from(sorted(pairs))
    return st.lists(flag.flatmap(lambda f: st.tuples(st.just(f), st.sampled_from(pairs[f]))), max_size=4)


def _flat(options) -> list[str]:
    return [x for f, v in options for x in ((f,) if v is None else (f, v))]


TRAIN = {
    "--method": ["m2", "bc", "dagger"],
    "--alpha": ["linear", "cubic"],
    "--lr": ["1e6", "nan", "-1", "0.003", "x"],
    "--c4": ["1e300", "-1", "inf"],
    "--n-z": ["2", "6", "a"],
    "--holdout": ["0", "9", "-1"],
    "--seed": ["1", "-5"],
    "--threads": ["0", "1"],
    "--shape": [SHAPE, "../x", "x" * 300, ""],
    "--out": OUTS,
    "--resume": [None],
    "--overwrite": [None],
    "--s-max": ["none", "0"],
    "--config": CONFIGS,
}


@settings(max_examples=20, **FUZZ)
@given(options=_options(TRAIN))
def test_train_policy_command_line(tmp_path, options):
    budget = ["--max-iters", "3", "--round-iters", "2", "--val-every", "2"]  # rounds and validation stay on
    base = ["--demos", str(tiny_demos()), "--shape", SHAPE, "--n-z", "6", *budget, "--no-progress"]
    _run_cli(tmp_path, train_main, base + _flat(options) + budget)


RECORD = {
    "--shape": ["Line", "Circle", "../x", "x" * 300],
    "--demo": ["0", "9", "-1"],
    "--augment": ["none", "noise", "shake"],
    "--control-period": ["0.05", "0.0501", "0"],
    "--scale": ["0.003", "0.01", "-1"],
    "--goal": ["nan"],
    "--out": OUTS,
    "--summary-json": ["s.json", "../s.json", "afile"],
    "--workers": ["0", "1"],
    "--seed": ["3"],
}


@settings(max_examples=20, **FUZZ)
@given(options=_options(RECORD))
def test_record_demos_command_line(tmp_path, options):
    argv = _flat(options)
    argv = [
        x
        for pair in zip(argv[::2], argv[1::2])
        for x in (pair if pair != ("--goal", "nan") else ("--goal", "0.3", "nan"))
    ]
    base = ["--shape", "Line", "--demo", "0", "--augment", "none", "--workers", "1", "--no-progress"]
    _run_cli(tmp_path, record_main, base + argv)


ROLLOUT = {
    "--out": OUTS,
    "--rrd": ["r.rrd", "../r.rrd", "r.txt"],
    "--scenario": ["nominal", "pushes", "spin"],
    "--n-pushes": ["1", "-1", "x"],
    "--push-steps": ["0", "2"],
    "--extra-time": ["0", "-1", "0.2"],
    "--threads": ["1", "-1"],
    "--strict": [None],
    "--overwrite": [None],
    "--demos": ["nowhere", "afile"],
    "--config": CONFIGS,
}


@settings(max_examples=15, **FUZZ)
@given(options=_options(ROLLOUT), run=st.sampled_from(["m2", "missing", "afile"]))
def test_rollout_policy_command_line(tmp_path, options, run):
    runs = {"m2": str(m2_run()), "missing": "nowhere", "afile": "afile"}
    base = [runs[run], "--demos", str(demo_dir()), "--no-rrd", "--no-figures", "--scenario", "nominal", "--out", "out"]
    argv = base + _flat(options)
    if "--rrd" in argv:
        argv.remove("--no-rrd")
    _run_cli(tmp_path, rollout_main, argv)
