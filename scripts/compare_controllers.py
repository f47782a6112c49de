#!/usr/bin/python3
"""Runs every controller on a scenario with npe_eval and prints a Markdown table.

usage: scripts/compare_controllers.py [--scenario NAME|FILE] [--controllers npe,lmpc,pd,nmpc]
                                      [--eval PATH] [--out DIR] [--seed N]

For the takeoff_land scenario it also flies NPE a second time from the table saved by the
first run (the paper's Fig. 5: the intermediate controller should then not be needed).
The JSON of every run is kept in --out (default build/compare).
"""
import argparse
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_eval(evaluator, scenario, controller, out_dir, seed, extra=()):
    tag = controller + ("_" + "_".join(a.strip("-") for a in extra if a.startswith("--"))
                        if extra else "")
    json_path = os.path.join(out_dir, "%s.json" % tag)
    cmd = [evaluator, "--scenario", scenario, "--controller", controller, "--seed", str(seed),
           "--quiet", "--json", json_path] + list(extra)
    print("running: " + " ".join(cmd), file=sys.stderr)
    proc = subprocess.run(cmd, stderr=subprocess.PIPE, text=True)
    if proc.returncode != 0:
        sys.exit("compare_controllers: npe_eval failed (%d): %s" % (proc.returncode,
                                                                   proc.stderr.strip()))
    with open(json_path) as f:
        return json.load(f)


def fmt(v, digits=3):
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    return ("%." + str(digits) + "g") % v


def timing(d, key):
    t = d["timing_ms"].get(key)
    if not t:
        return "-"
    return "%s / %s" % (fmt(t["mean"]), fmt(t["p99"]))


def row(name, d):
    c = d["constraints"]["max_violation"]
    t = d["table"]
    return "| %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s |" % (
        name, fmt(d["diverged"]), fmt(d["tracking"]["rms_position_m"]),
        fmt(d["tracking"]["max_position_m"]), fmt(d["attitude"]["max_roll_rad"]),
        fmt(d["attitude"]["max_pitch_rad"]), "%s / %s / %s" % (fmt(c["velocity"]),
                                                               fmt(c["attitude"]),
                                                               fmt(c["input"])),
        fmt(t["nlp_solves"]), fmt(t["intermediate_fraction"]), timing(d, "query"),
        timing(d, "intermediate"), timing(d, "nlp"), timing(d, "control_step"),
        fmt(d["realtime_factor"]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="takeoff_land")
    ap.add_argument("--controllers", default="npe,lmpc,pd,nmpc")
    ap.add_argument("--eval", default=os.path.join(ROOT, "build/ws/devel/lib/npe_control/npe_eval"))
    ap.add_argument("--out", default=os.path.join(ROOT, "build/compare"))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    scenario = args.scenario
    if not os.path.isfile(scenario):
        scenario = os.path.join(ROOT, "config/scenarios", scenario + ".yaml")
    if not os.path.isfile(scenario):
        sys.exit("compare_controllers: no scenario %s" % args.scenario)
    if not os.access(args.eval, os.X_OK):
        sys.exit("compare_controllers: %s is not built (run scripts/build npe_eval)" % args.eval)
    os.makedirs(args.out, exist_ok=True)
    table = os.path.join(args.out, "table.bin")
    results = []
    for c in args.controllers.split(","):
        extra = ["--table-out", table] if c == "npe" else []
        results.append((c, run_eval(args.eval, scenario, c, args.out, args.seed, extra)))
    name = os.path.splitext(os.path.basename(scenario))[0]
    if name == "takeoff_land" and "npe" in args.controllers.split(","):
        results.append(("npe (saved table)",
                        run_eval(args.eval, scenario, "npe", args.out, args.seed,
                                 ["--table-in", table])))
    print("\n### %s\n" % name)
    print("| controller | diverged | rms pos [m] | max pos [m] | max roll [rad] | max pitch [rad] "
          "| max violation v / att / u | NLP solves | intermediate fraction | query mean / p99 [ms] "
          "| intermediate mean / p99 [ms] | NLP mean / p99 [ms] | control step mean / p99 [ms] "
          "| real-time factor |")
    print("|" + " --- |" * 14)
    for c, d in results:
        print(row(c, d))


if __name__ == "__main__":
    main()
