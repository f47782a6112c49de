#!/usr/bin/python3
"""Runs every controller on a scenario with npe_eval and prints a Markdown table.

usage: scripts/compare_controllers.py [--scenario NAME|FILE | --all]
                                      [--controllers npe,lmpc,pd,nmpc] [--eval PATH]
                                      [--out DIR] [--seed N] [--latency-ticks N] [--jobs J]

For every scenario it also flies NPE a second time from the table saved by the first run
("npe (saved table)"; the paper's Fig. 5: the intermediate controller should then not be
needed).
The JSON of every run is kept in --out (default build/compare).

--all flies every scenario of config/scenarios/ (sorted by file name) with the selected
controllers, keeps each scenario's JSON files in --out/<scenario>/, and prints one table
with a row per (scenario, controller) and a compact table comparing NPE with the linear
MPC and the ideal NMPC per scenario, and a table of NPE's second flight against its first
(NLP solves and their ratio, intermediate fraction, evictions).
"""
import argparse
import concurrent.futures
import glob
import json
import math
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENARIO_DIR = os.path.join(ROOT, "config/scenarios")
SAVED = "npe (saved table)"


class EvalError(Exception):
    pass


def run_eval(evaluator, scenario, controller, out_dir, seed, extra=(), latency_ticks=None,
             config=None):
    """One npe_eval run; returns its JSON. `extra` are table flags (they name the file)."""
    tag = controller + ("_" + "_".join(a.strip("-") for a in extra if a.startswith("--"))
                        if extra else "")
    json_path = os.path.join(out_dir, "%s.json" % tag)
    cmd = [evaluator, "--scenario", scenario, "--controller", controller, "--seed", str(seed),
           "--quiet", "--json", json_path] + list(extra)
    if latency_ticks is not None:
        cmd += ["--latency-ticks", str(latency_ticks)]
    if config is not None:
        cmd += ["--config", config]
    print("running: " + " ".join(cmd), file=sys.stderr)
    proc = subprocess.run(cmd, stderr=subprocess.PIPE, text=True)
    if proc.returncode != 0:
        raise EvalError("npe_eval failed (%d): %s" % (proc.returncode, proc.stderr.strip()))
    try:
        with open(json_path) as f:
            return json.load(f)
    except (OSError, ValueError) as e:
        raise EvalError("cannot read %s: %s" % (json_path, e))


def fmt(v, digits=3):
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float) and not math.isfinite(v):
        return "-"
    return ("%." + str(digits) + "g") % v


def fmt_wide(v):
    """fmt, but values of 1000 and more as whole numbers (microseconds of the NMPC)."""
    if isinstance(v, float) and math.isfinite(v) and abs(v) >= 1000:
        return "%.0f" % v
    return fmt(v)


def timing(d, key):
    t = d["timing_ms"].get(key)
    if not t:
        return "-"
    return "%s / %s" % (fmt(t["mean"]), fmt(t["p99"]))


def timing_value(d, key, stat, scale=1.0):
    """d["timing_ms"][key][stat] * scale, or None."""
    t = (d.get("timing_ms") or {}).get(key)
    if not t or t.get(stat) is None:
        return None
    return t[stat] * scale


def steady_max(d):
    """The steady-state max [m] (npe_eval's "steady_state"), None when absent or null."""
    ss = d.get("steady_state")
    if not isinstance(ss, dict):
        return None
    return ss.get("max_m")


def violations(d):
    c = d["constraints"]["max_violation"]
    return "%s / %s / %s" % (fmt(c["velocity"]), fmt(c["attitude"]), fmt(c["input"]))


def row(name, d):
    t = d["table"]
    return "| %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s |" % (
        name, fmt(d["diverged"]), fmt(d["tracking"]["rms_position_m"]),
        fmt(d["tracking"]["max_position_m"]), fmt(d["attitude"]["max_roll_rad"]),
        fmt(d["attitude"]["max_pitch_rad"]), violations(d),
        fmt(t["nlp_solves"]), fmt(t["intermediate_fraction"]), timing(d, "query"),
        timing(d, "intermediate"), timing(d, "nlp"), timing(d, "control_step"),
        fmt(d["realtime_factor"]), fmt(steady_max(d)))


def resolve_scenario(arg):
    scenario = arg
    if not os.path.isfile(scenario):
        scenario = os.path.join(SCENARIO_DIR, arg + ".yaml")
    if not os.path.isfile(scenario):
        sys.exit("compare_controllers: no scenario %s" % arg)
    return scenario


def scenario_name(path):
    return os.path.splitext(os.path.basename(path))[0]


def plan(scenario, controllers, out_dir):
    """The runs of one scenario: (label, controller, table flags) in table order; the second
    list needs the first's NPE table."""
    table = os.path.join(out_dir, "table.bin")
    first = [(c, c, ["--table-out", table] if c == "npe" else []) for c in controllers]
    second = []
    if "npe" in controllers:
        second.append((SAVED, "npe", ["--table-in", table]))
    return first, second


def single(args, controllers):
    scenario = resolve_scenario(args.scenario)
    os.makedirs(args.out, exist_ok=True)
    first, second = plan(scenario, controllers, args.out)
    results = []
    try:
        for label, c, extra in first + second:
            results.append((label, run_eval(args.eval, scenario, c, args.out, args.seed, extra,
                                            args.latency_ticks, args.config)))
    except EvalError as e:
        sys.exit("compare_controllers: %s" % e)
    print("\n### %s\n" % scenario_name(scenario))
    print("| controller | diverged | rms pos [m] | max pos [m] | max roll [rad] | max pitch [rad] "
          "| max violation v / att / u | NLP solves | intermediate fraction | query mean / p99 [ms] "
          "| intermediate mean / p99 [ms] | NLP mean / p99 [ms] | control step mean / p99 [ms] "
          "| real-time factor | steady-state max [m] |")
    print("|" + " --- |" * 15)
    for c, d in results:
        print(row(c, d))


def run_all(args, controllers):
    scenarios = sorted(glob.glob(os.path.join(SCENARIO_DIR, "*.yaml")))
    if not scenarios:
        sys.exit("compare_controllers: no scenario files in %s" % SCENARIO_DIR)
    jobs = {}  # (scenario name, label) -> future
    order = []  # (scenario name, label) in table order
    failed = []

    def submit(pool, scenario, runs, out_dir):
        for label, c, extra in runs:
            key = (scenario_name(scenario), label)
            order.append(key)
            jobs[key] = pool.submit(run_eval, args.eval, scenario, c, out_dir, args.seed, extra,
                                    args.latency_ticks, args.config)

    with concurrent.futures.ThreadPoolExecutor(max_workers=args.jobs) as pool:
        later = []
        for scenario in scenarios:
            out_dir = os.path.join(args.out, scenario_name(scenario))
            os.makedirs(out_dir, exist_ok=True)
            first, second = plan(scenario, controllers, out_dir)
            submit(pool, scenario, first, out_dir)
            if second:
                later.append((scenario, second, out_dir))
        # A saved-table flight starts once the flight that saves the table has ended.
        for scenario, second, out_dir in later:
            key = (scenario_name(scenario), "npe")
            try:
                jobs[key].result()
            except EvalError:
                continue  # reported below; its dependent flight is not flown
            submit(pool, scenario, second, out_dir)
        results = {}
        for key in order:
            try:
                results[key] = jobs[key].result()
            except EvalError as e:
                failed.append(key)
                print("compare_controllers: %s / %s: %s" % (key[0], key[1], e), file=sys.stderr)

    names = [scenario_name(s) for s in scenarios]
    print("\n### all scenarios\n")
    print("| scenario | controller | rms pos [m] | steady-state max [m] "
          "| max violation v / att / u | NLP solves | intermediate fraction "
          "| control step mean / p99 [us] | NLP p99 [ms] |")
    print("|" + " --- |" * 9)
    for name in names:
        for key in [k for k in order if k[0] == name]:
            d = results.get(key)
            if d is None:
                print("| %s | %s | failed | - | - | - | - | - | - |" % key)
                continue
            label = key[1] + (" (diverged)" if d.get("diverged") else "")
            print("| %s | %s | %s | %s | %s | %s | %s | %s / %s | %s |" % (
                name, label, fmt(d["tracking"]["rms_position_m"]), fmt(steady_max(d)),
                violations(d), fmt(d["table"]["nlp_solves"]),
                fmt(d["table"]["intermediate_fraction"]),
                fmt_wide(timing_value(d, "control_step", "mean", 1e3)),
                fmt_wide(timing_value(d, "control_step", "p99", 1e3)),
                fmt_wide(timing_value(d, "nlp", "p99"))))

    def get(name, c):
        return results.get((name, c))

    def rms(d):
        return None if d is None else d["tracking"]["rms_position_m"]

    def ratio(a, b):
        if a is None or b is None or not b:
            return None
        return a / b

    def step(d, stat):
        return None if d is None else timing_value(d, "control_step", stat, 1e3)

    print("\n### NPE against the linear MPC and the ideal NMPC\n")
    print("| scenario | rms npe / lmpc / nmpc [m] | npe / lmpc | npe / nmpc "
          "| steady-state max npe / lmpc / nmpc [m] | step mean npe / lmpc "
          "| step p99 npe / lmpc [us] |")
    print("|" + " --- |" * 7)
    for name in names:
        npe, lmpc, nmpc = get(name, "npe"), get(name, "lmpc"), get(name, "nmpc")
        print("| %s | %s / %s / %s | %s | %s | %s / %s / %s | %s | %s / %s |" % (
            name, fmt(rms(npe)), fmt(rms(lmpc)), fmt(rms(nmpc)),
            fmt(ratio(rms(npe), rms(lmpc))), fmt(ratio(rms(npe), rms(nmpc))),
            *(fmt(None if d is None else steady_max(d)) for d in (npe, lmpc, nmpc)),
            fmt(ratio(step(npe, "mean"), step(lmpc, "mean"))),
            fmt_wide(step(npe, "p99")), fmt_wide(step(lmpc, "p99"))))
    print("\n### NPE's second flight, from the first flight's saved table\n")
    print("| scenario | NLP solves first / second | second / first "
          "| intermediate fraction first / second | evictions first / second "
          "| region elements first / second |")
    print("|" + " --- |" * 6)
    def table(d, key):
        return None if d is None else d["table"].get(key)

    for name in names:
        first, second = get(name, "npe"), get(name, SAVED)
        print("| %s | %s / %s | %s | %s / %s | %s / %s | %s / %s |" % (
            name, fmt(table(first, "nlp_solves")), fmt(table(second, "nlp_solves")),
            fmt(ratio(table(second, "nlp_solves"), table(first, "nlp_solves"))),
            fmt(table(first, "intermediate_fraction")),
            fmt(table(second, "intermediate_fraction")),
            fmt(table(first, "evictions")), fmt(table(second, "evictions")),
            fmt(table(first, "region_elements")), fmt(table(second, "region_elements"))))
    if args.jobs > 1:
        print("\n(--jobs %d: flights ran in parallel, the timing columns are not "
              "meaningful)" % args.jobs)
    if failed:
        sys.exit("compare_controllers: %d run(s) failed: %s" % (
            len(failed), ", ".join("%s/%s" % k for k in failed)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    which = ap.add_mutually_exclusive_group()
    which.add_argument("--scenario", default="takeoff_land",
                       help="scenario name in config/scenarios/ or a file (default takeoff_land)")
    which.add_argument("--all", action="store_true",
                       help="fly every scenario of config/scenarios/ (JSON in --out/<scenario>/)")
    ap.add_argument("--controllers", default="npe,lmpc,pd,nmpc")
    ap.add_argument("--eval", default=os.path.join(ROOT, "build/ws/devel/lib/npe_control/npe_eval"))
    ap.add_argument("--out", default=os.path.join(ROOT, "build/compare"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--config", default=None, metavar="FILE",
                    help="controller configuration passed to npe_eval (default: its own, "
                         "config/npe.yaml)")
    ap.add_argument("--latency-ticks", type=int, default=None, metavar="N",
                    help="passed to npe_eval: NPE's elements arrive N ticks after their job "
                         "started (default: not passed, the measured worker latency)")
    ap.add_argument("--jobs", type=int, default=1, metavar="J",
                    help="npe_eval processes run in parallel (default 1). The timing columns "
                         "are only meaningful with --jobs 1")
    args = ap.parse_args()
    if args.jobs < 1:
        ap.error("--jobs must be >= 1")
    if args.latency_ticks is not None and args.latency_ticks < 0:
        ap.error("--latency-ticks must be >= 0")
    controllers = [c for c in args.controllers.split(",") if c]
    if not controllers:
        ap.error("--controllers is empty")
    if not os.access(args.eval, os.X_OK):
        sys.exit("compare_controllers: %s is not built (run scripts/build npe_eval)" % args.eval)
    if args.all:
        run_all(args, controllers)
    else:
        single(args, controllers)


if __name__ == "__main__":
    main()
