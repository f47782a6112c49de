#include "npe_control/core/model.h"

#include <Eigen/Dense>

#include <cmath>
#include <stdexcept>

namespace npe {

double wrapAngle(double a) {
  if (a > -M_PI && a <= M_PI) return a;  // exact for angles already in range
  a = std::fmod(a + M_PI, 2.0 * M_PI);
  if (a <= 0.0) a += 2.0 * M_PI;
  return a - M_PI;
}

Eigen::Matrix3d rotationFromEuler(double roll, double pitch, double yaw) {
  const double cr = std::cos(roll), sr = std::sin(roll);
  const double cp = std::cos(pitch), sp = std::sin(pitch);
  const double cy = std::cos(yaw), sy = std::sin(yaw);
  Eigen::Matrix3d r;
  r << cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,  //
      sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,   //
      -sp, cp * sr, cp * cr;
  return r;
}

QuadrotorModel::QuadrotorModel(double mass_kg, const Eigen::Matrix3d& inertia, double gravity_mps2,
                               double dt_s, int substeps, const Eigen::Vector3d& drag_nspm)
    : mass_(mass_kg),
      gravity_(gravity_mps2),
      dt_(dt_s),
      substeps_(substeps),
      inertia_(inertia),
      drag_(drag_nspm) {
  if (!(mass_kg > 0.0)) throw std::invalid_argument("QuadrotorModel: mass must be > 0");
  if (!(dt_s > 0.0)) throw std::invalid_argument("QuadrotorModel: dt must be > 0");
  if (substeps < 1) throw std::invalid_argument("QuadrotorModel: substeps must be >= 1");
  if (!(drag_.array() >= 0.0).all() || !drag_.allFinite())
    throw std::invalid_argument("QuadrotorModel: drag must be finite and >= 0");
  drag_over_mass_ = drag_ / mass_;
  inv_mass_ = 1.0 / mass_;
  inertia_inv_ = inertia_.inverse();
  if (!inertia_inv_.allFinite()) throw std::invalid_argument("QuadrotorModel: singular inertia");
  // A URDF's principal-axes inertia: the products with J and J^-1 are entry-wise, the same
  // numbers (the off-diagonal terms are exact zeros) for a third of the rates' arithmetic.
  diagonal_inertia_ = inertia_ == Eigen::Matrix3d(inertia_.diagonal().asDiagonal()) &&
                      inertia_inv_ == Eigen::Matrix3d(inertia_inv_.diagonal().asDiagonal());
  inertia_diag_ = inertia_.diagonal();
  inertia_inv_diag_ = inertia_inv_.diagonal();
  // The step's response to a unit force from p = v = 0: the RK4 stages of p' = v,
  // v' = (1 - c v) / m, the force's path through step() (the attitude stages do not see it).
  const double h = dt_ / substeps_;
  for (int i = 0; i < 3; ++i) {
    const double lambda = -drag_[i] / mass_, b = 1.0 / mass_;
    double p = 0.0, v = 0.0;
    for (int s = 0; s < substeps_; ++s) {
      const double v1 = lambda * v + b, p1 = v;
      const double v2 = lambda * (v + 0.5 * h * v1) + b, p2 = v + 0.5 * h * v1;
      const double v3 = lambda * (v + 0.5 * h * v2) + b, p3 = v + 0.5 * h * v2;
      const double v4 = lambda * (v + h * v3) + b, p4 = v + h * v3;
      p += (h / 6.0) * (p1 + 2.0 * p2 + 2.0 * p3 + p4);
      v += (h / 6.0) * (v1 + 2.0 * v2 + 2.0 * v3 + v4);
    }
    bd_p_[i] = p;
    bd_v_[i] = v;
  }
}

QuadrotorModel::QuadrotorModel(const VehicleParams& v, double gravity_mps2, double dt_s,
                               int substeps, const Eigen::Vector3d& drag_nspm)
    : QuadrotorModel(v.mass_kg, v.inertia_kgm2, gravity_mps2, dt_s, substeps, drag_nspm) {}

Vector4 QuadrotorModel::hoverInput() const { return Vector4(mass_ * gravity_, 0.0, 0.0, 0.0); }

void QuadrotorModel::stage(const Vector12& z, RkStage& st) const {
  // The angles in locals: read through z after a store to st, the compiler could not pair
  // each sin with its cos into one sincos call (same results, half the calls).
  const double roll = z[kRoll], pitch = z[kPitch], yaw = z[kYaw];
  st.z = z;
  st.cr = std::cos(roll);
  st.sr = std::sin(roll);
  st.cp = std::cos(pitch);
  st.sp = std::sin(pitch);
  st.cy = std::cos(yaw);
  st.sy = std::sin(yaw);
  st.tp = st.sp / st.cp;
  st.sec = 1.0 / st.cp;
}

namespace {

// sin(a + delta) and cos(a + delta) from s0 = sin a, c0 = cos a: the angle sums with the
// Taylor series of sin delta and cos delta, cheaper than a libm sincos. The series stop where
// the first omitted terms are below 3e-18 (so the result is within a few ulp of libm's):
// at delta^9 / 9! and delta^10 / 10! for |delta| <= 0.03 rad (the rates of most flight),
// at delta^13 / 13! and delta^14 / 14! for |delta| <= 0.25 rad. A larger delta (a rotation
// faster than 12 rad/s over a 0.02 s step) takes the library call.
inline void sinCosNear(double a, double delta, double s0, double c0, double& s, double& c) {
  // Estrin's scheme (pairs of terms, then pairs of pairs): half Horner's chain of dependent
  // operations, which bounds this function's time. Coefficients 1/n! with sign.
  constexpr double s3 = -1.0 / 6, s5 = 1.0 / 120, s7 = -1.0 / 5040, s9 = 1.0 / 362880,
                   s11 = -1.0 / 39916800;
  constexpr double c2 = -1.0 / 2, c4 = 1.0 / 24, c6 = -1.0 / 720, c8 = 1.0 / 40320,
                   c10 = -1.0 / 3628800, c12 = 1.0 / 479001600;
  const double d2 = delta * delta, d4 = d2 * d2;
  double sd, cd_minus_1;
  if (std::fabs(delta) <= 0.03) {
    sd = delta * ((1.0 + s3 * d2) + d4 * (s5 + s7 * d2));
    cd_minus_1 = d2 * ((c2 + c4 * d2) + d4 * (c6 + c8 * d2));
  } else if (std::fabs(delta) <= 0.25) {
    const double d8 = d4 * d4;
    sd = delta * (((1.0 + s3 * d2) + d4 * (s5 + s7 * d2)) + d8 * (s9 + s11 * d2));
    cd_minus_1 = d2 * (((c2 + c4 * d2) + d4 * (c6 + c8 * d2)) + d8 * (c10 + c12 * d2));
  } else {
    s = std::sin(a + delta);
    c = std::cos(a + delta);
    return;
  }
  s = s0 + (s0 * cd_minus_1 + c0 * sd);
  c = c0 + (c0 * cd_minus_1 - s0 * sd);
}

}  // namespace

void QuadrotorModel::stageFrom(const Vector12& z, const RkStage& base, RkStage& st) const {
  st.z = z;
  sinCosNear(base.z[kRoll], z[kRoll] - base.z[kRoll], base.sr, base.cr, st.sr, st.cr);
  sinCosNear(base.z[kPitch], z[kPitch] - base.z[kPitch], base.sp, base.cp, st.sp, st.cp);
  sinCosNear(base.z[kYaw], z[kYaw] - base.z[kYaw], base.sy, base.cy, st.sy, st.cy);
  st.tp = st.sp / st.cp;
  st.sec = 1.0 / st.cp;
}

void QuadrotorModel::stageNear(const Vector12& k, double c, const RkStage& base,
                               RkStage& st) const {
  stageFrom(base.z + c * k, base, st);
}

Vector12 QuadrotorModel::derivative(const Vector12& x, const Vector4& u, const Vector6& d) const {
  RkStage st;
  stage(x, st);
  return derivative(st, u, d);
}

Vector12 QuadrotorModel::derivative(const RkStage& st, const Vector4& u, const Vector6& d) const {
  const double cr = st.cr, sr = st.sr, cp = st.cp, sp = st.sp, cy = st.cy, sy = st.sy;
  const double tp = st.tp;
  const Eigen::Vector3d w = st.z.segment<3>(kWx);
  Vector12 f;
  f.segment<3>(kPx) = st.z.segment<3>(kVx);
  const double a = u[0] * inv_mass_;
  const Eigen::Vector3d v = st.z.segment<3>(kVx);
  f[kVx] = a * (cy * sp * cr + sy * sr) + (d[0] - drag_[0] * v[0]) * inv_mass_;
  f[kVy] = a * (sy * sp * cr - cy * sr) + (d[1] - drag_[1] * v[1]) * inv_mass_;
  f[kVz] = a * cp * cr - gravity_ + (d[2] - drag_[2] * v[2]) * inv_mass_;
  f[kRoll] = w[0] + sr * tp * w[1] + cr * tp * w[2];
  f[kPitch] = cr * w[1] - sr * w[2];
  f[kYaw] = (sr * w[1] + cr * w[2]) / cp;
  if (diagonal_inertia_)
    f.segment<3>(kWx) = inertia_inv_diag_.cwiseProduct(u.tail<3>() + d.tail<3>() -
                                                       w.cross(inertia_diag_.cwiseProduct(w)));
  else
    f.segment<3>(kWx) = inertia_inv_ * (u.tail<3>() + d.tail<3>() - w.cross(inertia_ * w));
  return f;
}

void QuadrotorModel::derivativeAdjoint(const RkStage& st, const Vector4& u, const Vector12& lam,
                                       double c, Vector12& xb, Vector12* g, Vector4& ub) const {
  // The rows of derivativeJacobians' fx, fu, applied transposed to lam entry by entry; each
  // entry z_i of fx' lam goes to xb_i and c z_i to g_i as a scalar, as lam's entries are read:
  // a 2-entry load straddling two just-made scalar stores would wait for both (no store
  // forwarding), as it did when z was handed back to the caller as a vector.
  const double cr = st.cr, sr = st.sr, cp = st.cp, sp = st.sp, cy = st.cy, sy = st.sy;
  const double tp = st.tp, sec = st.sec, sec2 = sec * sec;
  const double w0 = st.z[kWx], w1 = st.z[kWy], w2 = st.z[kWz];
  const double a = u[0] * inv_mass_;
  const double lvx = lam[kVx], lvy = lam[kVy], lvz = lam[kVz];
  const double lr = lam[kRoll], lp = lam[kPitch], ly = lam[kYaw];
  auto put = [&](int i, double z) {
    xb[i] += z;
    if (g) (*g)[i] += c * z;
  };
  // p' = v (z = 0 for the positions) and the drag of v'.
  put(kVx, lam[kPx] - drag_over_mass_[0] * lvx);
  put(kVy, lam[kPy] - drag_over_mass_[1] * lvy);
  put(kVz, lam[kPz] - drag_over_mass_[2] * lvz);
  // v' = a R e3, R e3 = (cy sp cr + sy sr, sy sp cr - cy sr, cp cr): lam_v' times its
  // attitude columns and its thrust column, through lam_v turned by the yaw (fw, sd), in
  // 16 products instead of the 4 dot products' 40.
  const double fw = cy * lvx + sy * lvy, sd = sy * lvx - cy * lvy;
  const double up = sp * fw + cp * lvz;  // with cr: the thrust column's; with -sr: roll's
  // xi' = S(xi) w: fx(roll, roll) = c1 tp, fx(roll, pitch) = s1 sec^2, fx(pitch, roll) = -s1,
  // fx(yaw, roll) = c1 sec, fx(yaw, pitch) = s1 sec tp.
  const double s1 = sr * w1 + cr * w2, c1 = cr * w1 - sr * w2;
  put(kRoll, a * (cr * sd - sr * up) + c1 * tp * lr - s1 * lp + c1 * sec * ly);
  put(kPitch, a * (cr * (cp * fw - sp * lvz)) + s1 * sec2 * lr + s1 * sec * tp * ly);
  put(kYaw, a * (sr * fw - sp * cr * sd));
  // w' = J^-1 (tau - w x Jw): with mu = J^-T lam_w, (d w'/dw)' lam_w = J (w x mu) - (J w) x mu.
  Eigen::Vector3d zw, mu;
  if (diagonal_inertia_) {
    const Eigen::Vector3d& j = inertia_diag_;
    mu << inertia_inv_diag_[0] * lam[kWx], inertia_inv_diag_[1] * lam[kWy],
        inertia_inv_diag_[2] * lam[kWz];
    zw[0] = j[0] * (w1 * mu[2] - w2 * mu[1]) - (j[1] * w1 * mu[2] - j[2] * w2 * mu[1]);
    zw[1] = j[1] * (w2 * mu[0] - w0 * mu[2]) - (j[2] * w2 * mu[0] - j[0] * w0 * mu[2]);
    zw[2] = j[2] * (w0 * mu[1] - w1 * mu[0]) - (j[0] * w0 * mu[1] - j[1] * w1 * mu[0]);
  } else {
    const Eigen::Vector3d w(w0, w1, w2);
    mu = inertia_inv_.transpose() * lam.segment<3>(kWx);
    zw = inertia_ * w.cross(mu) - (inertia_ * w).cross(mu);
  }
  put(kWx, zw[0] + lr);
  put(kWy, zw[1] + (sr * tp * lr + cr * lp + sr * sec * ly));
  put(kWz, zw[2] + (cr * tp * lr - sr * lp + cr * sec * ly));
  ub[0] += (cr * up + sr * sd) * inv_mass_;
  ub[1] += mu[0];
  ub[2] += mu[1];
  ub[3] += mu[2];
}

void QuadrotorModel::derivativeJacobians(const Vector12& x, const Vector4& u, Vector12& f,
                                         Matrix12& fx, Matrix12x4& fu, const Vector6& d) const {
  const double cr = std::cos(x[kRoll]), sr = std::sin(x[kRoll]);
  const double cp = std::cos(x[kPitch]), sp = std::sin(x[kPitch]);
  const double cy = std::cos(x[kYaw]), sy = std::sin(x[kYaw]);
  const double tp = sp / cp, sec = 1.0 / cp, sec2 = sec * sec;
  const Eigen::Vector3d w = x.segment<3>(kWx);
  const Eigen::Vector3d jw = inertia_ * w;
  const double a = u[0] / mass_;
  // Third column of R(xi) and its partial derivatives.
  const Eigen::Vector3d re3(cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr);
  const Eigen::Vector3d dre3_droll(-cy * sp * sr + sy * cr, -sy * sp * sr - cy * cr, -cp * sr);
  const Eigen::Vector3d dre3_dpitch(cy * cp * cr, sy * cp * cr, -sp * cr);
  const Eigen::Vector3d dre3_dyaw(-sy * sp * cr + cy * sr, cy * sp * cr + sy * sr, 0.0);

  f.segment<3>(kPx) = x.segment<3>(kVx);
  f.segment<3>(kVx) = a * re3 + (d.head<3>() - drag_.cwiseProduct(x.segment<3>(kVx))) / mass_;
  f[kVz] -= gravity_;
  f[kRoll] = w[0] + sr * tp * w[1] + cr * tp * w[2];
  f[kPitch] = cr * w[1] - sr * w[2];
  f[kYaw] = (sr * w[1] + cr * w[2]) * sec;
  f.segment<3>(kWx) = inertia_inv_ * (u.tail<3>() + d.tail<3>() - w.cross(jw));

  fx.setZero();
  fu.setZero();
  fx.block<3, 3>(kPx, kVx).setIdentity();
  fx.block<3, 3>(kVx, kVx).diagonal() = -drag_ / mass_;
  fx.block<3, 1>(kVx, kRoll) = a * dre3_droll;
  fx.block<3, 1>(kVx, kPitch) = a * dre3_dpitch;
  fx.block<3, 1>(kVx, kYaw) = a * dre3_dyaw;
  fu.block<3, 1>(kVx, 0) = re3 / mass_;
  // xi' = S(xi) w
  fx(kRoll, kRoll) = cr * tp * w[1] - sr * tp * w[2];
  fx(kRoll, kPitch) = (sr * w[1] + cr * w[2]) * sec2;
  fx(kPitch, kRoll) = -sr * w[1] - cr * w[2];
  fx(kYaw, kRoll) = (cr * w[1] - sr * w[2]) * sec;
  fx(kYaw, kPitch) = (sr * w[1] + cr * w[2]) * sec * tp;
  fx(kRoll, kWx) = 1.0;
  fx(kRoll, kWy) = sr * tp;
  fx(kRoll, kWz) = cr * tp;
  fx(kPitch, kWy) = cr;
  fx(kPitch, kWz) = -sr;
  fx(kYaw, kWy) = sr * sec;
  fx(kYaw, kWz) = cr * sec;
  // w' = J^-1 (tau - w x Jw):  d(w x Jw)/dw = [w]x J - [Jw]x
  Eigen::Matrix3d wx, jwx;
  wx << 0, -w[2], w[1], w[2], 0, -w[0], -w[1], w[0], 0;
  jwx << 0, -jw[2], jw[1], jw[2], 0, -jw[0], -jw[1], jw[0], 0;
  fx.block<3, 3>(kWx, kWx).noalias() = -inertia_inv_ * (wx * inertia_ - jwx);
  fu.block<3, 3>(kWx, 1) = inertia_inv_;
}

Vector12 QuadrotorModel::rk4(const Vector12& x, const Vector4& u, const Vector6& d,
                             double h) const {
  const Vector12 k1 = derivative(x, u, d);
  const Vector12 k2 = derivative(x + 0.5 * h * k1, u, d);
  const Vector12 k3 = derivative(x + 0.5 * h * k2, u, d);
  const Vector12 k4 = derivative(x + h * k3, u, d);
  return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
}

Vector12 QuadrotorModel::step(const Vector12& x0, const Vector4& u, const Vector6& d) const {
  const double h = dt_ / substeps_;
  Vector12 x = x0;
  for (int s = 0; s < substeps_; ++s) x = rk4(x, u, d, h);
  return x;
}

void QuadrotorModel::stepJacobians(const Vector12& x0, const Vector4& u, Vector12& x_next,
                                   Matrix12& A, Matrix12x4& B, const Vector6& d) const {
  // Differentiate the RK4 stages: k_i = f(x + c_i h k_{i-1}, u), so
  // dk_i/dx = fx_i (I + c_i h dk_{i-1}/dx), dk_i/du = fx_i c_i h dk_{i-1}/du + fu_i.
  // lazyProduct: at 12 x 12 Eigen's default product goes through its blocked GEMM (packing
  // and dynamic-size kernels), several times slower than the unrolled coefficient loop.
  const double h = dt_ / substeps_;
  Vector12 x = x0;
  A.setIdentity();
  B.setZero();
  Vector12 k1, k2, k3, k4;
  Matrix12 fx, d1x, d2x, d3x, d4x, tmp;
  Matrix12x4 fu, d1u, d2u, d3u, d4u;
  for (int s = 0; s < substeps_; ++s) {
    // Stage Jacobians with respect to the sub-step's start state xs; chained with A, B below.
    derivativeJacobians(x, u, k1, fx, fu, d);
    d1x = fx;
    d1u = fu;
    derivativeJacobians(x + 0.5 * h * k1, u, k2, fx, fu, d);
    tmp = Matrix12::Identity() + 0.5 * h * d1x;
    d2x.noalias() = fx.lazyProduct(tmp);
    d2u = fu;
    d2u.noalias() += (0.5 * h) * fx.lazyProduct(d1u);
    derivativeJacobians(x + 0.5 * h * k2, u, k3, fx, fu, d);
    tmp = Matrix12::Identity() + 0.5 * h * d2x;
    d3x.noalias() = fx.lazyProduct(tmp);
    d3u = fu;
    d3u.noalias() += (0.5 * h) * fx.lazyProduct(d2u);
    derivativeJacobians(x + h * k3, u, k4, fx, fu, d);
    tmp = Matrix12::Identity() + h * d3x;
    d4x.noalias() = fx.lazyProduct(tmp);
    d4u = fu;
    d4u.noalias() += h * fx.lazyProduct(d3u);
    x += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
    // Sub-step Jacobians S_x, S_u; chain: A <- S_x A, B <- S_x B + S_u.
    tmp = Matrix12::Identity() + (h / 6.0) * (d1x + 2.0 * d2x + 2.0 * d3x + d4x);
    const Matrix12x4 su = (h / 6.0) * (d1u + 2.0 * d2u + 2.0 * d3u + d4u);
    if (s == 0) {
      A = tmp;
      B = su;
    } else {
      const Matrix12 a_prev = A;
      A.noalias() = tmp.lazyProduct(a_prev);
      const Matrix12x4 b_prev = B;
      B = su;
      B.noalias() += tmp.lazyProduct(b_prev);
    }
  }
  x_next = x;
}

void QuadrotorModel::disturbanceJacobian(const Matrix12x4& B, Matrix12x6& Bd) const {
  Bd.setZero();
  Bd.block<3, 3>(kPx, 0).diagonal() = bd_p_;
  Bd.block<3, 3>(kVx, 0).diagonal() = bd_v_;
  Bd.rightCols<3>() = B.rightCols<3>();
}

void QuadrotorModel::stepStages(const Vector12& x0, const Vector4& u, Vector12& x_next,
                                RkStage* stages, const Vector6& d, const RkStage* previous) const {
  const double h = dt_ / substeps_;
  Vector12 x = x0, k1, k2, k3, k4;
  for (int s = 0; s < substeps_; ++s) {
    RkStage* st = stages + 4 * s;
    if (previous)
      stageFrom(x, s == 0 ? *previous : st[-4], st[0]);
    else
      stage(x, st[0]);
    k1 = derivative(st[0], u, d);
    stageNear(k1, 0.5 * h, st[0], st[1]);
    k2 = derivative(st[1], u, d);
    stageNear(k2, 0.5 * h, st[0], st[2]);
    k3 = derivative(st[2], u, d);
    stageNear(k3, h, st[0], st[3]);
    k4 = derivative(st[3], u, d);
    x += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
  }
  x_next = x;
}

void QuadrotorModel::stepAdjoint(const RkStage* stages, const Vector4& u, const Vector12& a,
                                 Vector12& x_bar, Vector4& u_bar) const {
  // Reverse mode through x+ = x + h/6 (k1 + 2 k2 + 2 k3 + k4), k_i = f(z_i, u) with
  // z1 = x, z2 = x + h/2 k1, z3 = x + h/2 k2, z4 = x + h k3; sub-steps in reverse order.
  // Stage i's adjoint f_x' g_i adds to x_bar and, scaled by dz_i/dz_{i-1}'s h/2 or h, to
  // g_{i-1}.
  const double h = dt_ / substeps_;
  Vector12 g1, g2, g3, g4;
  x_bar = a;
  u_bar.setZero();
  for (int s = substeps_ - 1; s >= 0; --s) {
    const RkStage* st = stages + 4 * s;
    g4 = (h / 6.0) * x_bar;
    g3 = (h / 3.0) * x_bar;
    g2 = g3;
    g1 = (h / 6.0) * x_bar;
    derivativeAdjoint(st[3], u, g4, h, x_bar, &g3, u_bar);
    derivativeAdjoint(st[2], u, g3, 0.5 * h, x_bar, &g2, u_bar);
    derivativeAdjoint(st[1], u, g2, 0.5 * h, x_bar, &g1, u_bar);
    derivativeAdjoint(st[0], u, g1, 0.0, x_bar, nullptr, u_bar);
  }
}

}  // namespace npe
