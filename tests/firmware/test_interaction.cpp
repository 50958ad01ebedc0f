// Interaction matrix vs finite differences of the projection; L̂⁺ L̂ = I₆ at the desired features.
#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include "ilvs/interaction.hpp"
#include "model/default_model.hpp"

namespace ilvs {
namespace {

using Vec3 = Eigen::Vector3d;
using Twist6d = Eigen::Matrix<double, 6, 1>;
const CameraIntrinsicsT<double> kCamera{1396.8, 1402.1, 955.0, 544.0, 1920, 1080};

// Pixel projection of a point fixed in the world after the camera moved by `twist` for `dt`.
Eigen::Vector2d projectAfterMotion(const Vec3& p_cam, const Twist6d& twist, double dt) {
  // The camera moves by (v, ω)·dt; a static point seen from the new camera frame:
  const Eigen::Matrix3d rotation =
      twist.tail<3>().norm() > 0
          ? Eigen::AngleAxisd(twist.tail<3>().norm() * dt, twist.tail<3>().normalized()).toRotationMatrix()
          : Eigen::Matrix3d::Identity();
  const Vec3 moved = rotation.transpose() * (p_cam - twist.head<3>() * dt);
  return {kCamera.cx_px + kCamera.fx_px * moved.x() / moved.z(), kCamera.cy_px + kCamera.fy_px * moved.y() / moved.z()};
}

TEST(Interaction, MatchesFiniteDifferencesOfProjection) {
  const Vec3 points[] = {{0.01, -0.02, 0.09}, {-0.03, 0.015, 0.2}, {0.0, 0.0, 0.5}, {0.05, 0.02, 0.12}};
  for (const Vec3& p : points) {
    const Eigen::Vector2d px = projectAfterMotion(p, Twist6d::Zero(), 0);
    const auto l = pointInteractionPx<double>(px.x(), px.y(), p.z(), kCamera);
    for (int j = 0; j < 6; ++j) {
      Twist6d unit = Twist6d::Zero();
      unit(j) = 1;
      const double h = 1e-6;
      const Eigen::Vector2d numeric = (projectAfterMotion(p, unit, h) - projectAfterMotion(p, unit, -h)) / (2 * h);
      EXPECT_NEAR(l(0, j), numeric.x(), 1e-5 * (1 + std::abs(numeric.x()))) << "axis " << j;
      EXPECT_NEAR(l(1, j), numeric.y(), 1e-5 * (1 + std::abs(numeric.y()))) << "axis " << j;
    }
  }
}

TEST(Interaction, PseudoInverseIsLeftInverseAtDesiredFeatures) {
  const auto s_star = centredTagFeaturesPx<double>(0.03, 0.09116, kCamera);
  const auto l = interactionMatrixPx<double>(s_star, 0.09116, kCamera);
  InteractionPinvT<double> l_pinv;
  ASSERT_TRUE(pseudoInverse<double>(l, l_pinv));
  EXPECT_LT((l_pinv * l - Eigen::Matrix<double, 6, 6>::Identity()).cwiseAbs().maxCoeff(), 1e-9);
  // And it is the Moore–Penrose inverse: L L⁺ is symmetric.
  const Eigen::Matrix<double, 8, 8> projector = l * l_pinv;
  EXPECT_LT((projector - projector.transpose()).cwiseAbs().maxCoeff(), 1e-9);
}

TEST(Interaction, RankDeficientMatrixIsRefused) {
  FeatureVectorT<double> same_point;
  for (int i = 0; i < 4; ++i) same_point.segment<2>(2 * i) << 900, 500;  // 4 identical corners: rank 2
  InteractionPinvT<double> l_pinv = InteractionPinvT<double>::Constant(7);
  EXPECT_FALSE(pseudoInverse<double>(interactionMatrixPx<double>(same_point, 0.1, kCamera), l_pinv));
  EXPECT_EQ(l_pinv(0, 0), 7);  // untouched
}

TEST(Interaction, DesiredFeaturesAreACentredSquareInAprilTagOrder) {
  const auto s = centredTagFeaturesPx<double>(0.03, 0.09116, kCamera);
  // p0 bottom-left, p1 bottom-right, p2 top-right, p3 top-left (image v grows downwards).
  EXPECT_LT(s(0), s(2));
  EXPECT_GT(s(1), s(5));
  EXPECT_DOUBLE_EQ(s(1), s(3));
  EXPECT_DOUBLE_EQ(s(4), s(2));
  EXPECT_DOUBLE_EQ(s(6), s(0));
  EXPECT_NEAR((s(0) + s(2)) / 2, kCamera.cx_px, 1e-9);
  EXPECT_NEAR((s(1) + s(5)) / 2, kCamera.cy_px, 1e-9);
  EXPECT_NEAR(s(2) - s(0), kCamera.fx_px * 0.03 / 0.09116, 1e-9);
}

TEST(Interaction, CompiledInTableIsTheGeneratorsOutput) {
  const ModelView model = defaultModel();
  const GeometryTables& g = *model.geometry;
  const CameraIntrinsicsT<double> camera{g.camera.fx_px, g.camera.fy_px, g.camera.cx_px, g.camera.cy_px,
                                         g.camera.width_px, g.camera.height_px};
  GeometryTablesT<double> fresh{};
  const FeatureVectorT<double> desired = centredTagFeaturesPx<double>(g.tag_size_m, g.depth_m, camera);
  ASSERT_TRUE(makeGeometryTables<double>(camera, desired, g.depth_m, g.lambda, g.tag_size_m, fresh));
  for (int i = 0; i < kFeatureDim; ++i) EXPECT_NEAR(g.desired_px[i], fresh.desired_px[i], 1e-3);
  for (int r = 0; r < kTwistDim; ++r) {
    for (int c = 0; c < kFeatureDim; ++c) EXPECT_NEAR(g.lplus[r][c], fresh.lplus[r][c], 1e-6 * 0.01) << r << "," << c;
  }
}

}  // namespace
}  // namespace ilvs
