#!/usr/bin/python3
"""rostest node of npe_control: checks on the real nodes, one scenario per .test file.

Private parameter ~check selects the test case:
  hover          setpoint 1 m; after takeoff the vehicle holds position within ~tolerance for 5 s
  rate_analysis  command/wrench >= ~min_rate Hz over 10 s while the worker solves; then
                 analyze_bag.py on the bag the .test records writes its table and PNGs
  learn          setpoint 1.5 m then 0: the table grows, the vehicle reaches 1.5 m and lands;
                 npe/save_table writes ~table (for takeoff_land_reuse.test)
  reuse          the same flight with table_in = ~table: no intermediate-controller ticks
  bad_input      no simulator: this node publishes odometry itself (good, non-finite,
                 stale-stamped, then none): every command is finite, the safe commands are
                 hover thrust / zero thrust, and the controller logs why
"""
import math
import os
import subprocess
import sys
import threading
import time
import unittest

import rospy
import rostest
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Log
from std_srvs.srv import Trigger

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

    def check_bad_input(self):
        pub = rospy.Publisher("odometry", Odometry, queue_size=10, tcp_nodelay=True)
        hover = rospy.get_param("~hover_thrust")
        hold = rospy.get_param("~hover_hold_time")

        def odom(value=None, age=0.0):
            m = Odometry()
            m.header.stamp = rospy.Time.now() - rospy.Duration(age)
            m.header.frame_id = "world"
            m.pose.pose.position.z = 1.0 if value is None else value
            m.pose.pose.orientation.w = 1.0
            pub.publish(m)

        def phase(seconds, **kw):
            with self.rec.lock:
                self.rec.wrenches = []
            end = time.time() + seconds
            while time.time() < end:
                if kw.get("publish", True):
                    odom(kw.get("value"), kw.get("age", 0.0))
                time.sleep(0.005)
            with self.rec.lock:
                return list(self.rec.wrenches)

        def finite(w):
            return all(math.isfinite(x[2]) and all(math.isfinite(t) for t in x[3]) for x in w)

        time.sleep(1.0)  # connections
        w = phase(2.0)
        self.assertTrue(len(w) > 100 and finite(w))
        self.assertEqual(self.rec.latest().mode, ControllerStatus.MODE_CONTROL)

        w = phase(1.0, value=float("nan"))
        self.assertTrue(len(w) > 100 and finite(w), "non-finite command from NaN odometry")
        late = w[len(w) // 2:]
        self.assertTrue(all(abs(x[2] - hover) < 1e-6 and x[3] == (0.0, 0.0, 0.0) for x in late),
                        "NaN odometry: not hover thrust with zero moments")
        self.assertEqual(self.rec.latest().mode, ControllerStatus.MODE_STALE_HOVER)

        phase(0.5)  # recover
        self.assertEqual(self.rec.latest().mode, ControllerStatus.MODE_CONTROL)
        w = phase(1.0, age=1.0)  # stamped 1 s ago: stale
        self.assertTrue(finite(w))
        self.assertEqual(self.rec.latest().mode, ControllerStatus.MODE_STALE_HOVER)

        w = phase(hold + 1.5, publish=False)  # no odometry at all
        self.assertTrue(len(w) > 100 and finite(w))
        self.assertTrue(all(x[2] == 0.0 for x in w[-50:]), "no zero thrust after hover_hold_time")
        self.assertEqual(self.rec.latest().mode, ControllerStatus.MODE_STALE_ZERO)
        time.sleep(1.0)
        with self.rec.lock:
            logs = list(self.rec.logs)
        text = "\n".join(logs)
        print("CONTROLLER LOG:\n" + text)
        self.assertIn("non-finite", text)
        self.assertIn("stale", text)
        self.assertIn("zero thrust", text)
        self.assertGreater(self.rec.latest().bad_odometry, 0)


if __name__ == "__main__":
    rostest.rosrun(PKG, "flight_checks", FlightChecks, sys.argv)
