# npe_control controller configuration. Every key is optional (the defaults are the
# values shown); unknown keys are refused with a message naming the key.
# Read by npe::loadSettings() (src/core/settings.cpp) in the nodes and in every tool.

model:
  urdf: quadrotor.urdf     # vehicle URDF (mass, inertia, rotors), relative to this file
  gravity_mps2: 9.81       # [m/s^2] > 0
  horizon: 10              # N, prediction steps [1, 50]
  dt_s: 0.02               # [s] prediction step (0, 0.2]
  rk4_substeps: 1          # RK4 sub-steps per prediction step [1, 20]
  drag_nspm: [0.1, 0.1, 0.1]  # [N s/m] [0, 10] per world axis: linear air drag, v' -= drag v / m.
                           # A vehicle property like the mass (the simulated vehicle has 0.1,
                           # heavy_mismatch 0.15). 0 leaves the drag to the observer, which lags
                           # it: figure8_fast npe rms 0.056 m instead of 0.027 (0.05: 0.038,
                           # 0.2: 0.049)

weights:
  # diag(Q) on [px py pz vx vy vz roll pitch yaw wx wy wz] ([0, 1e6]; units 1/m^2, s^2/m^2,
  # 1/rad^2, s^2/rad^2). Roll, pitch and rates have reference 0.
  q: [10, 10, 10, 1, 1, 1, 1, 1, 1, 0.1, 0.1, 0.1]
  # diag(R) on [F tau_x tau_y tau_z] about hover ([1e-6, 1e6]; 1/N^2, 1/(N m)^2)
  r: [0.1, 10, 10, 10]
  terminal_cost: true      # Pf = DARE(A_hover, B_hover, Q, R) on the last state
                           # (doc/formulation.md "NLP")
  # Cost targets (doc/formulation.md "Cost targets"): the roll/pitch references and the input
  # target are the attitude and input that produce m a_ref - f_disturbance, with a_ref the
  # reference's acceleration (backward difference of its velocities). false: from the
  # disturbance only (figure8_fast rms 0.18-0.20 m for every MPC instead of 0.054-0.064 m).
  reference_feedforward: true
  feedforward_accel_max_mps2: [6.0, 3.0]  # clamp of a_ref: |a_xy|, |a_z| [m/s^2] > 0; keep
                                          # |a_xy| inside g tan(tilt bound) (6.7 at 0.6 rad):
                                          # 0.9 of it leaves a tenth of the tilt to feedback.
                                          # 5.0 cut figure8_fast's peaks (5.8): npe rms 0.034 m

bounds:
  velocity_max_mps: [3.5, 3.5, 1.0]  # |v| per world axis [m/s] > 0
  roll_max_rad: 0.6                  # |roll| [rad] (0, 1.5]
  pitch_max_rad: 0.6                 # |pitch| [rad] (0, 1.5]
  thrust_min_weight: 0.3             # F >= this * m g  [0, 1)
  thrust_max_weight: 2.0             # F <= this * m g  (1, 4 * rotor max thrust / m g]
  torque_max_nm: [0.5, 0.5, 0.1]     # |tau_x|, |tau_y|, |tau_z| [N m] > 0 (yaw: rotor drag
                                     # gives at most kappa * 2 * 6 N = 0.19 N m)

nlp:                       # Gauss-Newton SQP, then NLopt LD_SLSQP where it does not converge
  ftol_rel: 1.0e-12        # relative cost change to stop (> 0); 1e-8 left |Ubar(0)| > 1e-3
  xtol_rel: 1.0e-8
  constraint_tol: 1.0e-8   # tolerance on each state-bound row (> 0)
  max_evaluations: 500     # cost evaluations per solve (>= 1)
  time_limit_s: 0.5        # [s] wall time per solve (> 0)
  accept_max_violation: 1.0e-6  # accept a solution only if its rollout has max g <= this
  accept_max_ubar: 1.0e-3       # ... and the local QP at theta = 0 gives |Ubar|_inf <= this
  sqp_max_iterations: 30   # [0, 100] Gauss-Newton SQP iterations (a local QP each, ~50 us) before
                           # SLSQP, which runs only if the SQP does not converge; 0: SLSQP only.
                           # line_laps NLP mean 5.2 -> 0.4 ms, SLSQP's points on 197 of 200 tests
  sqp_step_ratio: 0.1      # (0, 1]: converged when the QP step |.|_inf <= this * accept_max_ubar
  slsqp_on_infeasible_start: false  # SLSQP also where the SQP's first subproblem has no solution
                           # (the plant past a state bound). It solved 1 of 44 such starts on 4
                           # flights, at ~20 ms each (the NLP's p99: 21 ms on, 1 ms off)
  elastic: true            # where the SQP's first subproblem has no solution, solve the elastic NLP
                           # (the state rows violated at elastic_linear c + elastic_quadratic c^2/2
                           # per row; doc/formulation.md "Elastic rows"); its point flies the
                           # ideal NMPC and makes an element. false: such starts are infeasible.
                           # NMPC rms lateral_steps 0.556 -> 0.553, line_laps 0.0785 -> 0.0737 m
  elastic_linear: 1000.0   # rho [cost per state unit] (> 0): above 99 % of the state rows'
                           # multipliers in the shipped flights' elements (an exact penalty there);
                           # 100 let bounds go that the NLP keeps, 1e4 flew heavy_mismatch worse
  elastic_quadratic: 1.0e4 # [cost per state unit^2] (> 0)

qp:                        # our active-set solver (local QP, intermediate MPC)
  tolerance: 1.0e-9        # feasibility / dual-sign tolerance (0, 1e-3]
  max_iterations: 500      # active-set changes per solve (>= 1)

validity:                  # when a table element may be used (doc/formulation.md "Validity")
  tol_dual: 1.0e-6         # linear test: active multipliers >= -tol_dual
  tol_primal: 1.0e-6       # linear test: inactive slacks >= -tol_primal
  eps: 0.1                 # nonlinear test: |dL/du_i| <= eps * H_ii * (u_max_i - u_min_i); (0, 1]
                           # 0.05 -> 0.1 cut line_laps rms 0.112 -> 0.086 m (fewer intermediate ticks)
  delta: 1.0e-2            # nonlinear test: |lam_j g_j| <= delta [cost units]
  tol_g: 1.0e-3            # nonlinear test: rollout max g <= tol_g [constraint units]
  near_eps: 0.2            # [0, 1], <= eps: off. With no valid element, one that fails only the
                           # stationarity test, by a ratio <= this (rollout feasible,
                           # complementarity <= delta), flies the tick instead of the
                           # intermediate; the NLP is solved there all the same. 0.2: figure8_fast
                           # npe rms 0.0269 -> 0.0268 m, line_laps 0.0802 -> 0.0793
  refine_eps: 0.01         # [0, eps]; while the reference holds still, an element serving with a
                           # stationarity ratio above this makes the idle worker solve the NLP
                           # here (a law at the edge of its region leaves a steady offset); 0: off
  refine_max_speed_mps: 0.2   # [m/s] > 0 ... and only once the vehicle has settled: |v| <= this
  refine_max_rate_radps: 0.4  # [rad/s] > 0 and |omega| <= this. During the approach each tick is
                           # a new point: yaw_turns 53 -> 7 refinements (124 -> 89 NLPs), worst
                           # hold 0.38 -> 0.41 cm (NMPC 0.36)
  newton_step: true        # command = law's input less one Newton step on the NLP's Lagrangian
                           # gradient of the nonlinear test (doc/formulation.md "Newton step")

table:
  max_size: 2000           # elements kept, least recently used evicted [1, 10000]; ~23 kB each
  backfill_misses: false   # a tick missed while the worker was busy (the latest) is solved
                           # when the worker is next idle, unless the element that arrived
                           # covers it. On: 1-8 more NLPs per shipped flight, second flights
                           # no better
  solve_ahead: false       # a miss's NLP is solved at the state predicted for when its
                           # element arrives (the worker's recent delivery time ahead)
  neighbour_regions: true  # a miss is first learnt from the newest element's local QP: the law
                           # of its critical region at the missed theta (no NLP), kept if both
                           # validity tests pass there. takeoff_land NLPs 45 -> 1, line_laps
                           # 172 -> 95 (+ 84 such elements), rms 0.0783 -> 0.0788 m
  successor_links: 2       # [0, 4] per element: the elements that took over when it last failed
                           # are tested first when it fails again (0: LRU order only). Laps hand
                           # over as before: figure8_fast control-step p99 39-42 -> 22-24 us

intermediate:              # soft-constrained linear MPC about hover (paper eqs. 12-13)
  horizon: 10              # Nt [1, model.horizon]. 10 = N: with our QP the intermediate costs what
                           # the LMPC baseline does; Nt = 5 flew worse (lateral_steps 0.634 vs 0.588 m)
  slack_quadratic: 1.0e4   # P in 1/2 c'Pc (> 0)
  slack_linear: 100.0      # rho in rho 1'c, makes the penalty exact (>= 0)
  thrust_tilt_compensation: true  # command thrust / (cos roll cos pitch) of the measured
                           # attitude: the model about hover has no tilt in its thrust.
                           # Also the LMPC baseline's (lateral_steps lmpc 0.593 -> 0.579 m)
  local_qp: true           # misses fly the newest element's local QP at the tick's theta with soft
                           # state rows (doc/formulation.md "Local intermediate"); this linear MPC
                           # only before the first element, where that QP fails or where its plan
                           # is the better one (judged at the start of each run of misses). false:
                           # this MPC always (NPE / NMPC on the step flights 1.03-1.09 against
                           # 1.00-1.01; doc/measurements.md, session 19)

pd:                        # cascaded PD baseline (not used by NPE)
  kp_position: [4.0, 4.0, 6.0]        # [1/s^2] > 0: commanded acceleration per m of error
  kd_position: [3.0, 3.0, 4.0]        # [1/s] >= 0: per m/s of velocity error
  kp_attitude: [150.0, 150.0, 40.0]   # [1/s^2] > 0: angular acceleration per rad (roll, pitch, yaw)
  kd_attitude: [25.0, 25.0, 12.0]     # [1/s] >= 0: per rad/s of body rate
  max_tilt_rad: 0.6                   # (0, 1.5] limit on the commanded roll/pitch

observer:                  # disturbance observer of the external force and torque (not in the
                           # table signature: its gains do not change the learned laws)
  enabled: true            # false: the estimate stays 0, the controllers predict without it
  force_bandwidth_radps: 2.5       # [rad/s] (0, 50]; critically damped, a step settles (2 %)
                                   # in ~5.8 / this s; faster follows gusts, passes more noise
  torque_bandwidth_radps: 5.0      # [rad/s] (0, 50]; body rates are cleaner than velocity
  force_max_n: [3.0, 3.0, 5.0]     # |f_i| [N] > 0, world axes: clamp with anti-windup, so a
                                   # fault cannot make the MPC fight a large phantom force
  torque_max_nm: [0.1, 0.1, 0.05]  # |tau_i| [N m] > 0, body axes: clamp, well inside the
                                   # torque bounds so that control authority remains
  max_gap_s: 0.05          # [s] (0, 1]: a longer gap between updates re-initialises the
                           # observer (a prediction across it is meaningless); estimate kept
  thrust_effectiveness_bandwidth_radps: 0.5  # [rad/s] [0, 5]: the vertical force estimate
                           # moves into the thrust effectiveness s (achieved / commanded
                           # thrust: a heavier vehicle, weaker motors) at this rate, and the
                           # command's thrust is divided by s; 0: s stays 1. A constant force
                           # lags a mass error (it grows with every thrust change):
                           # lissajous (5 % heavier) npe rms after t = 8 s 0.024 -> 0.005 m
  thrust_effectiveness_range: [0.5, 1.5]     # [min, max] of s, 0 < min <= 1 <= max <= 2
