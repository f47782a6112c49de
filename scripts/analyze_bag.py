#!/usr/bin/python3
"""Analyse a bag of an npe_control flight (topics of launch/sim_common.launch).

    analyze_bag.py BAG [--out DIR] [--config npe.yaml] [--period S]
                       [--odometry-twist-frame child|world]
    analyze_bag.py --replay DIR|replay.csv [--out DIR]

Writes DIR/table1.md (the paper's Table I from the npe/status timings) and the figures
DIR/fig2_tracking.png, DIR/fig3_usage.png, DIR/fig4_constraints.png,
DIR/fig6_switching.png; prints the table and the paths. Everything is read from
/npe/status (one message per 200 Hz tick: state, reference r1, command, controller id,
timings), so the bag needs only that topic.

When the bag has /odometry, its twist is checked against its positions. The twist is read
as nav_msgs/Odometry defines it, in child_frame_id (the body frame, rotated into the world
frame by the message's orientation), or, with --odometry-twist-frame world, as a world-frame
twist (a bag from an estimator that publishes one, or from quadrotor_sim when it still did).
Its mean over windows of about 0.1 s is compared with the finite difference of the positions
over the same window; the other reading's error is printed beside it, with a warning when
that one fits clearly better (the reading is never switched without the flag).

--replay reads what npe_replay wrote (its replay.csv: the replayed commands beside the
recorded ones), prints the rms and largest difference per axis and how many ticks the same
controller id served, and writes DIR/fig_replay.png (default DIR: the CSV's folder).

Table I rows: query, intermediate and control_step are per tick (ticks in which the
component ran); nlp is one sample per finished worker job (the tick where nlp_running
falls), local_qp and add_element one per added element (elements_added rises).
Repetitions (Fig. 3, 6): one per rise of the reference's z above the midpoint of its range
(takeoff_land: one takeoff-and-landing cycle), else windows of --period seconds.
"""
import argparse
import os
import sys
import xml.etree.ElementTree as ET

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import rosbag  # noqa: E402
import yaml  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_CONFIG = os.path.join(HERE, "..", "config", "npe.yaml")
ODOMETRY_WINDOW_S = 0.1  # finite-difference window of the /odometry twist check
COMPONENTS = ["query", "intermediate", "nlp", "local_qp", "add_element", "control_step"]


def load_bounds(config_path):
    """Velocity and thrust bounds as the controller computes them (settings.h defaults)."""
    b = {"velocity_max_mps": [3.5, 3.5, 1.0], "thrust_min_weight": 0.3, "thrust_max_weight": 2.0}
    g, urdf, mass = 9.81, "quadrotor.urdf", None
    try:
        with open(config_path) as f:
            cfg = yaml.safe_load(f) or {}
        b.update(cfg.get("bounds", {}) or {})
        model = cfg.get("model", {}) or {}
        g = float(model.get("gravity_mps2", g))
        urdf = model.get("urdf", urdf)
        root = ET.parse(os.path.join(os.path.dirname(os.path.abspath(config_path)), urdf)).getroot()
        for link in root.findall("link"):
            if link.get("name") == "base_link":
                mass = float(link.find("inertial/mass").get("value"))
    except (OSError, ET.ParseError, AttributeError, yaml.YAMLError) as e:
        print("analyze_bag: could not read the bounds from %s (%s): thrust bounds not drawn"
              % (config_path, e), file=sys.stderr)
    out = {"vz_max": float(b["velocity_max_mps"][2])}
    if mass is not None:
        out["thrust_min"] = float(b["thrust_min_weight"]) * mass * g
        out["thrust_max"] = float(b["thrust_max_weight"]) * mass * g
    return out


def read_status(bag_path):
    cols = {k: [] for k in ["t", "id", "size", "mode", "running", "elements", "query",
                            "intermediate", "control_step", "nlp", "local_qp", "add_element",
                            "p", "v", "att", "r", "yaw_r", "u", "misses", "int_ticks",
                            "table_ticks"]}
    controller = "?"
    with rosbag.Bag(bag_path) as bag:
        for _, m, _ in bag.read_messages(topics=["/npe/status"]):
            controller = m.controller or controller
            cols["t"].append(m.header.stamp.to_sec())
            cols["id"].append(m.active_id)
            cols["size"].append(m.table_size)
            cols["mode"].append(m.mode)
            cols["running"].append(m.nlp_running)
            cols["elements"].append(m.elements_added)
            cols["query"].append(m.query_ms)
            cols["intermediate"].append(m.intermediate_ms)
            cols["control_step"].append(m.control_step_ms)
            cols["nlp"].append(m.nlp_ms)
            cols["local_qp"].append(m.local_qp_ms)
            cols["add_element"].append(m.add_element_ms)
            cols["p"].append(list(m.position))
            cols["v"].append(list(m.velocity))
            cols["att"].append(list(m.attitude))
            cols["r"].append(list(m.reference_position))
            cols["yaw_r"].append(m.reference_yaw)
            cols["u"].append(list(m.command))
            cols["misses"].append(m.deadline_misses)
            cols["int_ticks"].append(m.intermediate_ticks)
            cols["table_ticks"].append(m.table_ticks)
    if not cols["t"]:
        raise SystemExit("analyze_bag: %s has no /npe/status messages" % bag_path)
    d = {k: np.asarray(v) for k, v in cols.items()}
    d["t"] = d["t"] - d["t"][0]
    d["controller"] = controller
    return d


def rotate(q, v):
    """Vectors v (n x 3) rotated by unit quaternions q (n x 4, w x y z): body -> world."""
    w, u = q[:, :1], q[:, 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def read_odometry(bag_path):
    """/odometry as arrays t, p, q (w x y z, normalised), linear twist; None if absent.
    Messages with a non-finite entry or a degenerate quaternion are left out."""
    rows = []
    with rosbag.Bag(bag_path) as bag:
        for _, m, _ in bag.read_messages(topics=["/odometry"]):
            p, o, v = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist.linear
            rows.append((m.header.stamp.to_sec(), p.x, p.y, p.z, o.w, o.x, o.y, o.z,
                         v.x, v.y, v.z))
    a = np.asarray(sorted(rows)).reshape(-1, 11)
    a = a[np.isfinite(a).all(axis=1)]
    a = a[np.linalg.norm(a[:, 4:8], axis=1) > 0.5]
    if len(a) < 3:
        return None
    q = a[:, 4:8] / np.linalg.norm(a[:, 4:8], axis=1, keepdims=True)
    return {"t": a[:, 0], "p": a[:, 1:4], "q": q, "linear": a[:, 8:11]}


def velocity_error(o, v_world, window_s=ODOMETRY_WINDOW_S):
    """|mean velocity - finite difference| [m/s] over windows of about window_s: the mean of
    v_world by the trapezoid rule on the stamps against the displacement over the time.
    Windows spanning a gap (a dropped message, > 3 x the median period) are skipped."""
    t, p = o["t"], o["p"]
    dt = np.diff(t)
    period = np.median(dt)
    if not period > 0:
        return np.zeros(0)
    m = max(1, int(round(window_s / period)))
    integral = np.concatenate([[np.zeros(3)], np.cumsum(0.5 * (v_world[1:] + v_world[:-1])
                                                        * dt[:, None], axis=0)])
    span = t[m:] - t[:-m]
    good = (span > 0) & (span <= 3.0 * m * period)
    fd = (p[m:] - p[:-m])[good] / span[good, None]
    mean = (integral[m:] - integral[:-m])[good] / span[good, None]
    return np.linalg.norm(mean - fd, axis=1)


def odometry_check(o, twist_frame):
    """Both readings of the twist against the positions; the line analyze_bag prints."""
    child = rotate(o["q"], o["linear"])
    world = o["linear"]
    used, other = (child, world) if twist_frame == "child" else (world, child)
    e, e_other = velocity_error(o, used), velocity_error(o, other)
    if len(e) == 0:
        return "odometry: too few messages with distinct stamps to check the twist", False
    other_name = "world" if twist_frame == "child" else "child"
    line = ("odometry: %d messages, twist read in the %s frame: |velocity - finite difference| "
            "max %.4f m/s, rms %.4f m/s over %d windows of %.2f s (read in the %s frame: max "
            "%.4f m/s, rms %.4f m/s); speed up to %.2f m/s"
            % (len(o["t"]), twist_frame, e.max(), np.sqrt(np.mean(e ** 2)), len(e),
               ODOMETRY_WINDOW_S, other_name, e_other.max(), np.sqrt(np.mean(e_other ** 2)),
               np.linalg.norm(used, axis=1).max()))
    rms, rms_other = np.sqrt(np.mean(e ** 2)), np.sqrt(np.mean(e_other ** 2))
    return line, bool(rms_other < 0.5 * rms and rms - rms_other > 0.02)


def timing_samples(d):
    ok = d["mode"] == 0
    running = d["running"].astype(bool)
    job_done = np.zeros_like(running)
    job_done[1:] = running[:-1] & ~running[1:]
    # A job may end and the next start in the same tick (running stays true): nlp_ms changes.
    job_done[1:] |= d["nlp"][1:] != d["nlp"][:-1]
    added = np.zeros_like(running)
    added[1:] = np.diff(d["elements"]) > 0
    return {
        "query": d["query"][ok & (d["query"] > 0)],
        "intermediate": d["intermediate"][ok & (d["id"] == 0) & (d["intermediate"] > 0)],
        "nlp": d["nlp"][job_done & (d["nlp"] > 0)],
        "local_qp": d["local_qp"][added],
        "add_element": d["add_element"][added],
        "control_step": d["control_step"][ok],
    }


def table1(d):
    lines = ["# Table I: computation times [ms] (%s, %d ticks, %.1f s)"
             % (d["controller"], len(d["t"]), d["t"][-1]), "",
             "| component | count | mean | std | p50 | p99 | max |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, x in timing_samples(d).items():
        if len(x) == 0:
            lines.append("| %s | 0 | - | - | - | - | - |" % name)
        else:
            lines.append("| %s | %d | %.4f | %.4f | %.4f | %.4f | %.4f |" % (
                name, len(x), x.mean(), x.std(ddof=1) if len(x) > 1 else 0.0,
                np.percentile(x, 50), np.percentile(x, 99), x.max()))
    n_int, n_tab = int(d["int_ticks"][-1]), int(d["table_ticks"][-1])
    lines += ["", "Table ticks %d, intermediate ticks %d (%.2f %%), final table size %d, "
              "deadline misses %d." % (n_tab, n_int, 100.0 * n_int / max(1, n_int + n_tab),
                                       int(d["size"][-1]), int(d["misses"][-1]))]
    return "\n".join(lines) + "\n"


def repetitions(d, period):
    """Start times of the repetitions."""
    z = d["r"][:, 2]
    lo, hi = z.min(), z.max()
    if hi - lo > 0.2:
        above = z > 0.5 * (lo + hi)
        rises = np.nonzero(above[1:] & ~above[:-1])[0] + 1
        if len(rises) >= 1:
            return d["t"][rises]
    return np.arange(0.0, d["t"][-1], period)


def fig_tracking(d, path):
    t, p, r, att = d["t"], d["p"], d["r"], d["att"]
    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for i, (name, c) in enumerate(zip("xyz", ["C0", "C1", "C2"])):
        ax[0].plot(t, p[:, i], c, label=name)
        ax[0].plot(t, r[:, i], c + "--", lw=0.8, label=name + " ref")
    ax[0].set_ylabel("position [m]")
    ax[0].legend(ncol=6, fontsize=8)
    ax[1].plot(t, np.linalg.norm(p - r, axis=1), "k")
    ax[1].set_ylabel("|p - r1| [m]")
    for i, name in enumerate(["roll", "pitch", "yaw"]):
        ax[2].plot(t, att[:, i], label=name)
    ax[2].set_ylabel("attitude [rad]")
    ax[2].set_xlabel("time [s]")
    ax[2].legend(ncol=3, fontsize=8)
    fig.suptitle("Tracking (%s)" % d["controller"])
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def fig_usage(d, starts, path):
    ids = d["id"]
    controlled = d["mode"] == 0
    uniq = sorted(set(ids[controlled].tolist()) | {0}) if d["controller"] == "npe" else \
        sorted(set(ids[controlled].tolist()) or {-1})
    col = {c: i for i, c in enumerate(uniq)}
    edges = list(starts) + [d["t"][-1] + 1e-9]
    if edges[0] > 0:
        edges = [0.0] + edges  # ticks before the first repetition: row 0
    usage = np.zeros((len(edges) - 1, len(uniq)))
    dt = np.median(np.diff(d["t"])) if len(d["t"]) > 1 else 0.005
    rep = np.searchsorted(edges, d["t"], side="right") - 1
    for k in np.nonzero(controlled)[0]:
        if 0 <= rep[k] < usage.shape[0]:
            usage[rep[k], col[ids[k]]] += dt
    fig, ax = plt.subplots(figsize=(max(6, 0.25 * len(uniq) + 3), 0.35 * usage.shape[0] + 2.5))
    im = ax.imshow(np.where(usage > 0, usage, np.nan), aspect="auto", cmap="viridis",
                   interpolation="nearest")
    ax.set_xlabel("controller id (column 0 = intermediate controller)")
    ax.set_ylabel("repetition")
    pre = 1 if len(edges) - 1 > len(starts) else 0
    ax.set_yticks(range(usage.shape[0]))
    ax.set_yticklabels((["before"] if pre else []) + [str(k) for k in range(len(starts))])
    step = max(1, len(uniq) // 20)
    ax.set_xticks(range(0, len(uniq), step))
    ax.set_xticklabels([str(u) for u in uniq][::step])
    fig.colorbar(im, ax=ax, label="time in use [s]")
    ax.set_title("Controller usage per repetition (%s)" % d["controller"])
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def fig_constraints(d, bounds, path):
    t = d["t"]
    fig, ax = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    ax[0].plot(t, d["v"][:, 2], "C0", label="v_z")
    for s in (1, -1):
        ax[0].axhline(s * bounds["vz_max"], color="r", ls="--", lw=0.8)
    ax[0].set_ylabel("v_z [m/s]")
    ax[1].plot(t, d["u"][:, 0], "C1", label="thrust")
    for key in ("thrust_min", "thrust_max"):
        if key in bounds:
            ax[1].axhline(bounds[key], color="r", ls="--", lw=0.8)
    ax[1].set_ylabel("thrust F [N]")
    ax[1].set_xlabel("time [s]")
    fig.suptitle("Constraints: z velocity and thrust with their bounds (%s)" % d["controller"])
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def fig_switching(d, starts, path):
    fig, ax = plt.subplots(figsize=(10, 5))
    edges = list(starts) + [d["t"][-1]]
    cmap = plt.get_cmap("viridis")
    n = max(1, len(edges) - 1)
    for k in range(len(edges) - 1):
        sel = (d["t"] >= edges[k]) & (d["t"] < edges[k + 1])
        if not sel.any():
            continue
        ids = np.where(d["mode"][sel] == 0, d["id"][sel], np.nan)  # safe ticks: gaps
        ax.step(d["t"][sel] - edges[k], ids, where="post", color=cmap(k / n), lw=1.0,
                label="rep %d" % k)
    ax.set_xlabel("time within repetition [s]")
    ax.set_ylabel("active controller id (0 = intermediate)")
    ax.set_title("Controller switches overlaid across repetitions (%s)" % d["controller"])
    if len(edges) - 1 <= 12:
        ax.legend(fontsize=8, ncol=4)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def read_replay(path):
    """npe_replay's CSV (a file, or the folder holding replay.csv) as named columns."""
    csv = os.path.join(path, "replay.csv") if os.path.isdir(path) else path
    if not os.path.isfile(csv):
        raise SystemExit("analyze_bag: no such replay CSV: %s" % csv)
    d = np.genfromtxt(csv, delimiter=",", names=True)
    if d.size < 1 or "recorded_F" not in d.dtype.names:
        raise SystemExit("analyze_bag: %s is not a replay.csv of npe_replay" % csv)
    return csv, np.atleast_1d(d)


REPLAY_AXES = [("F", "N"), ("tau_x", "N m"), ("tau_y", "N m"), ("tau_z", "N m")]


def replay_summary(d):
    """One line: rms / max |replayed - recorded| per axis over the ticks with a recorded
    command, and the ticks served by the recorded controller id."""
    have = np.isfinite(d["recorded_F"])
    parts = []
    for axis, unit in REPLAY_AXES:
        e = (d[axis] - d["recorded_" + axis])[have]
        parts.append("%s rms %.4g max %.4g %s" % (axis, np.sqrt(np.mean(e ** 2)) if e.size else 0.0,
                                                   np.abs(e).max() if e.size else 0.0, unit))
    ids = np.isfinite(d["recorded_id"])
    same = int(np.sum(d["controller_id"][ids] == d["recorded_id"][ids]))
    return ("replay: %d ticks compared; |replayed - recorded|: %s; same controller id in %d of "
            "%d ticks" % (int(have.sum()), ", ".join(parts), same, int(ids.sum())))


def fig_replay(d, path):
    t = d["t"]
    fig, ax = plt.subplots(5, 1, figsize=(10, 11), sharex=True)
    for i, (axis, unit) in enumerate(REPLAY_AXES):
        ax[i].plot(t, d["recorded_" + axis], "k", lw=1.2, label="recorded")
        ax[i].plot(t, d[axis], "C1--", lw=0.9, label="replayed")
        ax[i].set_ylabel("%s [%s]" % (axis, unit))
        twin = ax[i].twinx()
        twin.plot(t, d[axis] - d["recorded_" + axis], "C3", lw=0.6)
        twin.set_ylabel("difference", color="C3", fontsize=8)
    ax[0].legend(ncol=2, fontsize=8)
    ax[4].plot(t, d["recorded_id"], "k.", ms=2, label="recorded")
    ax[4].plot(t, d["controller_id"], "C1.", ms=1, label="replayed")
    ax[4].set_ylabel("controller id")
    ax[4].set_xlabel("time [s]")
    ax[4].legend(ncol=2, fontsize=8)
    fig.suptitle("npe_replay: replayed against recorded commands (difference in red)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main_replay(a):
    csv, d = read_replay(a.replay)
    out = a.out or os.path.dirname(os.path.abspath(csv))
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, "fig_replay.png")
    fig_replay(d, path)
    print(replay_summary(d))
    print(path)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("bag", nargs="?")
    ap.add_argument("--out", default=None, help="output folder (default: next to the bag)")
    ap.add_argument("--config", default=DEFAULT_CONFIG, help="npe.yaml for the bounds")
    ap.add_argument("--period", type=float, default=10.0,
                    help="[s] repetition length when the reference has no take-off steps")
    ap.add_argument("--odometry-twist-frame", choices=["child", "world"], default="child",
                    help="frame of the recorded /odometry twist: child (child_frame_id, as "
                    "nav_msgs/Odometry defines it) or world (bags with a world-frame twist)")
    ap.add_argument("--replay", default=None, metavar="DIR|CSV",
                    help="read npe_replay's replay.csv (or the folder holding it) instead of a bag")
    a = ap.parse_args()
    if a.replay is not None:
        if a.bag is not None:
            raise SystemExit("analyze_bag: give a bag or --replay, not both")
        return main_replay(a)
    if a.bag is None:
        raise SystemExit("analyze_bag: a bag (or --replay DIR) is required")
    if not os.path.isfile(a.bag):
        raise SystemExit("analyze_bag: no such bag: %s" % a.bag)
    out = a.out or os.path.splitext(os.path.abspath(a.bag))[0] + "_analysis"
    os.makedirs(out, exist_ok=True)
    d = read_status(a.bag)
    text = table1(d)
    paths = {"table1": os.path.join(out, "table1.md")}
    with open(paths["table1"], "w") as f:
        f.write(text)
    starts = repetitions(d, a.period)
    paths["fig2"] = os.path.join(out, "fig2_tracking.png")
    fig_tracking(d, paths["fig2"])
    paths["fig3"] = os.path.join(out, "fig3_usage.png")
    fig_usage(d, starts, paths["fig3"])
    paths["fig4"] = os.path.join(out, "fig4_constraints.png")
    fig_constraints(d, load_bounds(a.config), paths["fig4"])
    paths["fig6"] = os.path.join(out, "fig6_switching.png")
    fig_switching(d, starts, paths["fig6"])
    print(text)
    odometry = read_odometry(a.bag)
    if odometry is None:
        print("odometry: no /odometry in the bag (twist not checked)")
    else:
        line, other_fits = odometry_check(odometry, a.odometry_twist_frame)
        print(line)
        if other_fits:
            other = "world" if a.odometry_twist_frame == "child" else "child"
            print("analyze_bag: WARNING: the /odometry twist fits the %s-frame reading clearly "
                  "better: try --odometry-twist-frame %s" % (other, other), file=sys.stderr)
    for p in paths.values():
        print(p)


if __name__ == "__main__":
    main()
