#include "camera_ik.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/QR>
#include <Eigen/SVD>

namespace ilvs::sim {
namespace {

void checkSizes(const Eigen::VectorXd& q_rad, const JointLimits& limits) {
  if (q_rad.size() != limits.size() || limits.lower_rad.size() != limits.size() ||
      limits.upper_rad.size() != limits.size())
    throw std::invalid_argument("joint-limit cost: q has " + std::to_string(q_rad.size()) + " values, limits " +
                                std::to_string(limits.size()));
}

// μ² = μ₀² + μ_s²(1 − (σ_min/ε)²) near a singularity.
double dampingSquared(double sigma_min, const CameraIkOptions& options) {
  double damping_sq = options.damping * options.damping;
  if (sigma_min < options.singular_threshold) {
    const double ratio = sigma_min / options.singular_threshold;
    damping_sq += options.singular_damping * options.singular_damping * (1 - ratio * ratio);
  }
  return damping_sq;
}

Eigen::VectorXd dampedBySvd(const CameraJacobian& J_cam, const Twist6d& twist_cam, const Eigen::VectorXd& q_rad,
                            const JointLimits& limits, const CameraIkOptions& options) {
  const Eigen::Index n = J_cam.cols();
  // J = U·Σ·Vᵀ (the reference, and the path for singular or non-7-joint Jacobians).
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(J_cam, Eigen::ComputeThinU | Eigen::ComputeFullV);
  const Eigen::VectorXd& sigma = svd.singularValues();  // descending, min(6, n) of them
  const Eigen::MatrixXd& U = svd.matrixU();
  const Eigen::MatrixXd& V = svd.matrixV();
  const Eigen::Index rank_max = sigma.size();

  const double sigma_min = rank_max == 6 ? sigma(rank_max - 1) : 0.0;  // fewer than 6 joints: always singular
  const double damping_sq = dampingSquared(sigma_min, options);

  // Primary task: q̇ = Σ σᵢ/(σᵢ² + μ²)·vᵢ·(uᵢᵀ·v).
  const Eigen::VectorXd twist_in_U = U.transpose() * twist_cam;
  Eigen::VectorXd qdot = Eigen::VectorXd::Zero(n);
  for (Eigen::Index i = 0; i < rank_max; ++i) {
    const double s = sigma(i);
    if (s * s + damping_sq > 0) qdot += (s / (s * s + damping_sq)) * twist_in_U(i) * V.col(i);
  }

  // Secondary task in the null space: (I − J⁺J)·q̇₀ = N·Nᵀ·q̇₀, N = right singular vectors with σ ≈ 0.
  if (options.null_space_gain != 0) {
    const Eigen::VectorXd qdot0 = -options.null_space_gain * jointLimitCostGradient(q_rad, limits);
    for (Eigen::Index i = 0; i < n; ++i) {
      const bool in_null_space = i >= rank_max || sigma(i) <= options.pinv_tolerance;
      if (in_null_space) qdot += V.col(i) * V.col(i).dot(qdot0);
    }
  }

  return qdot;
}

// The same q̇ without the SVD, for 7 joints of full rank (CameraIkOptions::Solver): an empty vector
// when σ_min ≤ pinv_tolerance, where the null space has more than one direction (the SVD's case).
Eigen::VectorXd dampedByNormalEquations(const CameraJacobian& J_cam, const Twist6d& twist_cam,
                                        const Eigen::VectorXd& q_rad, const JointLimits& limits,
                                        const CameraIkOptions& options) {
  using Matrix67 = Eigen::Matrix<double, 6, 7>;
  using Matrix6 = Eigen::Matrix<double, 6, 6>;
  using Vector7 = Eigen::Matrix<double, 7, 1>;
  const Matrix67 J = J_cam;
  const Matrix6 JJt = J * J.transpose();
  // σᵢ² are the eigenvalues of J·Jᵀ (ascending).
  const Eigen::SelfAdjointEigenSolver<Matrix6> eigen(JJt, Eigen::EigenvaluesOnly);
  const double sigma_min = std::sqrt(std::max(eigen.eigenvalues()(0), 0.0));
  if (!(sigma_min > options.pinv_tolerance)) return {};
  const double damping_sq = dampingSquared(sigma_min, options);

  // Primary task: q̇ = Jᵀ (J·Jᵀ + μ²I)⁻¹ v (= Σ σᵢ/(σᵢ² + μ²)·vᵢ·(uᵢᵀ·v)).
  const Eigen::LDLT<Matrix6> damped(JJt + damping_sq * Matrix6::Identity());
  Vector7 qdot = J.transpose() * damped.solve(twist_cam);

  // Secondary task: (I − J⁺J)·q̇₀ = n·nᵀ·q̇₀, n the unit vector orthogonal to J's 6 rows.
  if (options.null_space_gain != 0) {
    const Vector7 qdot0 = -options.null_space_gain * jointLimitCostGradient(q_rad, limits);
    const Eigen::HouseholderQR<Eigen::Matrix<double, 7, 6>> qr(J.transpose());
    const Vector7 null = qr.householderQ() * Vector7::Unit(6);
    qdot += null * null.dot(qdot0);
  }
  return qdot;
}

}  // namespace

double jointLimitCost(const Eigen::VectorXd& q_rad, const JointLimits& limits) {
  checkSizes(q_rad, limits);
  const Eigen::ArrayXd mid = 0.5 * (limits.lower_rad + limits.upper_rad).array();
  const Eigen::ArrayXd half_range = 0.5 * (limits.upper_rad - limits.lower_rad).array();
  return 0.5 * ((q_rad.array() - mid) / half_range).square().sum();  // H = ½Σ((q − q̄)/(Δ/2))²
}

Eigen::VectorXd jointLimitCostGradient(const Eigen::VectorXd& q_rad, const JointLimits& limits) {
  checkSizes(q_rad, limits);
  const Eigen::ArrayXd mid = 0.5 * (limits.lower_rad + limits.upper_rad).array();
  const Eigen::ArrayXd range = (limits.upper_rad - limits.lower_rad).array();
  return (4.0 * (q_rad.array() - mid) / range.square()).matrix();  // ∂H/∂q = 4(q − q̄)/Δ²
}

Eigen::VectorXd cameraTwistToJointVelocities(const CameraJacobian& J_cam, const Twist6d& twist_cam,
                                             const Eigen::VectorXd& q_rad, const JointLimits& limits,
                                             const CameraIkOptions& options) {
  const Eigen::Index n = J_cam.cols();
  if (q_rad.size() != n || limits.size() != n)
    throw std::invalid_argument("cameraTwistToJointVelocities: J has " + std::to_string(n) + " columns, q " +
                                std::to_string(q_rad.size()) + " values, limits " + std::to_string(limits.size()));
  if (!J_cam.allFinite() || !twist_cam.allFinite() || !q_rad.allFinite())
    throw std::invalid_argument("cameraTwistToJointVelocities: non-finite input");

  Eigen::VectorXd qdot = options.solver == CameraIkOptions::Solver::kNormalEquations && n == 7
                             ? dampedByNormalEquations(J_cam, twist_cam, q_rad, limits, options)
                             : Eigen::VectorXd();
  if (qdot.size() == 0) qdot = dampedBySvd(J_cam, twist_cam, q_rad, limits, options);

  if (options.scale_to_velocity_limits) {
    if (limits.velocity_rad_s.size() != n)
      throw std::invalid_argument("cameraTwistToJointVelocities: limits lack velocity limits");
    const double worst = (qdot.array().abs() / limits.velocity_rad_s.array()).maxCoeff();
    if (worst > 1) qdot /= worst;
  }
  return qdot;
}

}  // namespace ilvs::sim
