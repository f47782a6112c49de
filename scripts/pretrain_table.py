#!/usr/bin/python3
"""Pre-trains an NPE table: flies NPE on several scenarios, merges the tables it learned.

usage: scripts/pretrain_table.py [SCENARIO ...] [--out DIR] [--jobs J] [--config FILE]
                                 [--max-size N] [--rounds R] [--compact]
                                 [--compact-by use|cover] [--sample K] [--evaluate] [--seed N]
                                 [--latency-ticks N] [--eval PATH] [--table-tool PATH]

Each scenario (a name in config/scenarios/ or a file; default: every file there) is flown by
its own `npe_eval --controller npe --table-out DIR/<scenario>.table` process (J at a time,
default 2), with an empty table. The tables are then merged by `npe_table merge` into
DIR/merged.table. With --rounds R > 1 (default 2) every scenario is flown again from the
merged table, R - 1 times, each round's tables (the merged table and what its flight learnt,
DIR/<scenario>.round<r>.table) merged into the next DIR/merged.table: what a flight still
misses from the merged table is learnt where that flight goes.

With --compact every scenario is flown once more from DIR/merged.table, recording its table
queries (`--record-queries DIR/<scenario>.merged.queries`, JSON in
DIR/<scenario>.merged.json): the flights the table serves, not those that learnt it (which
visit the states of a flight still learning). `npe_table compact --by use` (the default of
--compact-by) then keeps the elements that flew some tick of them, `--by cover` a set cover
of their queries (--sample K passed to it), in DIR/compacted.table. With --evaluate every
scenario is flown from DIR/merged.table (once: those flights) and from
DIR/compacted.table with --compact (DIR/<scenario>.compacted.json), and a table compares
their intermediate fractions and NLP solves with the learning flights'.

--max-size N flies with a copy of the configuration (DIR/config.yaml) whose table.max_size is
N, so that a flight keeps every element it learned (the table signature does not cover
max_size: the tables still load with the original configuration). The JSON of every flight
is kept: DIR/<scenario>.json (round 1), DIR/<scenario>.round<r>.json. Contract:
doc/interfaces.md "pretrain_table.py".
"""
import argparse
import concurrent.futures
import glob
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENARIO_DIR = os.path.join(ROOT, "config/scenarios")
BIN = os.path.join(ROOT, "build/ws/devel/lib/npe_control")


def die(msg):
    sys.exit("pretrain_table: %s" % msg)


def resolve(arg):
    path = arg if os.path.isfile(arg) else os.path.join(SCENARIO_DIR, arg + ".yaml")
    if not os.path.isfile(path):
        die("no scenario %s" % arg)
    return os.path.abspath(path)


def name_of(path):
    return os.path.splitext(os.path.basename(path))[0]


def config_copy(config, max_size, out_dir):
    """A copy of `config` with table.max_size = max_size and an absolute URDF path."""
    import yaml
    with open(config) as f:
        data = yaml.safe_load(f) or {}
    model = data.setdefault("model", {})
    urdf = model.get("urdf", "quadrotor.urdf")
    if not os.path.isabs(urdf):
        model["urdf"] = os.path.join(os.path.dirname(os.path.abspath(config)), urdf)
    data.setdefault("table", {})["max_size"] = max_size
    path = os.path.join(out_dir, "config.yaml")
    with open(path, "w") as f:
        yaml.safe_dump(data, f, sort_keys=False)
    return path


def run(cmd):
    print("running: " + " ".join(cmd), file=sys.stderr)
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc.returncode, proc.stdout, proc.stderr.strip()


def fly(args, scenario, config, table_in=None, tag="", record=False, learn=False):
    """One npe_eval flight (JSON DIR/<scenario><tag>.json) from an empty table or from
    `table_in`; with `learn` its table in DIR/<scenario><tag>.table, with `record` its
    queries in DIR/<scenario><tag>.queries."""
    name = name_of(scenario)
    base = os.path.join(args.out, name)
    cmd = [args.eval, "--scenario", scenario, "--controller", "npe", "--quiet",
           "--seed", str(args.seed), "--json", base + tag + ".json"]
    if table_in:
        cmd += ["--table-in", table_in]
    if learn:
        cmd += ["--table-out", base + tag + ".table"]
    if record:
        cmd += ["--record-queries", base + tag + ".queries"]
    if config:
        cmd += ["--config", config]
    if args.latency_ticks is not None:
        cmd += ["--latency-ticks", str(args.latency_ticks)]
    code, _, err = run(cmd)
    if code != 0:
        raise RuntimeError("%s: npe_eval failed (%d): %s" % (name, code, err))
    with open(base + tag + ".json") as f:
        return json.load(f)


def fly_all(args, scenarios, config, table_in=None, tag="", record=False, learn=False):
    """Every scenario, args.jobs at a time: {name: JSON}; exits naming the failed ones."""
    results, failed = {}, []
    with concurrent.futures.ThreadPoolExecutor(max_workers=args.jobs) as pool:
        futures = {name_of(s): pool.submit(fly, args, s, config, table_in, tag, record, learn)
                   for s in scenarios}
        for s in scenarios:
            try:
                results[name_of(s)] = futures[name_of(s)].result()
            except (RuntimeError, OSError, ValueError) as e:
                failed.append(name_of(s))
                print("pretrain_table: %s" % e, file=sys.stderr)
    if failed:
        die("%d flight(s) failed: %s" % (len(failed), ", ".join(failed)))
    return results


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                    help="scenario names in config/scenarios/ or files (default: all)")
    ap.add_argument("--out", default=os.path.join(ROOT, "build/pretrain"), metavar="DIR")
    ap.add_argument("--jobs", type=int, default=2, metavar="J",
                    help="npe_eval processes run in parallel (default 2)")
    ap.add_argument("--config", default=None, metavar="FILE",
                    help="controller configuration (default config/npe.yaml)")
    ap.add_argument("--max-size", type=int, default=None, metavar="N",
                    help="fly with a copy of the configuration whose table.max_size is N")
    ap.add_argument("--rounds", type=int, default=2, metavar="R",
                    help="learning rounds: R - 1 more flights of every scenario from the "
                         "merged table, merged again (default 2)")
    ap.add_argument("--compact", action="store_true",
                    help="fly from the merged table, recording, and compact it against that")
    ap.add_argument("--compact-by", choices=("use", "cover"), default="use",
                    help="npe_table compact --by: keep the elements those flights used "
                         "(default), or a set cover of their queries")
    ap.add_argument("--sample", type=int, default=1, metavar="K",
                    help="npe_table compact --sample K with --compact-by cover (default 1)")
    ap.add_argument("--evaluate", action="store_true",
                    help="fly every scenario again from the merged (and compacted) table")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--latency-ticks", type=int, default=None, metavar="N",
                    help="passed to npe_eval (default: the measured worker latency)")
    ap.add_argument("--eval", default=os.path.join(BIN, "npe_eval"))
    ap.add_argument("--table-tool", default=os.path.join(BIN, "npe_table"))
    args = ap.parse_args()
    if args.jobs < 1:
        ap.error("--jobs must be >= 1")
    if args.sample < 1:
        ap.error("--sample must be >= 1")
    if args.sample != 1 and args.compact_by != "cover":
        ap.error("--sample applies to --compact-by cover only")
    if args.rounds < 1:
        ap.error("--rounds must be >= 1")
    if args.max_size is not None and not 1 <= args.max_size <= 10000:
        ap.error("--max-size must be in [1, 10000]")
    for tool in (args.eval, args.table_tool):
        if not os.access(tool, os.X_OK):
            die("%s is not built (run scripts/build npe_eval npe_table)" % tool)
    scenarios = [resolve(s) for s in args.scenarios] or sorted(
        os.path.abspath(p) for p in glob.glob(os.path.join(SCENARIO_DIR, "*.yaml")))
    if not scenarios:
        die("no scenarios")
    names = [name_of(s) for s in scenarios]
    if len(set(names)) != len(names):
        die("two scenarios share a name: %s" % ", ".join(names))
    os.makedirs(args.out, exist_ok=True)
    config = os.path.abspath(args.config) if args.config else None
    if args.max_size is not None:
        config = config_copy(config or os.path.join(ROOT, "config/npe.yaml"), args.max_size,
                             args.out)

    merged = os.path.join(args.out, "merged.table")
    cfg = ["--config", config] if config else []
    results = None
    for r in range(1, args.rounds + 1):
        # Round 1 learns from an empty table; each later one from the last merged table.
        tag = "" if r == 1 else ".round%d" % r
        flown = fly_all(args, scenarios, config, None if r == 1 else merged, tag, learn=True)
        results = results or flown
        if args.rounds > 1:
            print("\nround %d (%s):" % (r, "from an empty table" if r == 1 else
                                        "from the merged table of round %d" % (r - 1)))
        print("| scenario | diverged | elements | NLP solves | intermediate fraction | evictions |")
        print("|" + " --- |" * 6)
        for name in names:
            t = flown[name]["table"]
            print("| %s | %s | %s | %s | %.4g | %s |" % (
                name, "yes" if flown[name]["diverged"] else "no", t["size_final"],
                t["nlp_solves"], t["intermediate_fraction"], t["evictions"]))
        tables = [os.path.join(args.out, n + tag + ".table") for n in names]
        code, out, err = run([args.table_tool, "merge"] + tables + ["--out", merged] + cfg)
        if code != 0:
            die(err)
        print(out.strip())
    from_merged = None
    if args.compact:
        from_merged = fly_all(args, scenarios, config, merged, ".merged", record=True)
        compacted = os.path.join(args.out, "compacted.table")
        queries = [os.path.join(args.out, n + ".merged.queries") for n in names]
        by = ["--by", args.compact_by]
        if args.compact_by == "cover":
            by += ["--sample", str(args.sample)]
        code, out, err = run([args.table_tool, "compact", merged, "--flights"] + queries +
                             ["--out", compacted] + by + cfg)
        if code != 0:
            die(err)
        print(out.strip())
    if args.evaluate:
        flown = [("merged", from_merged or fly_all(args, scenarios, config, merged, ".merged"))]
        if args.compact:
            flown.append(("compacted", fly_all(args, scenarios, config, compacted,
                                               ".compacted")))
        labels = " / ".join(label for label, _ in flown)
        print("\n| scenario | intermediate fraction learning / %s | NLP solves learning / %s |"
              % (labels, labels))
        print("|" + " --- |" * 3)
        for name in names:
            runs = [results[name]] + [r[name] for _, r in flown]
            print("| %s | %s | %s |" % (
                name, " / ".join("%.4g" % d["table"]["intermediate_fraction"] for d in runs),
                " / ".join(str(d["table"]["nlp_solves"]) for d in runs)))


if __name__ == "__main__":
    main()
