"""Fig. 4(a,b): SKEL vs the LKIS and SOC baselines on the LASA leave-one-out fits, paired by fit.

    python tools/compare_m1_baselines.py --run skel=DIR --run lkis=DIR --run soc=DIR --out DIR
        [--reference skel] [--n-boot 10000] [--seed 0]

Each DIR is a tools/lasa_m1_benchmark.py output folder (its results.json). Fits are paired by
(shape, fold); every run must hold exactly the same pairs. Writes atomically into --out:
  boxplot_nse.png   (a) test and (b) training NSE per method, clipped at 1, count NSE > 1 in the labels
  comparison.json   per method and split (test / train): n, median, mean, max, count > 1; paired test
                    NSE differences (method − reference) with a 95 % bootstrap CI of the median and the
                    Wilcoxon signed-rank p-value; the paper's claims with ours and agree / disagree
  comparison.csv    one row per method × split
  comparison.md     the tables and the claims
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
from pathlib import Path

import numpy as np

from arm_imitation.atomic import atomic_write_bytes, atomic_write_json
from arm_imitation.errors import ArmImitationError, ConfigError, DataShapeError
from arm_imitation.eval.stats import paired_comparison

SPLITS = {"test": "nse", "train": "train_nse"}
PAPER_OUTLIERS = {"skel": 1, "lkis": 15, "soc": 0}  # NSE > 1 out of 182 fits (paper Fig. 4(a))
PAPER_FITS = 182
CSV_FIELDS = ("method", "split", "n", "median", "mean", "max", "n_above_1")


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--run",
        action="append",
        required=True,
        metavar="NAME=DIR",
        help="method name and its lasa_m1_benchmark.py output folder (repeat per method)",
    )
    p.add_argument("--reference", default="skel", help="method the others are paired against (default skel)")
    p.add_argument("--n-boot", type=int, default=10_000, help="bootstrap resamples (default 10000)")
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed")
    p.add_argument("--out", type=Path, required=True)
    return p.parse_args(argv)


def parse_runs(items: list[str], reference: str) -> dict[str, Path]:
    """{"name": dir} from NAME=DIR strings; ConfigError on bad syntax, repeats or a missing reference."""
    runs: dict[str, Path] = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise ConfigError(f"--run {item!r}: expected NAME=DIR, e.g. skel=results/m1_lasa/skel")
        if name in runs:
            raise ConfigError(f"--run {name!r} given twice")
        runs[name] = Path(path)
    if reference not in runs:
        raise ConfigError(f"--reference {reference!r} is not among the runs {sorted(runs)}")
    return runs


def load_records(path: Path) -> list[dict]:
    """The per-fit records of one benchmark folder; ConfigError if the folder or its results.json is
    missing, DataShapeError if a record lacks shape/fold/nse/train_nse or a (shape, fold) repeats."""
    if not path.is_dir():
        raise ConfigError(f"run folder {str(path)!r} does not exist")
    file = path / "results.json"
    if not file.is_file():
        raise ConfigError(f"{str(file)!r} is missing: run tools/lasa_m1_benchmark.py --out {path} first")
    records = json.loads(file.read_text())
    if not isinstance(records, list) or not records:
        raise DataShapeError(f"{file}: expected a non-empty list of per-fit records")
    keys = set()
    for r in records:
        missing = [k for k in ("shape", "fold", "nse", "train_nse") if k not in r]
        if missing:
            raise DataShapeError(f"{file}: a record lacks {missing}")
        if (r["shape"], r["fold"]) in keys:
            raise DataShapeError(f"{file}: fit ({r['shape']}, fold {r['fold']}) appears twice")
        keys.add((r["shape"], r["fold"]))
    return records


def pair_records(runs: dict[str, list[dict]]) -> tuple[list[tuple[str, int]], dict[str, list[dict]]]:
    """(sorted (shape, fold) keys, each run's records in that order); DataShapeError listing, per run,
    the fits it lacks when the runs do not hold the same fits."""
    by_key = {m: {(r["shape"], int(r["fold"])): r for r in recs} for m, recs in runs.items()}
    union = sorted(set().union(*(set(d) for d in by_key.values())))
    gaps = {m: [k for k in union if k not in d] for m, d in by_key.items()}
    if any(gaps.values()):
        lines = [
            f"  {m} lacks {len(g)}: " + ", ".join(f"{s}/fold {k}" for s, k in g[:20]) + (" …" if len(g) > 20 else "")
            for m, g in gaps.items()
            if g
        ]
        raise DataShapeError("runs do not hold the same (shape, fold) fits:\n" + "\n".join(lines))
    return union, {m: [d[k] for k in union] for m, d in by_key.items()}


def describe(values: np.ndarray) -> dict:
    """n, median, mean, max and count > 1 of one method's NSE values (n,)."""
    return {
        "n": int(values.size),
        "median": float(np.median(values)),
        "mean": float(values.mean()),
        "max": float(values.max()),
        "n_above_1": int((values > 1).sum()),
    }


def claims(stats: dict, paired: dict, reference: str, n: int) -> list[dict]:
    """The paper's Fig. 4 claims next to ours: outlier counts per method and 'reference has the
    lowest median test NSE'; agree is None where the method was not run."""
    out = []
    for m, k in PAPER_OUTLIERS.items():
        ours = stats[m]["test"]["n_above_1"] if m in stats else None
        note = None if ours is None or ours == k else ("ours fewer" if ours < k else "ours more")
        out.append(
            {
                "claim": f"{m.upper()} has {k} of {PAPER_FITS} test NSE > 1",
                "paper": k,
                "ours": ours,
                "ours_of": n,
                "agree": None if ours is None else ours == k,
                "note": note,
            }
        )
    meds = {m: s["test"]["median"] for m, s in stats.items()}
    lowest = min(meds, key=meds.get)
    sig = all(p["ci_excludes_zero"] and p["median"] > 0 for p in paired.values()) if paired else False
    out.append(
        {
            "claim": f"{reference.upper()} has the lowest median test NSE",
            "paper": reference,
            "ours": lowest,
            "agree": lowest == reference,
            "note": "every paired median difference > 0 with its 95% CI excluding 0"
            if sig
            else "not every paired median difference is significantly > 0",
        }
    )
    if {"lkis", "skel", "soc"} <= set(stats):
        top = max(s["test"]["n_above_1"] for s in stats.values())
        worst = [m for m in stats if stats[m]["test"]["n_above_1"] == top]
        out.append(
            {
                "claim": "LKIS alone has the most test NSE > 1 (derived from 15 vs 1 vs 0)",
                "paper": "lkis",
                "ours": ", ".join(worst) + (f" (tie at {top})" if len(worst) > 1 else f" ({top})"),
                "agree": worst == ["lkis"],
            }
        )
    return out


def compare(records: dict[str, list[dict]], reference: str, n_boot: int, seed: int) -> dict:
    """comparison.json content from paired records (same fit order in every run)."""
    vals = {m: {s: np.array([float(r[k]) for r in rs]) for s, k in SPLITS.items()} for m, rs in records.items()}
    stats = {m: {s: describe(v) for s, v in d.items()} for m, d in vals.items()}
    paired = {
        m: {
            "metric": "test nse",
            "difference": f"{m} - {reference}",
            **paired_comparison(vals[m]["test"], vals[reference]["test"], n_boot=n_boot, seed=seed),
        }
        for m in vals
        if m != reference
    }
    n = len(next(iter(records.values())))
    return {
        "reference": reference,
        "n_pairs": n,
        "methods": stats,
        "paired": paired,
        "claims": claims(stats, paired, reference, n),
    }


def _verdict(agree) -> str:
    return "not run" if agree is None else ("AGREE" if agree else "DISAGREE")


def markdown(doc: dict) -> str:
    """comparison.md: per-method table, paired differences, claims with agree / disagree."""
    names = " vs ".join(m.upper() for m in doc["methods"])
    lines = [
        f"# Fig. 4(a,b): {names} ({doc['n_pairs']} paired fits)",
        "",
        "| method | split | n | median | mean | max | NSE > 1 |",
        "|---|---|---|---|---|---|---|",
    ]
    for m, per in doc["methods"].items():
        for s, v in per.items():
            lines.append(
                f"| {m} | {s} | {v['n']} | {v['median']:.4f} | {v['mean']:.4f} | {v['max']:.3g} | {v['n_above_1']} |"
            )
    lines += [
        "",
        f"Paired test NSE differences (method − {doc['reference']}, per fit; 95% percentile bootstrap CI "
        "of the median, Wilcoxon signed-rank two-sided p):",
        "",
        "| difference | n | median | 95% CI | CI excludes 0 | fits where method is lower | Wilcoxon p |",
        "|---|---|---|---|---|---|---|",
    ]
    for p in doc["paired"].values():
        lines.append(
            f"| {p['difference']} | {p['n']} | {p['median']:+.4f} | [{p['lo']:+.4f}, {p['hi']:+.4f}] "
            f"| {'yes' if p['ci_excludes_zero'] else 'no'} | {p['fraction_values_lower']:.0%} "
            f"| {p['wilcoxon_p']:.3g} |"
        )
    lines += ["", "Paper's claims vs ours:", "", "| claim | paper | ours | verdict |", "|---|---|---|---|"]
    for c in doc["claims"]:
        ours = c["ours"] if "ours_of" not in c or c["ours"] is None else f"{c['ours']} of {c['ours_of']}"
        note = f" ({c['note']})" if c.get("note") else ""
        lines.append(f"| {c['claim']} | {c['paper']} | {ours}{note} | {_verdict(c['agree'])} |")
    if doc["n_pairs"] != PAPER_FITS:
        lines += [
            "",
            f"Note: {doc['n_pairs']} fits here, not the paper's {PAPER_FITS}: outlier counts are not "
            "directly comparable.",
        ]
    return "\n".join(lines) + "\n"


def csv_bytes(doc: dict) -> bytes:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS)
    w.writeheader()
    for m, per in doc["methods"].items():
        for s, v in per.items():
            w.writerow({"method": m, "split": s, **v})
    return buf.getvalue().encode()


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        dirs = parse_runs(args.run, args.reference)
        keys, records = pair_records({m: load_records(d) for m, d in dirs.items()})
        doc = {
            "runs": {m: str(d) for m, d in dirs.items()},
            **compare(records, args.reference, args.n_boot, args.seed),
            "n_boot": args.n_boot,
            "seed": args.seed,
        }
    except (ArmImitationError, json.JSONDecodeError) as exc:
        print(f"compare_m1_baselines: error: {exc}", file=sys.stderr)
        return 2
    from arm_imitation.paper.plots import nse_boxplots

    atomic_write_bytes(
        args.out / "boxplot_nse.png",
        nse_boxplots(records, clip=1.0, title=f"Fig. 4(a,b): {len(keys)} paired LASA fits"),
    )
    atomic_write_json(args.out / "comparison.json", doc)
    atomic_write_bytes(args.out / "comparison.csv", csv_bytes(doc))
    text = markdown(doc)
    atomic_write_bytes(args.out / "comparison.md", text.encode())
    print(text)
    print(f"wrote {args.out}/comparison.json, comparison.csv, comparison.md, boxplot_nse.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
