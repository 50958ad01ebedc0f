// ViSP's image-based visual servo (Inria's vpServo) as a controller of the simulation: the peer
// every controller of docs/results.md is compared with, and the independent check of our plain
// IBVS (tests/visp). The law is ViSP's, called, never copied; the features come in and the twist
// goes out at the same boundary as every other controller's, and the twist goes through the
// firmware's output stage (limits.hpp).
//
// ViSP and the ~260 libraries it loads (OpenCV among them) live in a plugin,
// libilvs_visp_servo.so, opened only when a run asks for the ViSP controller (visp_controller.hpp):
// ilvs-sim and ilvs-experiments do not need them otherwise (the HIL VM image carries ilvs-sim
// without them). This header is all the plugin and its users share: no ViSP type crosses it.
#pragma once

#include <cmath>
#include <cstddef>

#include <Eigen/Core>

#include "ilvs/types.hpp"

namespace ilvs::sim {

using Twist6d = Eigen::Matrix<double, 6, 1>;     // the same types as policies.hpp's
using Features8d = Eigen::Matrix<double, 8, 1>;

// vpAdaptiveGain: λ(x) = (λ₀ − λ∞) exp(−λ'₀ x / (λ₀ − λ∞)) + λ∞, with x = ‖L̂⁺ e‖∞ (vpServo takes the
// infinity norm of the task's velocity, m/s and rad/s mixed). λ₀ = λ∞ (any slope): a constant gain.
struct AdaptiveGain {
  double at_zero = 2;
  double at_infinity = 2;
  double slope_at_zero = 0;
  bool constant() const { return at_zero == at_infinity; }
  double at(double x) const {  // λ(x), the formula above
    return constant() ? at_zero : (at_zero - at_infinity) * std::exp(-slope_at_zero * x / (at_zero - at_infinity)) + at_infinity;
  }
};

struct VispServoConfig {
  CameraIntrinsicsT<double> camera{};
  double desired_px[kFeatureDim] = {};  // s*, libapriltag corner order, pixels
  double depth_m = 0;                   // Z*: the DESIRED interaction matrix's depth, and every point's
  AdaptiveGain gain{};
};

// One vpServo task: 4 vpFeaturePoint (normalized coordinates through the camera's intrinsics)
// against their desired values, eye-in-hand in the camera frame, the interaction matrix at s*, Z*
// (vpServo::DESIRED) inverted by its pseudo-inverse.
class VispServo {
 public:
  virtual ~VispServo() = default;
  // vpServo::computeControlLaw() for corners s_px: the camera twist (v, ω) [m/s, rad/s], ViSP's.
  virtual Twist6d command(const Features8d& s_px) = 0;
  // The gain the last command used, λ(‖L̂⁺ e‖∞).
  virtual double lastGain() const = 0;
};

// The plugin's entry point: a new task, or nullptr with the reason in `error` (ViSP's exceptions
// stay inside the plugin). Delete the task through its virtual destructor.
using VispServoFactory = VispServo* (*)(const VispServoConfig& config, char* error, std::size_t error_size);
inline constexpr const char* kVispServoFactorySymbol = "ilvs_make_visp_servo";

}  // namespace ilvs::sim
