#include "npe_control/core/mpc_problem.h"

#include "npe_control/core/riccati.h"

#include <algorithm>
#include <cmath>

namespace npe {

MpcProblem::MpcProblem(const NpeSettings& s, int horizon)
    : settings_(s),
      model_(s.vehicle, s.model.gravity_mps2, s.model.dt_s, s.model.rk4_substeps,
             s.model.drag_nspm),
      horizon_(horizon) {
  const BoundSettings& b = s.bounds;
  for (int i = 0; i < 3; ++i) {
    rows_.push_back({kVx + i, 1.0, b.velocity_max_mps[i]});
    rows_.push_back({kVx + i, -1.0, b.velocity_max_mps[i]});
  }
  rows_.push_back({kRoll, 1.0, b.roll_max_rad});
  rows_.push_back({kRoll, -1.0, b.roll_max_rad});
  rows_.push_back({kPitch, 1.0, b.pitch_max_rad});
  rows_.push_back({kPitch, -1.0, b.pitch_max_rad});

  Q_ = s.weights.q.asDiagonal();
  r_ = s.weights.r;
  const double weight = model_.mass() * model_.gravity();
  u_hover_ = model_.hoverInput();
  u_min_ << b.thrust_min_weight * weight, -b.torque_max_nm;
  u_max_ << b.thrust_max_weight * weight, b.torque_max_nm;
  U_min_ = u_min_.replicate(horizon_, 1);
  U_max_ = u_max_.replicate(horizon_, 1);
  U_hover_ = u_hover_.replicate(horizon_, 1);

  Pf_.setZero();
  if (s.weights.terminal_cost) {
    Vector12 x_next;
    Matrix12 A;
    Matrix12x4 B;
    model_.stepJacobians(Vector12::Zero(), u_hover_, x_next, A, B);
    Pf_ = solveDare(A, B, Q_, r_.asDiagonal().toDenseMatrix());
  }
  QN_ = Q_ + Pf_;
}

namespace {

// T v: the position and velocity parts of v turned into the frame yawed by the yaw whose
// cosine and sine are c, s (Rz(yaw)' per part). With `derivative`, dT/dyaw v = J T v (J (a, b)
// = (b, -a) per part, zero elsewhere: T turns nothing else).
Vector12 toYawFrame(const Vector12& v, double c, double s, bool derivative = false) {
  Vector12 t = derivative ? Vector12::Zero() : v;
  for (const int i : {kPx, kVx}) {
    const double a = c * v[i] + s * v[i + 1], b = -s * v[i] + c * v[i + 1];
    t[i] = derivative ? b : a;
    t[i + 1] = derivative ? -a : b;
  }
  return t;
}

// T' v, the inverse; with `derivative`, dT'/dyaw v = T' J' v (J' (a, b) = (-b, a)).
Vector12 fromYawFrame(const Vector12& v, double c, double s, bool derivative = false) {
  Vector12 t = derivative ? Vector12::Zero() : v;
  for (const int i : {kPx, kVx}) {
    const double a = derivative ? -v[i + 1] : v[i], b = derivative ? v[i] : v[i + 1];
    t[i] = c * a - s * b;
    t[i + 1] = s * a + c * b;
  }
  return t;
}

}  // namespace

Matrix12 MpcProblem::terminalWeight(double yaw_n) const {
  const double c = std::cos(yaw_n), s = std::sin(yaw_n);
  Matrix12 w;
  for (int j = 0; j < kNx; ++j) w.col(j) = terminalWeightTimes(Vector12::Unit(j), c, s);
  return w;
}

Vector12 MpcProblem::terminalWeightTimes(const Vector12& e, double c, double s) const {
  return qDiag().cwiseProduct(e) + fromYawFrame(Pf_ * toYawFrame(e, c, s), c, s);
}

Vector12 MpcProblem::terminalWeightYawDerivativeTimes(const Vector12& e, double c, double s) const {
  // d/dyaw (T' Pf T) e = T' J' Pf T e + T' Pf J T e.
  const Vector12 te = toYawFrame(e, c, s);
  return fromYawFrame(Pf_ * te, c, s, true) + fromYawFrame(Pf_ * toYawFrame(e, c, s, true), c, s);
}

void MpcProblem::accelSteps(int k, int& lo, int& hi) const {
  if (!settings_.weights.reference_feedforward || horizon_ < 2) {
    lo = hi = k;
    return;
  }
  // Backward: u[k-1] acts over [t_{k-1}, t_k], where the reference moves from v_{k-1} to v_k.
  // Step 1 would need the reference at t, which is not among r1..rN: it takes a_2. So the
  // velocity of step j enters the targets of steps j and j + 1 (and step 2's that of step 1)
  // only, which bounds the rows of the law's right-hand sides (local_law.cpp).
  hi = std::max(k, 2);
  lo = hi - 1;
}

namespace {

// atan2(y, x), given a0 = atan2(y0, x0) of a direction within 0.03 rad of (x0, y0): a0 plus
// the series of atan t, t = tan of the angle between them, to t^9 (the first omitted term
// t^11 / 11 < 2e-18), in place of the library call; else the library's atan2.
double atan2Near(double y, double x, double a0, double y0, double x0) {
  const double dot = x * x0 + y * y0, cross = y * x0 - x * y0;
  if (dot > 0.0 && std::fabs(cross) <= 0.03 * dot) {
    const double t = cross / dot, t2 = t * t, t4 = t2 * t2;
    return a0 + t * ((1.0 - t2 / 3.0) + t4 * ((1.0 / 5.0 - t2 / 7.0) + t4 / 9.0));
  }
  return std::atan2(y, x);
}

}  // namespace

StepTarget MpcProblem::stepTarget(const Eigen::Ref<const Eigen::VectorXd>& refs, int k,
                                  const Vector6& d, StepTargetJacobian* jac,
                                  const StepTarget* near) const {
  StepTarget t;
  int lo, hi;
  accelSteps(k, lo, hi);
  // a_k, clamped to what the vehicle can follow: a reference whose velocity jumps (a step in
  // speed, a corner) would otherwise ask for a tilt far past the bounds for one step.
  Eigen::Matrix3d da = Eigen::Matrix3d::Zero();  // d a_k / d v_hi
  if (hi > lo) {
    const double inv_dt = 1.0 / settings_.model.dt_s;
    t.accel =
        (refs.segment<3>(kNx * (hi - 1) + kVx) - refs.segment<3>(kNx * (lo - 1) + kVx)) * inv_dt;
    const Eigen::Vector2d& amax = settings_.weights.feedforward_accel_max_mps2;
    const double ah = t.accel.head<2>().norm();
    if (ah > amax[0]) {
      const Eigen::Vector2d dir = t.accel.head<2>() / ah;
      t.accel.head<2>() = amax[0] * dir;
      da.topLeftCorner<2, 2>() =
          (amax[0] / ah) * (Eigen::Matrix2d::Identity() - dir * dir.transpose()) * inv_dt;
    } else {
      da.topLeftCorner<2, 2>() = Eigen::Matrix2d::Identity() * inv_dt;
    }
    if (std::fabs(t.accel[2]) > amax[1])
      t.accel[2] = std::copysign(amax[1], t.accel[2]);
    else
      da(2, 2) = inv_dt;
  }
  // Force to produce (world), against d and the drag at the step's reference velocity, then
  // expressed in the frame yawed by the reference yaw: F' = Rz(yaw)' (f + m g e3) = (X, Y, Z). The
  // thrust axis of ZYX angles (roll, pitch) in that frame is (cos r sin p, -sin r, cos r cos p), so
  // pitch = atan2(X, Z), roll = atan2(-Y, sqrt(X^2 + Z^2)), thrust = |F'|.
  const double m = model_.mass(), w = m * model_.gravity();
  const Eigen::Vector3d& drag = model_.drag();
  const Eigen::Vector3d f =
      m * t.accel - d.head<3>() + drag.cwiseProduct(refs.segment<3>(kNx * (k - 1) + kVx));
  const double yaw = refs[kNx * (k - 1) + kYaw];
  const double c = std::cos(yaw), s = std::sin(yaw);
  const double X = c * f[0] + s * f[1], Y = -s * f[0] + c * f[1];
  // A force that would lift the vehicle past free fall saturates the target instead of
  // flipping it: the vertical part is kept >= 0.1 m g.
  const bool lift_clamped = w + f[2] < 0.1 * w;
  const double Z = lift_clamped ? 0.1 * w : w + f[2];
  const double rho2 = X * X + Z * Z, rho = std::sqrt(rho2), f2 = rho2 + Y * Y;
  if (near) {
    t.pitch = atan2Near(X, Z, near->pitch, near->x, near->lift);
    t.roll = atan2Near(-Y, rho, near->roll, -near->y, near->xz);
  } else {
    t.pitch = std::atan2(X, Z);
    t.roll = std::atan2(-Y, rho);
  }
  t.thrust = std::sqrt(f2);
  t.lift = Z;
  t.x = X;
  t.y = Y;
  t.xz = rho;
  if (jac) {
    jac->lo = lo;
    jac->hi = hi;
    // Rows (roll, pitch, thrust), columns (X, Y, Z).
    Eigen::Matrix3d jo;
    jo << Y * X / (rho * f2), -rho / f2, Y * Z / (rho * f2),  //
        Z / rho2, 0.0, -X / rho2,                             //
        X / t.thrust, Y / t.thrust, Z / t.thrust;
    Eigen::Matrix3d jf;  // d (X, Y, Z) / d f
    jf << c, s, 0.0, -s, c, 0.0, 0.0, 0.0, lift_clamped ? 0.0 : 1.0;
    const Eigen::Matrix3d jof = jo * jf;
    jac->dv = m * jof * da;
    jac->dv_own = jof * drag.asDiagonal();
    jac->dyaw = jo * Eigen::Vector3d(Y, -X, 0.0);
    jac->dd.setZero();
    jac->dd.leftCols<3>() = -jof;
  }
  return t;
}

namespace {

// Step k's reference state (the reference with the target's roll and pitch) and input target.
void targetsOf(const StepTarget& t, const Eigen::Ref<const Eigen::VectorXd>& refs, int k,
               const Vector6& d, Vector12& r, Vector4& u) {
  r = refs.segment<kNx>(kNx * (k - 1));
  r[kRoll] += t.roll;
  r[kPitch] += t.pitch;
  u << t.thrust, -d.tail<3>();
}

}  // namespace

void MpcProblem::targets(const Eigen::Ref<const Eigen::VectorXd>& refs, int k, const Vector6& d,
                         Vector12& r, Vector4& u) const {
  targetsOf(stepTarget(refs, k, d), refs, k, d, r, u);
}

void MpcProblem::horizonTargets(const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d,
                                Eigen::Ref<Eigen::VectorXd> X,
                                Eigen::Ref<Eigen::VectorXd> U) const {
  // Step k's target reads the velocities of steps lo, hi (accelSteps) and k and the yaw of
  // step k: where these equal the previous step's (a reference at constant velocity and
  // yaw, a hold), its target is the previous one, without the trigonometry.
  auto v = [&refs](int step) { return refs.segment<3>(kNx * (step - 1) + kVx); };
  auto yaw = [&refs](int step) { return refs[kNx * (step - 1) + kYaw]; };
  StepTarget t;
  Vector12 r;
  Vector4 u;
  int lo_prev = 0, hi_prev = 0;
  for (int k = 1; k <= horizon_; ++k) {
    int lo, hi;
    accelSteps(k, lo, hi);
    const bool same = k > 1 && v(lo) == v(lo_prev) && v(hi) == v(hi_prev) && v(k) == v(k - 1) &&
                      yaw(k) == yaw(k - 1);
    if (!same) t = stepTarget(refs, k, d, nullptr, k > 1 ? &t : nullptr);
    lo_prev = lo;
    hi_prev = hi;
    targetsOf(t, refs, k, d, r, u);
    X.segment<kNx>(kNx * (k - 1)) = r;
    U.segment<kNu>(kNu * (k - 1)) = u;
  }
}

Vector12 MpcProblem::reference(const Eigen::Ref<const Eigen::VectorXd>& refs, int k,
                               const Vector6& d) const {
  Vector12 r;
  Vector4 u;
  targets(refs, k, d, r, u);
  return r;
}

Vector4 MpcProblem::inputTarget(const Eigen::Ref<const Eigen::VectorXd>& refs, int k,
                                const Vector6& d) const {
  Vector12 r;
  Vector4 u;
  targets(refs, k, d, r, u);
  return u;
}

Vector12 MpcProblem::stateError(const Vector12& x, const Eigen::Ref<const Vector12>& r) {
  Vector12 e = x - r;
  e[kYaw] = wrapAngle(e[kYaw]);
  return e;
}

double MpcProblem::cost(const std::vector<Vector12, Eigen::aligned_allocator<Vector12>>& x,
                        const Eigen::Ref<const Eigen::VectorXd>& refs,
                        const Eigen::Ref<const Eigen::VectorXd>& U, const Vector6& d) const {
  double j = 0.0;
  Vector12 r;
  Vector4 u_target;
  const double yaw_n = terminalYaw(refs), c = std::cos(yaw_n), s = std::sin(yaw_n);
  for (int k = 0; k < horizon_; ++k) {
    targets(refs, k + 1, d, r, u_target);
    const Vector12 e = stateError(x[k + 1], r);
    const Vector4 du = U.segment<kNu>(kNu * k) - u_target;
    const Vector12 we = k + 1 < horizon_ ? Vector12(Q_ * e) : terminalWeightTimes(e, c, s);
    j += 0.5 * e.dot(we) + 0.5 * du.dot(r_.cwiseProduct(du));
  }
  return j;
}

double MpcProblem::elasticPenalty(const Eigen::Ref<const Eigen::VectorXd>& g) const {
  const double rho = settings_.nlp.elastic_linear, eps = settings_.nlp.elastic_quadratic;
  double p = 0.0;
  for (int i = 0; i < g.size(); ++i)
    if (g[i] > 0.0) p += g[i] * (rho + 0.5 * eps * g[i]);
  return p;
}

void MpcProblem::stateConstraints(
    const std::vector<Vector12, Eigen::aligned_allocator<Vector12>>& x,
    Eigen::Ref<Eigen::VectorXd> g) const {
  const int per = rowsPerStep();
  for (int k = 0; k < horizon_; ++k)
    for (int i = 0; i < per; ++i)
      g[k * per + i] = rows_[i].sign * x[k + 1][rows_[i].index] - rows_[i].bound;
}

Eigen::VectorXd MpcProblem::constantReference(const Eigen::Vector3d& p, double yaw) const {
  Eigen::VectorXd refs = Eigen::VectorXd::Zero(kNx * horizon_);
  for (int k = 0; k < horizon_; ++k) {
    refs.segment<3>(kNx * k + kPx) = p;
    refs[kNx * k + kYaw] = yaw;
  }
  return refs;
}

}  // namespace npe
