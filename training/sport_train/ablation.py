"""The ablation table of the model card from `sport-viz eval --json` reports.

    python -m sport_train.ablation NAME=runs/ablate-NAME/eval.json ... [--against NAME]

One row per report (pose accuracy, physical realism, overall success, with 95% Wilson intervals
as `eval` computed them), and for each row an exact McNemar test against the `--against` row on
the instances both evaluated (the reports must come from the same instances: same split,
phrasing, seed and count; checked by index and instruction).
"""
import argparse
import json
import math
import sys
from pathlib import Path

METRICS = [("pose_accuracy", "pose_accurate"), ("physical_realism", "realistic"), ("overall", "success")]


def mcnemar_exact(b, c):
    """Two-sided exact McNemar p-value for b and c discordant pairs (binomial, p = 1/2)."""
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def load(spec):
    name, _, path = spec.partition("=")
    if not path:
        raise SystemExit(f"'{spec}': expected NAME=PATH to an `eval --json` report")
    try:
        report = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise SystemExit(f"{path}: cannot read an eval --json report ({e})")
    return name, report


SAME_SCENES = False


def paired(a, b, key):
    """Discordant counts (only a right, only b right) over the instances of both reports."""
    ra = {r["index"]: r for r in a["results"]}
    rb = {r["index"]: r for r in b["results"]}
    common = sorted(set(ra) & set(rb))
    if len(common) != len(ra) or len(common) != len(rb):
        raise SystemExit("the reports hold different instances: evaluate all rows with the same --seed and --instances")
    if SAME_SCENES:
        # Same scenes and relations; only object names may differ (a generator change).
        if any(ra[i]["relation"] != rb[i]["relation"] for i in common):
            raise SystemExit("the reports' relations differ: they are not the same instances")
    elif any(ra[i]["instruction"] != rb[i]["instruction"] for i in common):
        raise SystemExit("the reports' instructions differ: evaluate all rows with the same --split, --phrasing and --seed")
    only_a = sum(1 for i in common if ra[i][key] and not rb[i][key])
    only_b = sum(1 for i in common if rb[i][key] and not ra[i][key])
    return only_a, only_b


def fmt_rate(r):
    return f"{100 * r['rate']:.1f}% [{100 * r['ci95_low']:.1f}, {100 * r['ci95_high']:.1f}]"


def table(rows, against=None):
    base = dict(rows).get(against) if against else None
    lines = ["| arm | pose accuracy | physical realism | overall success | on top of (overall) |"
             + (f" McNemar vs {against} (pose / realism / overall) |" if base else ""),
             "|---|---|---|---|---|" + ("---|" if base else "")]
    for name, rep in rows:
        top = next((r for r in rep["per_relation"] if r["name"] == "on_top_of"), None)
        cells = [fmt_rate(rep["overall"][m]) for m, _ in METRICS]
        cells.append(f"{100 * top['overall']['rate']:.1f}%" if top else "-")
        if base is not None:
            if name == against:
                cells.append("-")
            else:
                tests = []
                for _, key in METRICS:
                    b, c = paired(rep, base, key)
                    tests.append(f"+{b}/-{c} p={mcnemar_exact(b, c):.2g}")
                cells.append("; ".join(tests))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def per_relation(report):
    """The per-relation rows of one report (Table 1 by relation, with intervals)."""
    lines = ["| relation | n | pose accuracy | physical realism | overall success |", "|---|---|---|---|---|"]
    for row in report["per_relation"]:
        lines.append(f"| {row['name']} | {row['overall']['n']} | "
                     + " | ".join(fmt_rate(row[m]) for m, _ in METRICS) + " |")
    counts = ", ".join(f"{k} {v}" for k, v in report["outcomes"])
    lines.append(f"\noutcomes: {counts}; {report['seconds']:.0f} s")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("reports", nargs="+", help="NAME=PATH of `sport-viz eval --json` output")
    p.add_argument("--against", help="row to test every other row against (exact McNemar)")
    p.add_argument("--per-relation", action="store_true", help="also print each report's per-relation table")
    p.add_argument("--same-scenes", action="store_true",
                   help="pair reports whose instructions name objects differently (same seed, a later generator)")
    args = p.parse_args(argv)
    global SAME_SCENES
    SAME_SCENES = args.same_scenes
    rows = [load(s) for s in args.reports]
    if args.against and args.against not in dict(rows):
        raise SystemExit(f"--against {args.against}: no such row (rows: {', '.join(n for n, _ in rows)})")
    print(table(rows, args.against))
    if args.per_relation:
        for name, rep in rows:
            print(f"\n{name}:\n\n{per_relation(rep)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
