#!/usr/bin/python3
"""rostest node of npe_control: checks on the real nodes, one scenario per .test file.

Private parameter ~check selects the test case:
  hover          setpoint 1 m; after takeoff the vehicle holds position within ~tolerance for 5 s
  rate_analysis  command/wrench >= ~min_rate Hz over 10 s while the worker solves; then
                 analyze_bag.py on the bag the .test records writes its table and PNGs
  learn          setpoint 1.5 m then 0: the table grows, the vehicle reaches 1.5 m and lands;
                 npe/save_table writes ~table (for takeoff_land_reuse.test)
  reuse          the same flight with table_in = ~table: no intermediate-controller ticks
  observer       mismatched plant (heavier, wind): setpoint ~target_z from the ground; from
                 ~settle s on, for ~window s, the mean position error < ~max_mean_error and
                 npe/disturbance's force.z in [~force_z_min, ~force_z_max]; then
                 npe/reset_observer succeeds and the estimate restarts from zero
  bad_input      no simulator: this node publishes odometry and references itself, every
                 bad-input class (non-finite, bad quaternion, wrong frame, wrong child frame,
                 stale, future and backwards stamps; reference jumps, wrong frames, non-finite, out of range,
                 empty; then no odometry): every command is finite and in bounds, the safe
                 actions are taken, each refusal is counted by reason and logged
  stress         takeoff and landing while one busy process per core loads the machine:
                 reports missed deadlines, worst tick and wake-up latency, command rate
  bad_params     npe_controller started with a misspelt key, a wrong type, a value out of
                 range or an unknown odometry_twist_frame exits with status 1 and one FATAL
                 line naming the key
  diagnostics    no simulator: this node publishes odometry at ~odometry_rate; /diagnostics
                 reports once a second, its mode item OK while the odometry flows, ERROR
                 (hover hold) within ~max_delay s once it stops, OK again within ~max_delay s
                 after it resumes; npe/predicted_path (N + 1 poses, from the state) and
                 npe/reference_path (N poses) come at ~path_rate
  replay         a flight recorded to ~bag from the controller's first flying tick, replayed
                 by npe_replay (no master): the commands within ~max_rms_thrust /
                 ~max_rms_torque rms of the recorded ones, the same controller id in at least
                 ~min_same_id_fraction of the ticks, the same result twice; analyze_bag.py
                 --replay reads the CSV
  yaw_odometry   a flight with large yaw changes (and translations during them) recorded to
                 ~bag: the recorded twist, rotated by the recorded attitude (the twist is in
                 child_frame_id), matches the central-difference velocity of the recorded
                 positions within ~max_velocity_error; read as a world-frame twist it does
                 not (> ~min_world_reading_error); the holds track within ~max_hold_error /
                 ~max_hold_yaw_error; analyze_bag.py reads the bag the same way (and reads
                 it wrongly when told --odometry-twist-frame world)
"""
import math
import os
import re
import subprocess
import sys
import threading
import time
import unittest

import rospy
import rostest
from geometry_msgs.msg import PoseStamped, Transform, Twist, WrenchStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Log
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from npe_control.msg import ControllerStatus

PKG = "npe_control"


class Recorder:
    """Keeps the latest status, every wrench and the controller's log lines."""

    def __init__(self):
        self.lock = threading.Lock()
        self.status = None
        self.statuses = []
        self.wrenches = []  # (stamp, receipt, force.z, torques)
        self.logs = []
        self.keep_status = False
        rospy.Subscriber("npe/status", ControllerStatus, self._status, queue_size=1000)
        rospy.Subscriber("command/wrench", WrenchStamped, self._wrench, queue_size=1000,
                         tcp_nodelay=True)
        rospy.Subscriber("/rosout", Log, self._log, queue_size=100)

    def _status(self, m):
        with self.lock:
            self.status = m
            if self.keep_status:
                self.statuses.append(m)

    def _wrench(self, m):
        w = m.wrench
        with self.lock:
            self.wrenches.append((m.header.stamp.to_sec(), time.time(), w.force.z,
                                  (w.torque.x, w.torque.y, w.torque.z)))

    def _log(self, m):
        if "npe_controller" in m.name:
            with self.lock:
                self.logs.append(m.msg)

    def latest(self):
        with self.lock:
            return self.status

    def wait_status(self, timeout):
        end = time.time() + timeout
        while time.time() < end and not rospy.is_shutdown():
            if self.latest() is not None:
                return self.latest()
            time.sleep(0.05)
        return None


def setpoint(pub, z, x=0.0, y=0.0):
    m = PoseStamped()
    m.header.stamp = rospy.Time.now()
    m.header.frame_id = "world"
    m.pose.position.x, m.pose.position.y, m.pose.position.z = x, y, z
    m.pose.orientation.w = 1.0
    pub.publish(m)


class FlightChecks(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.started = time.time()
        rospy.init_node("flight_checks")
        cls.rec = Recorder()
        cls.sp = rospy.Publisher("setpoint", PoseStamped, queue_size=1, latch=True)

    def fly_to(self, z, timeout, tol=0.05):
        """Holds setpoint z; returns the status when |z - target| < tol and |vz| < 0.1."""
        end = time.time() + timeout
        while time.time() < end and not rospy.is_shutdown():
            setpoint(self.sp, z)
            s = self.rec.latest()
            if s is not None and abs(s.position[2] - z) < tol and abs(s.velocity[2]) < 0.1:
                return s
            time.sleep(0.1)
        s = self.rec.latest()
        self.fail("did not reach z = %.2f m within %.0f s (z = %s)"
                  % (z, timeout, None if s is None else "%.3f" % s.position[2]))

    # ------------------------------------------------------------------------------
    def test_flight(self):
        check = rospy.get_param("~check")
        self.assertIsNotNone(self.rec.wait_status(20.0), "no npe/status from npe_controller")
        getattr(self, "check_" + check)()

    def check_hover(self):
        tol = rospy.get_param("~tolerance", 0.05)
        self.fly_to(1.0, 20.0)
        time.sleep(1.0)  # settle
        worst = 0.0
        end = time.time() + 5.0
        while time.time() < end:
            setpoint(self.sp, 1.0)
            s = self.rec.latest()
            err = math.sqrt(s.position[0] ** 2 + s.position[1] ** 2 + (s.position[2] - 1.0) ** 2)
            worst = max(worst, err)
            self.assertEqual(s.mode, ControllerStatus.MODE_CONTROL)
            time.sleep(0.02)
        rospy.loginfo("hover: worst position error over 5 s: %.4f m", worst)
        self.assertLess(worst, tol, "hover error %.4f m > %.3f m" % (worst, tol))

    def check_rate_analysis(self):
        min_rate = rospy.get_param("~min_rate", 195.0)
        window = rospy.get_param("~window", 10.0)
        # The player starts after its start delay; measure from then on (take-off: the
        # worker solves NLPs during the first climb).
        time.sleep(2.0)
        with self.rec.lock:
            self.rec.wrenches = []
            self.rec.statuses = []
            self.rec.keep_status = True
        time.sleep(window + 0.5)
        with self.rec.lock:
            w = list(self.rec.wrenches)
            st = list(self.rec.statuses)
            self.rec.keep_status = False
        stamps = sorted(x[0] for x in w)
        t0 = stamps[0] + 0.25
        n = sum(1 for t in stamps if t0 <= t < t0 + window)
        rate = n / window
        gaps = [b - a for a, b in zip(stamps, stamps[1:])]
        solving = sum(1 for s in st if s.nlp_running)
        misses = st[-1].deadline_misses - st[0].deadline_misses if st else -1
        rospy.loginfo("rate: %.1f Hz over %.0f s (max gap %.1f ms), %d ticks with the worker "
                      "solving, %d deadline misses", rate, window, 1e3 * max(gaps), solving,
                      misses)
        print("MEASURED command/wrench rate: %.2f Hz, max gap %.1f ms, ticks with NLP running: %d,"
              " deadline misses: %d" % (rate, 1e3 * max(gaps), solving, misses))
        self.assertTrue(all(math.isfinite(x[2]) for x in w))
        self.assertGreater(solving, 0, "the worker never ran during the window")
        self.assertGreaterEqual(rate, min_rate)

        bag = rospy.get_param("~bag")
        end = time.time() + 40.0

        def written():  # by this run's recorder (rosbag record --duration closes it itself)
            return os.path.isfile(bag) and os.path.getmtime(bag) > self.started
        while time.time() < end and not written():
            time.sleep(0.5)
        self.assertTrue(written(), "the bag %s was not written" % bag)
        out = os.path.splitext(bag)[0] + "_analysis"
        script = os.path.join(rospy.get_param("~package_dir"), "scripts", "analyze_bag.py")
        r = subprocess.run(["/usr/bin/python3", script, bag, "--out", out],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=120)
        print(r.stdout.decode())
        self.assertEqual(r.returncode, 0, r.stdout.decode())
        for f in ["table1.md", "fig2_tracking.png", "fig3_usage.png", "fig4_constraints.png",
                  "fig6_switching.png"]:
            p = os.path.join(out, f)
            self.assertTrue(os.path.isfile(p) and os.path.getsize(p) > (100 if f.endswith(".md") else 5000), p)
        with open(os.path.join(out, "table1.md")) as f:
            text = f.read()
        for row in ["query", "intermediate", "nlp", "local_qp", "add_element", "control_step"]:
            self.assertIn("| %s |" % row, text)

    def check_stress(self):
        """Takeoff and landing while one busy process per core competes for the CPUs."""
        min_rate = rospy.get_param("~min_rate", 150.0)
        cores = os.cpu_count() or 2
        load = [subprocess.Popen(["/usr/bin/python3", "-c", "while True: pass"])
                for _ in range(cores)]
        try:
            time.sleep(1.0)  # let the load settle in
            with self.rec.lock:
                self.rec.wrenches = []
                self.rec.statuses = []
                self.rec.keep_status = True
            started = time.time()
            for _ in range(rospy.get_param("~cycles", 3)):
                self.fly_to(1.5, 30.0)
                time.sleep(1.0)
                self.fly_to(0.0, 30.0, tol=0.05)
                time.sleep(1.0)
            elapsed = time.time() - started
        finally:
            for p in load:
                p.kill()
                p.wait()
        with self.rec.lock:
            w = list(self.rec.wrenches)
            st = list(self.rec.statuses)
            self.rec.keep_status = False
        self.assertTrue(st and w, "no status/commands recorded")
        # The controller's own tick count over its status stamps (a loaded subscriber here may
        # drop messages; the received-command rate is printed as well).
        n_ticks = st[-1].ticks - st[0].ticks
        rate = n_ticks / (st[-1].header.stamp - st[0].header.stamp).to_sec()
        stamps = sorted(x[0] for x in w)
        received = (len(stamps) - 1) / (stamps[-1] - stamps[0])
        gaps = [b - a for a, b in zip(stamps, stamps[1:])]
        ticks = sorted(s.last_tick_ms for s in st)
        late = sorted(s.wakeup_late_ms for s in st)

        def p99(v):
            return v[min(len(v) - 1, int(0.99 * len(v)))]
        misses = st[-1].deadline_misses - st[0].deadline_misses
        print("STRESS (%d busy processes, realtime_priority %s): %.1f s flight, %d ticks, "
              "%d deadline misses (%.2f %%), tick time worst %.3f ms / p99 %.3f ms, wake-up late "
              "worst %.3f ms / p99 %.3f ms, tick rate %.1f Hz (commands received here %.1f Hz, "
              "max gap %.1f ms), %d NLP jobs, table %d"
              % (cores, rospy.get_param("~priority", "?"), elapsed, n_ticks, misses,
                 100.0 * misses / max(1, n_ticks), ticks[-1], p99(ticks), late[-1], p99(late),
                 rate, received, 1e3 * max(gaps), st[-1].jobs_posted - st[0].jobs_posted,
                 st[-1].table_size))
        self.assertTrue(all(math.isfinite(x[2]) and all(math.isfinite(t) for t in x[3])
                            for x in w))
        # A scheduler stall longer than odometry_timeout (0.1 s) at normal priority makes the
        # odometry stale: hover thrust for those ticks is the designed safe response. Anything
        # else (no odometry, zero thrust, or hover for more than a few stalls) is a fault.
        safe = st[-1].safe_ticks - st[0].safe_ticks
        print("STRESS: %d safe ticks (%.2f %%), modes seen %s"
              % (safe, 100.0 * safe / max(1, n_ticks), sorted({s.mode for s in st})))
        self.assertTrue(all(s.mode in (ControllerStatus.MODE_CONTROL,
                                       ControllerStatus.MODE_STALE_HOVER) for s in st),
                        "a tick without odometry or at zero thrust under load")
        self.assertLessEqual(safe, 0.005 * n_ticks, "stale odometry in %d ticks" % safe)
        self.assertGreaterEqual(rate, min_rate)

    def check_learn(self):
        table = rospy.get_param("~table")
        if os.path.exists(table):
            os.remove(table)
        os.makedirs(os.path.dirname(table) or ".", exist_ok=True)
        cycles = rospy.get_param("~cycles", 2)  # more cycles: a table that covers more states
        for _ in range(cycles):
            s = self.fly_to(1.5, 20.0)
            self.assertGreater(s.table_size, 0, "the table did not grow")
            time.sleep(1.0)
            s = self.fly_to(0.0, 20.0, tol=0.03)
            time.sleep(1.0)
        rospy.loginfo("learn: landed, table %d elements, %d intermediate ticks", s.table_size,
                      s.intermediate_ticks)
        rospy.wait_for_service("npe/save_table", 5.0)
        res = rospy.ServiceProxy("npe/save_table", Trigger)()
        self.assertTrue(res.success, res.message)
        self.assertTrue(os.path.isfile(table))
        print("LEARN: table %d elements, intermediate ticks %d, saved: %s"
              % (s.table_size, s.intermediate_ticks, res.message))

    def check_reuse(self):
        table = rospy.get_param("~table")
        self.assertTrue(os.path.isfile(table),
                        "%s missing: run takeoff_land_learn.test first" % table)
        s0 = self.rec.latest()
        self.assertGreater(s0.table_size, 0, "table_in was not loaded")
        self.fly_to(1.5, 20.0)
        time.sleep(1.0)
        s = self.fly_to(0.0, 20.0, tol=0.03)
        print("REUSE: table %d -> %d elements, ticks %d, intermediate ticks %d, table ticks %d"
              % (s0.table_size, s.table_size, s.ticks, s.intermediate_ticks, s.table_ticks))
        max_fraction = rospy.get_param("~max_intermediate_fraction", 0.0)
        self.assertLessEqual(s.intermediate_ticks, max_fraction * s.ticks,
                             "%d intermediate ticks with the prior table" % s.intermediate_ticks)

    def check_observer(self):
        """Disturbance observer against a plant heavier than the model, in a wind."""
        z = rospy.get_param("~target_z", 1.5)
        settle = rospy.get_param("~settle", 8.0)
        window = rospy.get_param("~window", 4.0)
        max_err = rospy.get_param("~max_mean_error", 0.02)
        fz_lo = rospy.get_param("~force_z_min", -2.6)
        fz_hi = rospy.get_param("~force_z_max", -1.4)
        lock = threading.Lock()
        dist = []  # (header stamp [s], force (x, y, z), torque (x, y, z), frame_id)

        def on_disturbance(m):
            f, t = m.wrench.force, m.wrench.torque
            with lock:
                dist.append((m.header.stamp.to_sec(), (f.x, f.y, f.z), (t.x, t.y, t.z),
                             m.header.frame_id))
        sub = rospy.Subscriber("npe/disturbance", WrenchStamped, on_disturbance,
                               queue_size=1000, tcp_nodelay=True)

        def between(a, b):
            with lock:
                return [d for d in dist if a <= d[0] < b]

        # Take off to the setpoint and hold it; measure after the transient.
        t0 = rospy.Time.now().to_sec()
        while rospy.Time.now().to_sec() < t0 + settle and not rospy.is_shutdown():
            setpoint(self.sp, z)
            time.sleep(0.1)
        with self.rec.lock:
            self.rec.statuses = []
            self.rec.keep_status = True
        while rospy.Time.now().to_sec() < t0 + settle + window and not rospy.is_shutdown():
            setpoint(self.sp, z)
            time.sleep(0.1)
        with self.rec.lock:
            st = list(self.rec.statuses)
            self.rec.keep_status = False
        self.assertGreater(len(st), 0.5 * 200 * window, "too few npe/status messages")
        self.assertTrue(all(s.mode == ControllerStatus.MODE_CONTROL for s in st))
        errs = [math.sqrt(s.position[0] ** 2 + s.position[1] ** 2 + (s.position[2] - z) ** 2)
                for s in st]
        mean_err = sum(errs) / len(errs)
        win = between(t0 + settle, t0 + settle + window)
        self.assertGreater(len(win), 0.5 * 200 * window, "too few npe/disturbance messages")
        self.assertTrue(all(d[3] == "world" for d in win), "npe/disturbance frame_id")
        self.assertTrue(all(math.isfinite(v) for d in win for v in d[1] + d[2]))
        f_mean = [sum(d[1][i] for d in win) / len(win) for i in range(3)]
        tau_mean = [sum(d[2][i] for d in win) / len(win) for i in range(3)]
        last = st[-1]
        print("OBSERVER: mean position error %.4f m (max %.4f m) over %.0f s from %.0f s; "
              "estimate force (%.3f, %.3f, %.3f) N world, torque (%.4f, %.4f, %.4f) N m body; "
              "status force (%.3f, %.3f, %.3f) N, observer_rejections %d, refinements %d, "
              "table %d, jobs %d"
              % (mean_err, max(errs), window, settle, f_mean[0], f_mean[1], f_mean[2],
                 tau_mean[0], tau_mean[1], tau_mean[2], last.disturbance_force[0],
                 last.disturbance_force[1], last.disturbance_force[2],
                 last.observer_rejections, last.refinements, last.table_size,
                 last.jobs_posted))
        self.assertLess(mean_err, max_err, "mean position error %.4f m >= %.3f m"
                        % (mean_err, max_err))
        self.assertTrue(fz_lo <= f_mean[2] <= fz_hi, "force.z %.3f N not in [%.2f, %.2f] N"
                        % (f_mean[2], fz_lo, fz_hi))
        # npe/status carries its two parts: the force estimate and the thrust effectiveness
        # (whose share of the thrust, level at the hold, is the rest of the vertical force).
        explained_z = (last.disturbance_force[2]
                       + (last.thrust_effectiveness - 1.0) * last.command[0])
        print("OBSERVER: status force.z %.3f N, thrust effectiveness %.4f, explained %.3f N"
              % (last.disturbance_force[2], last.thrust_effectiveness, explained_z))
        self.assertAlmostEqual(explained_z, f_mean[2], delta=0.3)

        # Reset: success, and the messages published after the reply start from zero.
        before = math.sqrt(sum(v * v for v in win[-1][1]))
        rospy.wait_for_service("npe/reset_observer", 5.0)
        res = rospy.ServiceProxy("npe/reset_observer", Trigger)()
        t_reply = rospy.Time.now().to_sec()
        self.assertTrue(res.success, res.message)
        end = time.time() + 1.2
        while time.time() < end and not rospy.is_shutdown():
            setpoint(self.sp, z)
            time.sleep(0.1)
        after = between(t_reply, t_reply + 0.1)
        self.assertGreater(len(after), 5, "too few npe/disturbance messages after the reset")
        norms = [math.sqrt(sum(v * v for v in d[1])) for d in after]
        later = between(t_reply + 1.0, t_reply + 1.2)
        self.assertGreater(len(later), 5)
        later_fz = sum(d[1][2] for d in later) / len(later)
        sub.unregister()
        print("OBSERVER RESET: '%s'; |force| %.3f N before, %.4f N at the first message after "
              "the reply, at most %.4f N over the next 0.1 s; force.z %.3f N 1 s later"
              % (res.message, before, norms[0], max(norms), later_fz))
        self.assertLess(norms[0], 0.1 * before, "the estimate did not restart from zero")
        self.assertLess(max(norms), 0.25 * before, "the estimate did not restart from zero")
        self.assertLess(later_fz, 0.0, "the observer does not learn the extra weight again")

    def check_bad_input(self):
        """Every bad-input class (README "Bad input and safe behaviour") against the controller.

        The safe action of refused odometry is hover thrust with zero moments (then zero
        thrust after hover_hold_time); of a refused reference, holding the last valid one.
        Every command must be finite and within the thrust bounds, every refusal counted by
        its reason in npe/status and logged."""
        pub = rospy.Publisher("odometry", Odometry, queue_size=50, tcp_nodelay=True)
        ref_pub = rospy.Publisher("reference", MultiDOFJointTrajectory, queue_size=10)
        sp_pub = rospy.Publisher("setpoint", PoseStamped, queue_size=10)
        hover = rospy.get_param("~hover_thrust")
        hold = rospy.get_param("~hover_hold_time")
        max_thrust = rospy.get_param("~max_thrust")
        sent = {}  # reason -> bad messages published

        def odom(value=None, age=0.0, frame="world", qw=1.0, child="base_link"):
            m = Odometry()
            m.header.stamp = rospy.Time.now() - rospy.Duration(age)
            m.header.frame_id = frame
            m.child_frame_id = child
            m.pose.pose.position.z = 1.0 if value is None else value
            m.pose.pose.orientation.w = qw
            pub.publish(m)

        def phase(seconds, reason=None, every=None, **kw):
            """Publishes odometry every 5 ms for `seconds`; returns the wrenches received.
            every=(n, good_kw): each n-th message is a good one with good_kw instead."""
            with self.rec.lock:
                self.rec.wrenches = []
            end = time.time() + seconds
            i = 0
            while time.time() < end:
                if kw.get("publish", True):
                    if every and i % every[0] == 0:
                        odom(**every[1])
                    else:
                        odom(kw.get("value"), kw.get("age", 0.0), kw.get("frame", "world"),
                             kw.get("qw", 1.0), kw.get("child", "base_link"))
                        if reason:
                            sent[reason] = sent.get(reason, 0) + 1
                i += 1
                time.sleep(0.005)
            with self.rec.lock:
                return list(self.rec.wrenches)

        def sane(w):
            return all(math.isfinite(x[2]) and all(math.isfinite(t) for t in x[3])
                       and -1e-9 <= x[2] <= max_thrust + 1e-9 for x in w)

        def hovering(w):
            # The hover thrust as sent: divided by the thrust effectiveness the observer had
            # learnt (it is not updated while the odometry is refused, so it stays constant).
            sent = hover / self.rec.latest().thrust_effectiveness
            return all(abs(x[2] - sent) < 1e-6 and x[3] == (0.0, 0.0, 0.0) for x in w)

        def expect_refused(w, field, mode=ControllerStatus.MODE_STALE_HOVER):
            s = self.rec.latest()
            self.assertTrue(len(w) > 50 and sane(w), field + ": command not finite/in bounds")
            self.assertGreater(getattr(s, field), 0, field + " not counted")
            if mode is not None:
                self.assertEqual(s.mode, mode, field)

        time.sleep(1.0)  # connections
        w = phase(2.0)
        self.assertTrue(len(w) > 100 and sane(w))
        self.assertEqual(self.rec.latest().mode, ControllerStatus.MODE_CONTROL)

        w = phase(1.0, "odometry_non_finite", value=float("nan"))
        expect_refused(w, "odometry_non_finite")
        self.assertTrue(hovering(w[len(w) // 2:]), "NaN odometry: not hover thrust, zero moments")

        phase(0.5)  # recover
        self.assertEqual(self.rec.latest().mode, ControllerStatus.MODE_CONTROL)
        w = phase(1.0, "odometry_stale", age=1.0)  # stamped 1 s ago
        expect_refused(w, "odometry_stale")
        phase(0.5)
        w = phase(0.5, "odometry_wrong_frame", frame="map")
        expect_refused(w, "odometry_wrong_frame")
        self.assertTrue(hovering(w[len(w) // 2:]), "wrong frame: not the hover command")
        phase(0.5)
        w = phase(0.5, "odometry_wrong_child_frame", child="camera_link")
        expect_refused(w, "odometry_wrong_child_frame")
        self.assertTrue(hovering(w[len(w) // 2:]), "wrong child frame: not the hover command")
        phase(0.5)
        w = phase(0.5, "odometry_bad_quaternion", qw=1.2)
        expect_refused(w, "odometry_bad_quaternion")
        phase(0.5)
        w = phase(0.5, "odometry_future_stamp", age=-1.0)  # 1 s ahead of now
        expect_refused(w, "odometry_future_stamp")
        phase(0.5)
        # Backwards: a message stamped 90 ms ahead (accepted: within odometry_timeout), then
        # messages stamped now, i.e. before it; every 20th message is another one ahead.
        w = phase(1.0, "odometry_time_backwards", every=(20, {"age": -0.09}))
        expect_refused(w, "odometry_time_backwards", mode=None)
        phase(0.5)
        self.assertEqual(self.rec.latest().mode, ControllerStatus.MODE_CONTROL)

        # References, with good odometry at (0, 0, 1): the hold reference is that pose.
        def reference_phase(make, reason, seconds=0.5):
            with self.rec.lock:
                self.rec.wrenches = []
            end = time.time() + seconds
            i = 0
            while time.time() < end:
                if i % 4 == 0 and make is not None:
                    make()
                    if reason:
                        sent[reason] = sent.get(reason, 0) + 1
                odom()
                i += 1
                time.sleep(0.005)
            with self.rec.lock:
                return list(self.rec.wrenches)

        def pose_msg(x, z=1.0, frame="world"):
            m = PoseStamped()
            m.header.stamp = rospy.Time.now()
            m.header.frame_id = frame
            m.pose.position.x, m.pose.position.z = x, z
            m.pose.orientation.w = 1.0
            return m

        def trajectory(frame="world", n=3, x0=0.0, nan=False):
            m = MultiDOFJointTrajectory()
            m.header.stamp = rospy.Time.now()
            m.header.frame_id = frame
            for k in range(n):
                pt = MultiDOFJointTrajectoryPoint()
                tr = Transform()
                tr.translation.x = float("nan") if nan and k == 1 else x0 + 0.01 * k
                tr.translation.z = 1.0
                tr.rotation.w = 1.0
                pt.transforms.append(tr)
                pt.velocities.append(Twist())
                pt.time_from_start = rospy.Duration(0.02 * (k + 1))
                m.points.append(pt)
            return m

        held = list(self.rec.latest().reference_position)
        cases = [
            (lambda: sp_pub.publish(pose_msg(20.0)), "reference_jump"),
            (lambda: sp_pub.publish(pose_msg(0.5, frame="base_link")), "reference_wrong_frame"),
            (lambda: sp_pub.publish(pose_msg(float("inf"))), "reference_non_finite"),
            (lambda: ref_pub.publish(trajectory(frame="odom")), "reference_wrong_frame"),
            (lambda: ref_pub.publish(trajectory(nan=True)), "reference_non_finite"),
            (lambda: ref_pub.publish(trajectory(n=0)), "reference_empty"),
            (lambda: ref_pub.publish(trajectory(x0=2e6)), "reference_out_of_range"),
            (lambda: ref_pub.publish(trajectory(x0=8.0)), "reference_jump"),
        ]
        for make, reason in cases:
            w = reference_phase(make, reason)
            s = self.rec.latest()
            self.assertTrue(len(w) > 50 and sane(w), reason + ": command not finite/in bounds")
            self.assertGreater(getattr(s, reason), 0, reason + " not counted")
            self.assertEqual(list(s.reference_position), held,
                             reason + ": the held reference moved")
            self.assertEqual(s.mode, ControllerStatus.MODE_CONTROL)
        reference_phase(lambda: sp_pub.publish(pose_msg(1.0)), None)  # valid: 1 m step
        self.assertAlmostEqual(self.rec.latest().reference_position[0], 1.0, places=9)

        w = phase(hold + 1.5, publish=False)  # no odometry at all
        self.assertTrue(len(w) > 100 and sane(w))
        self.assertTrue(all(x[2] == 0.0 for x in w[-50:]), "no zero thrust after hover_hold_time")
        self.assertEqual(self.rec.latest().mode, ControllerStatus.MODE_STALE_ZERO)
        time.sleep(1.0)
        s = self.rec.latest()
        with self.rec.lock:
            logs = list(self.rec.logs)
        text = "\n".join(logs)
        print("CONTROLLER LOG:\n" + text)
        for phrase in ["non-finite", "stale", "zero thrust", "not the world frame",
                       "child_frame_id is not the body frame", "not a unit quaternion", "future", "backwards", "max_reference_jump",
                       "holding the last valid reference"]:
            self.assertIn(phrase, text)
        counted = {r: getattr(s, r) for r in sent}
        print("BAD INPUTS: %d messages in %d classes sent, %d refused by the controller "
              "(bad_odometry %d + bad_reference %d); per class sent/refused: %s"
              % (sum(sent.values()), len(sent), s.bad_odometry + s.bad_reference,
                 s.bad_odometry, s.bad_reference,
                 ", ".join("%s %d/%d" % (r, sent[r], counted[r]) for r in sorted(sent))))
        for r in sent:  # a message can be dropped by a queue, never accepted
            self.assertLessEqual(counted[r], sent[r], r)
            self.assertGreaterEqual(counted[r], sent[r] // 2, r)
        self.assertEqual(s.bad_odometry, sum(getattr(s, r) for r in sent if r.startswith("odom")))

    def check_yaw_odometry(self):
        """The recorded twist against the recorded positions on a flight with yaw turns.

        Ground truth is the positions: between two consecutive messages the displacement over
        the stamp difference (sim time: the plant's own time) is the mean velocity, which the
        trapezoid of the two twists, rotated into the world frame by their own orientations,
        matches up to the integrator's error. The rotation is written out here, not taken
        from the package's code."""
        import rosbag
        bag = rospy.get_param("~bag")
        max_error = rospy.get_param("~max_velocity_error")
        min_world_error = rospy.get_param("~min_world_reading_error")
        max_hold_error = rospy.get_param("~max_hold_error")
        max_hold_yaw_error = rospy.get_param("~max_hold_yaw_error")

        def written():  # by this run's recorder (rosbag record --duration closes it itself)
            return os.path.isfile(bag) and os.path.getmtime(bag) > self.started
        end = time.time() + 90.0
        while time.time() < end and not written():
            time.sleep(0.5)
        self.assertTrue(written(), "the bag %s was not written" % bag)

        def rotate(q, v):  # q = (w, x, y, z) unit: body -> world
            w, u = q[0], q[1:]
            t = [2.0 * c for c in cross(u, v)]
            ut = cross(u, t)
            return [v[i] + w * t[i] + ut[i] for i in range(3)]

        def cross(a, b):
            return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                    a[0] * b[1] - a[1] * b[0]]

        def yaw_of(q):
            w, x, y, z = q
            return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))

        def wrap(a):
            return math.atan2(math.sin(a), math.cos(a))

        odo, st, frames = [], [], set()
        with rosbag.Bag(bag) as b:
            for topic, m, _ in b.read_messages(topics=["/odometry", "/npe/status"]):
                if topic == "/odometry":
                    o, v = m.pose.pose.orientation, m.twist.twist.linear
                    n = math.sqrt(o.w ** 2 + o.x ** 2 + o.y ** 2 + o.z ** 2)
                    pos = m.pose.pose.position
                    odo.append((m.header.stamp.to_sec(), [pos.x, pos.y, pos.z],
                                [o.w / n, o.x / n, o.y / n, o.z / n], [v.x, v.y, v.z]))
                    frames.add((m.header.frame_id, m.child_frame_id))
                else:
                    st.append(m)
        odo.sort(key=lambda r: r[0])
        self.assertEqual(frames, {("world", "base_link")})
        self.assertGreater(len(odo), 0.8 * 200 * 24, "too few odometry messages in the bag")

        errors, world_errors, speeds, yaws, skipped = [], [], [], [], 0
        for (t0, p0, q0, l0), (t1, p1, q1, l1) in zip(odo, odo[1:]):
            dt = t1 - t0
            if not 0.0 < dt <= 0.0075:  # a message the recorder dropped: skip the pair
                skipped += 1
                continue
            fd = [(p1[i] - p0[i]) / dt for i in range(3)]
            v0, v1 = rotate(q0, l0), rotate(q1, l1)
            mid = [0.5 * (v0[i] + v1[i]) for i in range(3)]
            mid_world = [0.5 * (l0[i] + l1[i]) for i in range(3)]
            errors.append(math.sqrt(sum((mid[i] - fd[i]) ** 2 for i in range(3))))
            world_errors.append(math.sqrt(sum((mid_world[i] - fd[i]) ** 2 for i in range(3))))
            speeds.append(math.sqrt(sum(c * c for c in mid)))
            yaws.append(yaw_of(q0))
        rms = math.sqrt(sum(e * e for e in errors) / len(errors))
        worst = max(range(len(errors)), key=lambda k: errors[k])
        print("YAW ODOMETRY: %d message pairs (%d skipped), speed up to %.2f m/s, yaw %.2f .. "
              "%.2f rad; twist rotated by the attitude vs finite difference: max %.5f m/s "
              "(at %.2f m/s), rms %.5f m/s; twist read as world-frame: max %.3f m/s, rms %.3f m/s"
              % (len(errors), skipped, max(speeds), min(yaws), max(yaws), errors[worst],
                 speeds[worst], rms, max(world_errors),
                 math.sqrt(sum(e * e for e in world_errors) / len(world_errors))))
        self.assertLess(skipped, 0.01 * len(odo))
        self.assertGreater(max(speeds), 0.5, "the flight did not translate")
        self.assertGreater(max(yaws) - min(yaws), 5.0, "the flight did not turn")
        self.assertLess(max(errors), max_error)
        self.assertGreater(max(world_errors), min_world_error,
                           "this flight does not tell the two twist frames apart")

        # Tracking: every hold of 4 s or more (3.5 s of constant r1 at least), from 1.5 s to
        # 0.5 s before its end (the horizon sees the next setpoint 0.2 s ahead).
        control = [m for m in st if m.mode == ControllerStatus.MODE_CONTROL]
        self.assertTrue(control, "no controlled tick in the bag")
        first = st.index(control[0])
        self.assertTrue(all(m.mode == ControllerStatus.MODE_CONTROL for m in st[first:]),
                        "safe-mode ticks in flight")
        # Under sim time a message can arrive before the controller's first /clock (stamped
        # in its future, refused as such); none may be refused for its frames.
        last = st[-1]
        print("YAW ODOMETRY refused: %d (wrong frame %d, wrong child frame %d, future stamp %d)"
              % (last.bad_odometry, last.odometry_wrong_frame, last.odometry_wrong_child_frame,
                 last.odometry_future_stamp))
        self.assertEqual(last.odometry_wrong_frame + last.odometry_wrong_child_frame, 0)
        holds, start = [], 0
        for k in range(1, len(control) + 1):
            if k == len(control) or \
                    list(control[k].reference_position) != list(control[start].reference_position) \
                    or control[k].reference_yaw != control[start].reference_yaw:
                holds.append(control[start:k])
                start = k
        report = []
        for h in holds:
            t_end = h[-1].header.stamp.to_sec()
            if t_end - h[0].header.stamp.to_sec() < 3.5:
                continue
            win = [m for m in h if t_end - 1.5 <= m.header.stamp.to_sec() <= t_end - 0.5]
            pos = sum(math.sqrt(sum((m.position[i] - m.reference_position[i]) ** 2
                                    for i in range(3))) for m in win) / len(win)
            yaw = sum(abs(wrap(m.attitude[2] - m.reference_yaw)) for m in win) / len(win)
            report.append((list(h[0].reference_position), h[0].reference_yaw, pos, yaw))
        print("YAW ODOMETRY holds (reference, yaw, mean position error [m], mean |yaw error| "
              "[rad]): " + "; ".join("(%.1f, %.1f, %.1f) %.2f: %.4f, %.4f" % (
                  r[0][0], r[0][1], r[0][2], r[1], r[2], r[3]) for r in report))
        self.assertEqual(len(report), 5, "expected the take-off and four turning holds")
        for r in report:
            self.assertLess(r[2], max_hold_error, "hold %s" % (r,))
            self.assertLess(r[3], max_hold_yaw_error, "hold %s" % (r,))

        # analyze_bag.py reads the twist as the message defines it, and as a world-frame
        # twist only when told to (then it is wrong, and says the other reading fits).
        script = os.path.join(rospy.get_param("~package_dir"), "scripts", "analyze_bag.py")
        pattern = re.compile(r"twist read in the (\w+) frame: \|velocity - finite difference\| "
                             r"max ([0-9.]+) m/s")
        for frame in ["child", "world"]:
            out = os.path.splitext(bag)[0] + "_analysis_" + frame
            r = subprocess.run(["/usr/bin/python3", script, bag, "--out", out,
                                "--odometry-twist-frame", frame],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=120)
            text = r.stdout.decode()
            self.assertEqual(r.returncode, 0, text)
            found = pattern.search(text)
            self.assertIsNotNone(found, text)
            print("ANALYZE_BAG --odometry-twist-frame %s: %s" % (frame, found.group(0)))
            self.assertEqual(found.group(1), frame)
            if frame == "child":
                self.assertLess(float(found.group(2)), max_error)
                self.assertNotIn("WARNING", text)
            else:
                self.assertGreater(float(found.group(2)), min_world_error)
                self.assertIn("try --odometry-twist-frame child", text)

    def check_diagnostics(self):
        """/diagnostics of a controller fed odometry by this node (no simulator)."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        from nav_msgs.msg import Path
        rate = rospy.get_param("~odometry_rate", 50.0)
        max_delay = rospy.get_param("~max_delay", 3.0)
        pub = rospy.Publisher("odometry", Odometry, queue_size=10, tcp_nodelay=True)
        lock = threading.Lock()
        reports = []  # (receipt wall time, {name: status})

        def on_diagnostics(m):
            with lock:
                reports.append((time.time(), {s.name: s for s in m.status}))
        sub = rospy.Subscriber("/diagnostics", DiagnosticArray, on_diagnostics, queue_size=10)
        paths = {"npe/predicted_path": [], "npe/reference_path": []}  # (receipt, message)

        def on_path(m, topic):
            with lock:
                paths[topic].append((time.time(), m))
        path_subs = [rospy.Subscriber(topic, Path, on_path, callback_args=topic, queue_size=10)
                     for topic in paths]
        flowing = threading.Event()
        done = threading.Event()

        def publish():  # hovering at 1 m, at rest
            while not done.is_set() and not rospy.is_shutdown():
                if flowing.is_set():
                    m = Odometry()
                    m.header.stamp = rospy.Time.now()
                    m.header.frame_id, m.child_frame_id = "world", "base_link"
                    m.pose.pose.position.z = 1.0
                    m.pose.pose.orientation.w = 1.0
                    pub.publish(m)
                time.sleep(1.0 / rate)
        publisher = threading.Thread(target=publish)
        publisher.start()
        mode_name = "npe_controller: mode"
        levels = {DiagnosticStatus.OK: "OK", DiagnosticStatus.WARN: "WARN",
                  DiagnosticStatus.ERROR: "ERROR"}

        def wait_mode(level, timeout, since):
            """The first report received after `since` whose mode item has `level`."""
            end = time.time() + timeout
            while time.time() < end and not rospy.is_shutdown():
                with lock:
                    for t, items in reports:
                        if t > since and mode_name in items and items[mode_name].level == level:
                            return t, items
                time.sleep(0.05)
            with lock:
                seen = [(round(t - since, 2), levels.get(i[mode_name].level), i[mode_name].message)
                        for t, i in reports if t > since and mode_name in i]
            self.fail("no %s report of %s within %.1f s (after: %s)"
                      % (levels[level], mode_name, timeout, seen))

        def show(what, t, items, since):
            print("DIAGNOSTICS %s, %.2f s after the change: %s" % (what, t - since, "; ".join(
                "%s %s (%s)" % (n, levels.get(s.level), s.message) for n, s in sorted(items.items()))))
        try:
            start = time.time()
            flowing.set()
            t, items = wait_mode(DiagnosticStatus.OK, 5.0 + max_delay, start)
            show("flowing", t, items, start)
            self.assertEqual(len(items), 5, list(items))
            for name in ["control loop", "mode", "inputs", "table", "worker"]:
                self.assertIn("npe_controller: " + name, items)
            self.assertTrue(all(s.hardware_id == "npe_controller" for s in items.values()))
            mode = {kv.key: kv.value for kv in items[mode_name].values}
            self.assertEqual(mode["mode"], "flying")
            self.assertEqual(mode["odometry stale"], "no")
            loop = {kv.key: kv.value for kv in items["npe_controller: control loop"].values}
            print("DIAGNOSTICS control rate %s Hz, deadline misses %s"
                  % (loop["rate [Hz]"], loop["deadline misses"]))
            self.assertGreater(float(loop["rate [Hz]"]), 150.0)
            # The paths while the odometry flows, over 2 s.
            t_paths = time.time()
            time.sleep(2.0)
            with lock:
                got = {k: [m for t, m in v if t >= t_paths] for k, v in paths.items()}
            predicted, reference = got["npe/predicted_path"], got["npe/reference_path"]
            path_rate = rospy.get_param("~path_rate", 10.0)
            print("PATHS over 2 s: %d predicted (%d poses, first z %.3f), %d reference (%d poses)"
                  % (len(predicted), len(predicted[-1].poses) if predicted else -1,
                     predicted[-1].poses[0].pose.position.z if predicted else float("nan"),
                     len(reference), len(reference[-1].poses) if reference else -1))
            for msgs in (predicted, reference):
                self.assertGreaterEqual(len(msgs), 0.7 * 2.0 * path_rate)
                self.assertLessEqual(len(msgs), 1.3 * 2.0 * path_rate + 1)
                self.assertTrue(all(m.header.frame_id == "world" for m in msgs))
            self.assertEqual(len(predicted[-1].poses), len(reference[-1].poses) + 1)
            self.assertAlmostEqual(predicted[-1].poses[0].pose.position.z, 1.0, delta=1e-9)
            self.assertAlmostEqual(reference[-1].poses[0].pose.position.z, 1.0, delta=1e-9)

            time.sleep(1.0)
            stopped = time.time()
            flowing.clear()
            t, items = wait_mode(DiagnosticStatus.ERROR, max_delay, stopped)
            show("stopped", t, items, stopped)
            mode = {kv.key: kv.value for kv in items[mode_name].values}
            self.assertIn(mode["mode"], ["hover hold", "zero thrust"])
            self.assertEqual(mode["odometry stale"], "yes")
            self.assertIn("odometry stale", items[mode_name].message)

            time.sleep(1.0)
            resumed = time.time()
            flowing.set()
            t, items = wait_mode(DiagnosticStatus.OK, max_delay, resumed)
            show("resumed", t, items, resumed)
            self.assertEqual({kv.key: kv.value for kv in items[mode_name].values}["mode"],
                             "flying")
        finally:
            done.set()
            publisher.join()
            sub.unregister()
            for s in path_subs:
                s.unregister()
        with lock:
            stamps = [t for t, _ in reports if t >= start]
        gaps = [b - a for a, b in zip(stamps, stamps[1:])]
        print("DIAGNOSTICS %d reports, %.2f s apart on average (%.2f .. %.2f s)"
              % (len(stamps), sum(gaps) / len(gaps), min(gaps), max(gaps)))
        self.assertAlmostEqual(sum(gaps) / len(gaps), 1.0, delta=0.15)

    def check_replay(self):
        """npe_replay on a bag of this flight (recorded by the .test file)."""
        import json
        bag = rospy.get_param("~bag")
        end = time.time() + 60.0

        def written():  # by this run's recorder, closed (rosbag record --duration)
            return (os.path.isfile(bag) and os.path.getmtime(bag) > self.started
                    and not os.path.exists(bag + ".active"))
        while time.time() < end and not written():
            time.sleep(0.5)
        self.assertTrue(written(), "the bag %s was not written" % bag)
        out = os.path.splitext(bag)[0] + "_replay"
        runs = []
        for _ in range(2):
            r = subprocess.run(["rosrun", PKG, "npe_replay", bag, "--out", out],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=120)
            self.assertEqual(r.returncode, 0, r.stderr.decode())
            runs.append(json.loads(r.stdout.decode()))
        s = runs[0]
        print("REPLAY stderr: " + r.stderr.decode().strip())
        print("REPLAY: %d ticks (%s), odometry matched %d, reference matched %d, latency %s "
              "ticks (recorded jobs %d, up to %d ticks; replayed jobs at the recorded latency %d, "
              "at the median %d), odometry made of the status %d, %d identical, same id %s of "
              "%d; rms difference F %.4g N, tau %.3g %.3g %.3g N m (same id: F %.4g N; other "
              "id: F %.4g N); max F %.4g N, tau %.3g %.3g %.3g N m; table %d elements (%d NLPs)"
              % (s["ticks"], s["tick_source"], s["odometry_matched_ticks"],
                 s["reference_matched_ticks"], s["latency_ticks"], s["recorded_jobs"],
                 s["recorded_latency_ticks_max"], s["jobs_at_recorded_latency"],
                 s["jobs_at_median_latency"], s["odometry_made_ticks"], s["identical_ticks"],
                 s["same_id_ticks"], s["compared_ticks"], s["rms_difference"]["F"],
                 s["rms_difference"]["tau_x"], s["rms_difference"]["tau_y"],
                 s["rms_difference"]["tau_z"],
                 s["rms_difference_same_id"]["F"], s["rms_difference_other_id"]["F"],
                 s["max_difference"]["F"], s["max_difference"]["tau_x"],
                 s["max_difference"]["tau_y"], s["max_difference"]["tau_z"],
                 s["table"]["size_end"], s["table"]["nlp_solves"]))
        self.assertEqual(s["tick_source"], "npe/status")
        self.assertFalse(s["starts_mid_flight"], "the bag missed the controller's first ticks")
        self.assertGreater(s["ticks"], 0.9 * 200 * 13)
        self.assertGreater(s["table"]["elements_added"], 0, "the replay learnt nothing")
        self.assertGreater(s["recorded_flying_ticks"], 0.9 * 200 * 10)
        # The bag lacks the odometry of a few flying ticks at most (the first ones, when the
        # recorder connected to the simulator after the controller did).
        self.assertGreaterEqual(s["odometry_matched_ticks"], 0.98 * s["recorded_flying_ticks"])
        # The worker is deterministic in a replay: twice the same.
        self.assertEqual(runs[0]["rms_difference"], runs[1]["rms_difference"])
        self.assertEqual(runs[0]["same_id_ticks"], runs[1]["same_id_ticks"])
        self.assertLessEqual(s["rms_difference"]["F"], rospy.get_param("~max_rms_thrust"))
        for axis in ["tau_x", "tau_y", "tau_z"]:
            self.assertLessEqual(s["rms_difference"][axis], rospy.get_param("~max_rms_torque"))
        self.assertGreaterEqual(s["same_id_ticks"],
                                rospy.get_param("~min_same_id_fraction") * s["compared_ticks"])

        script = os.path.join(rospy.get_param("~package_dir"), "scripts", "analyze_bag.py")
        r = subprocess.run(["/usr/bin/python3", script, "--replay", out],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=120)
        text = r.stdout.decode()
        print("ANALYZE_BAG --replay: " + text.strip())
        self.assertEqual(r.returncode, 0, text)
        found = re.search(r"F rms ([0-9.e+-]+) max", text)
        self.assertIsNotNone(found, text)
        self.assertAlmostEqual(float(found.group(1)), s["rms_difference"]["F"],
                               delta=1e-3 * s["rms_difference"]["F"] + 1e-12)
        fig = os.path.join(out, "fig_replay.png")
        self.assertTrue(os.path.isfile(fig) and os.path.getsize(fig) > 5000, fig)

    def check_bad_params(self):
        """npe_controller refuses to start on a misspelt key, a wrong type, a bad range."""
        cases = [("_odometry_timout:=0.2", "unknown parameter ~odometry_timout"),
                 ("_rate:=fast", "parameter ~rate: expected a number [Hz], got a string"),
                 ("_hover_hold_time:=-1.0", "parameter ~hover_hold_time: -1 s is outside >= 0"),
                 ("_odometry_twist_frame:=body",
                  "parameter ~odometry_twist_frame: 'body' is not one of child, world"),
                 ("_diag_rate_warn:=1.5",
                  "parameter ~diag_rate_warn: 1.5 x rate is outside [0, 1]"),
                 ("_diag_rate_error:=0.99",
                  "parameter ~diag_rate_error: 0.99 must not be above ~diag_rate_warn (0.95)")]
        for i, (arg, expected) in enumerate(cases):
            r = subprocess.run(["rosrun", PKG, "npe_controller", "__name:=bad_params_%d" % i, arg],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=60)
            out = r.stdout.decode()
            print("BAD PARAMS %s -> exit %d: %s" % (arg, r.returncode, out.strip()))
            self.assertEqual(r.returncode, 1, out)
            self.assertIn(expected, out)
            fatal = [line for line in out.splitlines() if "FATAL" in line]
            self.assertEqual(len(fatal), 1, out)  # one line


if __name__ == "__main__":
    rostest.rosrun(PKG, "flight_checks", FlightChecks, sys.argv)
