// Interaction matrix of pixel point features and its pseudo-inverse.
//
// Used offline (and at init) to build the constant L̂⁺ table; never in the control loop, which
// only multiplies by the stored table. All functions are templates on the scalar so the
// generators run in double while the firmware keeps float. No allocation (fixed-size Eigen).
//
// Error contract: preconditions (depth > 0, finite inputs) are the caller's; pseudoInverse()
// returns false when L is rank-deficient (< 6) and leaves the output untouched.
#pragma once

#include <Eigen/Core>
#include <Eigen/Cholesky>

#include "ilvs/model.hpp"
#include "ilvs/types.hpp"

namespace ilvs {

// Interaction matrix of one normalized image point (x, y) at depth Z [m], twist ordered (v, ω):
//   Lx = [ −1/Z,    0, x/Z,   x·y, −(1 + x²),  y ]
//   Ly = [    0, −1/Z, y/Z, 1 + y²,     −x·y, −x ]
// (Chaumette & Hutchinson 2006, eq. 11.) Pixel rows are these rows times fx and fy, because
// u = cx + fx·x and v = cy + fy·y, so ṡ_px = diag(fx, fy)·ṡ_normalized.
template <typename T>
Eigen::Matrix<T, 2, kTwistDim> pointInteractionPx(T u_px, T v_px, T depth_m, const CameraIntrinsicsT<T>& camera) {
  const T x = (u_px - camera.cx_px) / camera.fx_px;
  const T y = (v_px - camera.cy_px) / camera.fy_px;
  const T inv_z = T(1) / depth_m;
  Eigen::Matrix<T, 2, kTwistDim> rows;
  rows << -inv_z, T(0), x * inv_z, x * y, -(T(1) + x * x), y,  //
      T(0), -inv_z, y * inv_z, T(1) + y * y, -x * y, -x;
  rows.row(0) *= camera.fx_px;
  rows.row(1) *= camera.fy_px;
  return rows;
}

// Stacked interaction matrix L (8 × 6) of the 4 corners, all at depth Z [m].
template <typename T>
InteractionMatrixT<T> interactionMatrixPx(const FeatureVectorT<T>& s_px, T depth_m, const CameraIntrinsicsT<T>& camera) {
  InteractionMatrixT<T> l;
  for (int i = 0; i < kCorners; ++i) {
    l.template block<2, kTwistDim>(2 * i, 0) = pointInteractionPx<T>(s_px(2 * i), s_px(2 * i + 1), depth_m, camera);
  }
  return l;
}

// Moore–Penrose pseudo-inverse of a full-column-rank L: L⁺ = (LᵀL)⁻¹ Lᵀ.
// Rank is checked on the Cholesky factor of LᵀL relative to its largest pivot.
template <typename T>
bool pseudoInverse(const InteractionMatrixT<T>& l, InteractionPinvT<T>& l_pinv) {
  const Eigen::Matrix<T, kTwistDim, kTwistDim> normal = l.transpose() * l;
  const Eigen::LDLT<Eigen::Matrix<T, kTwistDim, kTwistDim>> ldlt(normal);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) return false;
  const auto pivots = ldlt.vectorD();
  const T largest = pivots.cwiseAbs().maxCoeff();
  if (!(largest > T(0)) || pivots.minCoeff() <= largest * T(1e-10)) return false;
  l_pinv = ldlt.solve(l.transpose());
  return true;
}

// Desired features: the tag of edge `tag_size_m` centred in the image, parallel to it, at depth
// Z*; corners in libapriltag order (bottom-left, bottom-right, top-right, top-left).
template <typename T>
FeatureVectorT<T> centredTagFeaturesPx(T tag_size_m, T depth_m, const CameraIntrinsicsT<T>& camera) {
  const T half_u = camera.fx_px * tag_size_m / (T(2) * depth_m);
  const T half_v = camera.fy_px * tag_size_m / (T(2) * depth_m);
  FeatureVectorT<T> s;
  s << camera.cx_px - half_u, camera.cy_px + half_v,  //
      camera.cx_px + half_u, camera.cy_px + half_v,   //
      camera.cx_px + half_u, camera.cy_px - half_v,   //
      camera.cx_px - half_u, camera.cy_px - half_v;
  return s;
}

// The model's geometry tables for desired features s* at depth Z*: L̂⁺ = L(s*, Z*)⁺, the
// constant approximation the paper uses (Sec. 3.2: "equal to its value at convergence").
// Returns false if L(s*, Z*) is rank-deficient.
template <typename T>
bool makeGeometryTables(const CameraIntrinsicsT<T>& camera, const FeatureVectorT<T>& desired_px, T depth_m,
                        T lambda, T tag_size_m, GeometryTablesT<T>& tables) {
  InteractionPinvT<T> l_pinv;
  if (!pseudoInverse<T>(interactionMatrixPx<T>(desired_px, depth_m, camera), l_pinv)) return false;
  tables.camera = camera;
  for (int i = 0; i < kFeatureDim; ++i) tables.desired_px[i] = desired_px(i);
  tables.depth_m = depth_m;
  tables.tag_size_m = tag_size_m;
  tables.lambda = lambda;
  for (int r = 0; r < kTwistDim; ++r) {
    for (int c = 0; c < kFeatureDim; ++c) tables.lplus[r][c] = l_pinv(r, c);
  }
  return true;
}

}  // namespace ilvs
