#!/usr/bin/env python3
"""Regenerate the tables of BENCHMARKS.md.

    python3 scripts/bench.py [--quick] [--rounds N] [BENCH ...]     run benchmarks, write out/bench/BENCH.json
    python3 scripts/bench.py table [BENCH ...]                     print the markdown tables from out/bench/*.json

BENCH is one of: site-goals, criterion-train, criterion-evaluate, growth, simulator, paper-plan (default:
all). Every run records the machine (CPU model, cores) and the date in its JSON, and the tables carry them
in their captions. --quick runs each benchmark on a tiny workload (a smoke test: well under a minute in all
after the release build and `cargo bench --no-run -p planner`); its numbers are not the document's.

Needs a release build (cargo build --release -p imas2-cli -p sim-host). IMAS2=path runs another imas2.
Standard library only.
"""
import argparse
import datetime
import json
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "out", "bench")
IMAS2 = os.environ.get("IMAS2", os.path.join(ROOT, "target", "release", "imas2"))
SIM_HOST = os.path.join(os.path.dirname(IMAS2), "sim-host")
FIXTURE = os.path.join(ROOT, "sim-host", "tests", "fixtures", "plan-det-small")
BENCHES = ["site-goals", "criterion-train", "criterion-evaluate", "growth", "simulator", "paper-plan"]


def machine():
    model = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{os.cpu_count()}-core {model}"


def run(cmd, **kw):
    return subprocess.run(cmd, check=True, text=True, capture_output=True, **kw)


def imas2(*args, **kw):
    return run([IMAS2, *map(str, args)], **kw)


def building(work, size, sensors, horizon):
    path = os.path.join(work, f"b{size}.toml")
    if not os.path.exists(path):
        with open(path, "w") as f:
            f.write(imas2("scenario", "generate", "building", "--size", f"{size}x{size}", "--sensors", sensors,
                          "--types", 3, "--horizon", horizon, "--seed", 1).stdout)
    return path


def ms_per_iteration(scenario, work, iterations, extra=()):
    out = os.path.join(work, "plan")
    shutil.rmtree(out, ignore_errors=True)
    imas2("plan", "--scenario", scenario, "--candidates", 5, "--k", 1, "--iterations", iterations, "--samples", 100,
          "--imitate-myopic", 0, "--eval-samples", 100, "--threads", 1, "--estimator", "stepwise", "--seed", 1,
          "--quiet", "--out", out, *extra)
    with open(os.path.join(out, "plan.json")) as f:
        return json.load(f)["ms_per_iteration"]


def wall(cmd):
    start = time.monotonic()
    run(cmd)
    return time.monotonic() - start


# Each benchmark returns a list of rows (dicts); the table printer knows their columns.

def site_goals(quick, rounds, work):
    """The site-scale goals: a stepwise training iteration at 40x40 (T 40) and 100x100 (T 80), and 10,000
    episodes x 10 sensors evaluated at 100x100, all on one thread."""
    rounds = 1 if quick else rounds
    b40 = building(work, 40, 30, 40)
    rows = []
    worlds = [("40×40, T 40", b40, 8.0)]
    if not quick:
        worlds.append(("100×100, T 80", building(work, 100, 60, 80), 40.0))
    for name, scenario, goal in worlds:
        runs = [ms_per_iteration(scenario, work, 3 if quick else 30) for _ in range(rounds)]
        rows.append({"work": f"training iteration, {name} (ms)", "runs": runs, "median": statistics.median(runs), "goal": goal})
    scenario = b40 if quick else building(work, 100, 60, 80)
    samples = 500 if quick else 10000
    runs = [wall([IMAS2, "evaluate", "--scenario", scenario, "--sensors", "0-9", "--policy", "uniform", "--samples",
                  str(samples), "--seed", "1", "--threads", "1"]) for _ in range(rounds)]
    rows.append({"work": f"evaluate {samples} × 10 sensors, {'40×40' if quick else '100×100'} (s, wall)",
                 "runs": runs, "median": statistics.median(runs), "goal": None if quick else 5.0})
    return rows


def criterion_medians(names):
    rows = []
    for name in names:
        path = os.path.join(ROOT, "target", "criterion", name.replace("/", os.sep), "new", "estimates.json")
        if not os.path.exists(path):
            continue
        with open(path) as f:
            rows.append({"bench": name, "median_ms": json.load(f)["median"]["point_estimate"] / 1e6})
    return rows


def criterion(bench, quick_filter, quick):
    cmd = ["cargo", "bench", "-q", "-p", "planner", "--bench", bench, "--"]
    if quick:
        cmd += ["--warm-up-time", "0.2", "--measurement-time", "0.5", "--sample-size", "10", quick_filter]
    out = subprocess.run(cmd, cwd=ROOT, check=True, text=True, capture_output=True).stdout
    names = sorted(set(re.findall(r"^(\S+/\S+)\s+time:", out, re.M)) | set(re.findall(r"^(\S+/\S+)\n\s+time:", out, re.M)))
    return criterion_medians(names)


def criterion_train(quick, rounds, work):
    return criterion("train", "pg_iteration/paper_M100_T15_H64_4_frozen$", quick)


def criterion_evaluate(quick, rounds, work):
    return criterion("evaluate", "evaluate/10k_episodes_5_sensors_T15_Type_1_thread", quick)


def growth(quick, rounds, work):
    """One stepwise iteration's cost and the plan's peak memory against grid side and horizon."""
    sides, horizons = ([10], [15]) if quick else ([10, 20, 40, 100, 200], [15, 40, 80, 150])
    rows = []
    for s in sides:
        for t in horizons:
            scenario = os.path.join(work, f"g{s}-{t}.toml")
            with open(scenario, "w") as f:
                f.write(imas2("scenario", "generate", "building", "--size", f"{s}x{s}", "--sensors", 8, "--types", 3,
                              "--horizon", t, "--seed", 1).stdout)
            out = os.path.join(work, "growth")
            shutil.rmtree(out, ignore_errors=True)
            rss = os.path.join(work, "rss")
            run(["/usr/bin/time", "-f", "%M", "-o", rss, IMAS2, "plan", "--scenario", scenario, "--candidates", "0",
                 "--k", "1", "--iterations", "2" if quick else "5", "--samples", "100", "--imitate-myopic", "0",
                 "--eval-samples", "100", "--threads", "1", "--estimator", "stepwise", "--quiet", "--out", out])
            with open(os.path.join(out, "plan.json")) as f:
                ms = json.load(f)["ms_per_iteration"]
            with open(rss) as f:
                mb = int(f.read().split()[-1]) // 1024
            rows.append({"side": s, "horizon": t, "ms": ms, "mb": mb})
    return rows


def simulator(quick, rounds, work):
    """sim-host on the committed three-node fixture (paper-det-small), host and nodes on one CPU."""
    episodes = 20 if quick else 2000
    rows = []
    for mode, extra in [("three host nodes", []), ("in-process", ["--in-process"])]:
        for _ in range(1 if quick else rounds):
            out = run([SIM_HOST, "--plan", FIXTURE, "--episodes", str(episodes), "--seed", "1", "--json", *extra]).stdout
            summary = json.loads(out)
            lat = summary["latency"]
            rows.append({"mode": mode, "episodes": episodes, "p50_us": lat["p50_us"], "p90_us": lat["p90_us"], "p99_us": lat["p99_us"],
                         "episodes_per_second": summary["episodes_per_second"]})
    return rows


def paper_plan(quick, rounds, work):
    """Wall time of the default 5-of-9 plan on paper-stoch-large (two threads)."""
    out = os.path.join(work, "paper")
    shutil.rmtree(out, ignore_errors=True)
    args = ["--k", "1", "--candidates", "4", "--iterations", "1", "--imitate-myopic", "20"] if quick else ["--k", "5"]
    seconds = wall([IMAS2, "plan", "--scenario", "paper-stoch-large", "--seed", "1", "--threads", "2", "--quiet",
                    "--out", out, *args])
    with open(os.path.join(out, "plan.json")) as f:
        plan = json.load(f)
    return [{"plan": "paper-stoch-large, " + ("1 of 1 (quick)" if quick else "5 of 9, the default training"),
             "wall_s": seconds, "selected": plan.get("selected", plan.get("selection"))}]


RUNNERS = {"site-goals": site_goals, "criterion-train": criterion_train, "criterion-evaluate": criterion_evaluate,
           "growth": growth, "simulator": simulator, "paper-plan": paper_plan}


def fmt(x):
    if isinstance(x, float):
        return f"{x:.2f}" if x < 100 else f"{x:.0f}"
    if isinstance(x, list):
        return ", ".join(fmt(v) for v in x)
    return "" if x is None else str(x)


def table(name, doc):
    cap = f"{doc['machine']}, {doc['date']}{', quick mode' if doc['quick'] else ''}; `python3 scripts/bench.py {name}`"
    rows = doc["rows"]
    if not rows:
        return f"_{name}: no rows_\n"
    cols = list(rows[0].keys())
    lines = [f"{name} — {cap}", "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(r.get(c)) for c in cols) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("benches", nargs="*", help="'table', then benchmark names; default all")
    ap.add_argument("--quick", action="store_true", help="tiny workloads: a smoke test")
    ap.add_argument("--rounds", type=int, default=5, help="repetitions of each timed command (default 5)")
    ap.add_argument("--out", default=OUT, help="where the JSON goes (default out/bench)")
    a = ap.parse_args()
    out = a.out
    names = a.benches
    print_only = bool(names) and names[0] == "table"
    if print_only:
        names = names[1:]
    names = names or BENCHES
    for n in names:
        if n not in RUNNERS:
            sys.exit(f"bench.py: unknown benchmark {n!r}; one of {', '.join(BENCHES)}")
    os.makedirs(out, exist_ok=True)
    if not print_only:
        if not os.access(IMAS2, os.X_OK):
            sys.exit("bench.py: build first: cargo build --release -p imas2-cli -p sim-host")
        with tempfile.TemporaryDirectory() as work:
            for n in names:
                start = time.monotonic()
                rows = RUNNERS[n](a.quick, a.rounds, work)
                doc = {"benchmark": n, "machine": machine(), "date": datetime.date.today().isoformat(),
                       "quick": a.quick, "seconds": round(time.monotonic() - start, 1), "rows": rows}
                with open(os.path.join(out, f"{n}.json"), "w") as f:
                    json.dump(doc, f, indent=1)
                print(f"bench.py: {n} in {doc['seconds']} s -> {os.path.join(out, n)}.json", file=sys.stderr)
    for n in names:
        path = os.path.join(out, f"{n}.json")
        if os.path.exists(path):
            with open(path) as f:
                print(table(n, json.load(f)))


if __name__ == "__main__":
    main()
