// libilvs_visp_servo.so: VispServo (visp_servo.hpp) on ViSP's vpServo. Only this file includes ViSP.
#include <cstdio>
#include <exception>

#include <visp3/core/vpCameraParameters.h>
#include <visp3/core/vpException.h>
#include <visp3/core/vpImagePoint.h>
#include <visp3/visual_features/vpFeatureBuilder.h>
#include <visp3/visual_features/vpFeaturePoint.h>
#include <visp3/vs/vpAdaptiveGain.h>
#include <visp3/vs/vpServo.h>

#include "visp_servo.hpp"

namespace ilvs::sim {
namespace {

class ServoOnVisp final : public VispServo {
 public:
  explicit ServoOnVisp(const VispServoConfig& config) : depth_m_(config.depth_m) {
    camera_.initPersProjWithoutDistortion(config.camera.fx_px, config.camera.fy_px, config.camera.cx_px,
                                          config.camera.cy_px);
    task_.setServo(vpServo::EYEINHAND_CAMERA);
    task_.setInteractionMatrixType(vpServo::DESIRED, vpServo::PSEUDO_INVERSE);
    if (config.gain.constant()) {
      task_.setLambda(config.gain.at_zero);
    } else {
      task_.setLambda(config.gain.at_zero, config.gain.at_infinity, config.gain.slope_at_zero);
    }
    for (int i = 0; i < kCorners; ++i) {
      setPoint(desired_[i], config.desired_px[2 * i], config.desired_px[2 * i + 1]);
      current_[i] = desired_[i];
      task_.addFeature(current_[i], desired_[i]);
    }
  }
  ~ServoOnVisp() override { task_.kill(); }

  Twist6d command(const Features8d& s_px) override {
    for (int i = 0; i < kCorners; ++i) setPoint(current_[i], s_px(2 * i), s_px(2 * i + 1));
    const vpColVector v = task_.computeControlLaw();
    Twist6d twist;
    for (int j = 0; j < 6; ++j) twist(j) = v[static_cast<unsigned>(j)];
    return twist;
  }
  double lastGain() const override { return task_.lambda.getLastValue(); }

 private:
  // A pixel corner as ViSP's normalized point (vpImagePoint is (row, column)); its depth Z*: the
  // controller knows no other (the DESIRED interaction matrix uses only s*'s).
  void setPoint(vpFeaturePoint& point, double u_px, double v_px) {
    vpFeatureBuilder::create(point, camera_, vpImagePoint(v_px, u_px));
    point.set_Z(depth_m_);
  }

  double depth_m_;
  vpCameraParameters camera_;
  vpServo task_;
  vpFeaturePoint current_[kCorners];
  vpFeaturePoint desired_[kCorners];
};

}  // namespace
}  // namespace ilvs::sim

extern "C" __attribute__((visibility("default"))) ilvs::sim::VispServo* ilvs_make_visp_servo(
    const ilvs::sim::VispServoConfig& config, char* error, std::size_t error_size) {
  try {
    return new ilvs::sim::ServoOnVisp(config);
  } catch (const vpException& e) {
    std::snprintf(error, error_size, "ViSP: %s", e.getMessage());
  } catch (const std::exception& e) {
    std::snprintf(error, error_size, "%s", e.what());
  }
  return nullptr;
}
