// Core value types shared by the controller, the CAN protocol and the host tools.
//
// Conventions used everywhere in ilvs:
// - A camera twist is ordered (v, ω): linear velocity [m/s] then angular velocity [rad/s],
//   both expressed in the camera frame (x right, y down, z along the optical axis).
// - Point features are pixel coordinates (u, v) [px] of the 4 AprilTag corners, stacked as
//   s = (u0, v0, u1, v1, u2, v2, u3, v3), k = 8. Corner order is libapriltag's:
//   p0 = bottom-left, p1 = bottom-right, p2 = top-right, p3 = top-left (image y points down).
// - Time is a monotonic count of microseconds (`_us`).
//
// Real-time: every type here is a fixed-size aggregate; nothing allocates.
#pragma once

#include <cstdint>

#include <Eigen/Core>

namespace ilvs {

// Scalar type of the firmware core. float by default; build with ILVS_SCALAR_DOUBLE for checks.
#if defined(ILVS_SCALAR_DOUBLE)
using Scalar = double;
#else
using Scalar = float;
#endif

inline constexpr int kCorners = 4;
inline constexpr int kFeatureDim = 2 * kCorners;  // k = 8
inline constexpr int kTwistDim = 6;

template <typename T> using FeatureVectorT = Eigen::Matrix<T, kFeatureDim, 1>;
template <typename T> using TwistT = Eigen::Matrix<T, kTwistDim, 1>;
template <typename T> using InteractionMatrixT = Eigen::Matrix<T, kFeatureDim, kTwistDim>;
template <typename T> using InteractionPinvT = Eigen::Matrix<T, kTwistDim, kFeatureDim>;

using FeatureVector = FeatureVectorT<Scalar>;
using Twist = TwistT<Scalar>;

// Pinhole intrinsics of the camera [px].
template <typename T> struct CameraIntrinsicsT {
  T fx_px;
  T fy_px;
  T cx_px;
  T cy_px;
  std::uint16_t width_px;
  std::uint16_t height_px;
};
using CameraIntrinsics = CameraIntrinsicsT<Scalar>;

inline constexpr std::uint32_t kCameraClockModulo_ms = 4096;  // camera times wrap at 4096 ms (12 bits on the bus)
// later − earlier on the camera's clock, both taken modulo 4096 ms: in [0, 4096) [ms].
constexpr std::uint32_t cameraTimeDifferenceMs(std::uint32_t later_ms, std::uint32_t earlier_ms) {
  return (later_ms % kCameraClockModulo_ms + kCameraClockModulo_ms - earlier_ms % kCameraClockModulo_ms) %
         kCameraClockModulo_ms;
}

// One complete set of tag corners, as measured at camera time `camera_time_ms`
// (the camera's clock, modulo 4096 ms on the bus) and tagged with the camera's frame sequence.
struct FeatureSet {
  std::uint8_t sequence;
  std::uint16_t camera_time_ms;
  float corners_px[kFeatureDim];  // s = (u0, v0, ..., u3, v3)
};

// Which compensation term ρ̂(ε) the control law adds (paper eq. 5).
enum class CompensationMode : std::uint8_t {
  kNone = 0,      // plain IBVS, paper eq. 1
  kGmr = 1,       // learned ILVS compensation, paper eq. 5 and 8
  kIntegral = 2,  // PI baseline: integral of ε with anti-windup
  kKalman = 3,    // Kalman-filter feedforward of the target's motion (Chaumette & Santos 1993)
  kIlvsPlus = 4,  // ILVS+: a learned fusion of a slow and a fast target-motion estimate (control_law.hpp)
};
inline constexpr std::uint8_t kCompensationModeCount = 5;
// Lower-case names, as command lines and logs spell the modes.
constexpr const char* compensationModeName(CompensationMode mode) {
  switch (mode) {
    case CompensationMode::kNone: return "none";
    case CompensationMode::kGmr: return "gmr";
    case CompensationMode::kIntegral: return "integral";
    case CompensationMode::kKalman: return "kalman";
    case CompensationMode::kIlvsPlus: return "ilvs-plus";
  }
  return "unknown";
}

// What the host asks of the controller.
enum class HostRequest : std::uint8_t {
  kKeepAlive = 0,  // nothing to change
  kEnable = 1,     // allow servoing (it starts once fresh valid features arrive)
  kStop = 2,       // ramp to zero and stay stopped until the next kEnable
  kSetMode = 3,    // select the compensation mode; honoured only while not servoing
};
inline constexpr std::uint8_t kHostRequestCount = 4;

struct HostCommand {
  HostRequest request;
  CompensationMode mode;  // used by kSetMode
};

// Supervisor states. Values are part of the CAN protocol (status frame).
enum class ControllerState : std::uint8_t {
  kBoot = 0,
  kWaitingForFeatures = 1,
  kServoing = 2,
  kSafeStop = 3,
};
inline constexpr std::uint8_t kControllerStateCount = 4;

// Why the controller is where it is. Values are part of the CAN protocol (status frame).
enum class StopReason : std::uint8_t {
  kNone = 0,
  kNotEnabled = 1,        // waiting for the host's enable command
  kHostStop = 2,          // the host asked to stop
  kStaleFeatures = 3,     // watchdog: no complete feature set for too long
  kInvalidFeatures = 4,   // non-finite or out-of-image features
  kNonFiniteCommand = 5,  // the law produced NaN/Inf (treated as a fault, never sent)
  kModelIntegrity = 6,    // model tables failed their CRC or shape check at init (latched)
  kModelUnavailable = 7,  // GMR mode selected but no GMR tables are compiled in
  kBadConfig = 8,         // controller configuration rejected at init (latched)
  kMissingKey = 9,        // authenticated mode without a key: the node refuses to run (latched)
};
inline constexpr std::uint8_t kStopReasonCount = 10;

// Fault bits reported in the status frame: which conditions are active now.
namespace fault_bits {
inline constexpr std::uint8_t kStaleFeatures = 1u << 0;
inline constexpr std::uint8_t kInvalidFeatures = 1u << 1;
inline constexpr std::uint8_t kNonFiniteCommand = 1u << 2;
inline constexpr std::uint8_t kModelIntegrity = 1u << 3;
inline constexpr std::uint8_t kModelUnavailable = 1u << 4;
inline constexpr std::uint8_t kOutputSaturated = 1u << 5;  // saturation or rate limit was active
inline constexpr std::uint8_t kOverrun = 1u << 6;          // the loop missed a deadline (set by the port)
// ILVS+: its estimate of the sensor (corner noise, the sets' age, the camera's period) is outside
// what its trust was trained on (IlvsPlusTables::sensor_*): the law still runs, its trust unproven.
inline constexpr std::uint8_t kSensorOutsideModel = 1u << 7;
}  // namespace fault_bits

// Counters of frames the decoder dropped, by cause. They only go up (and wrap on the bus).
struct RejectCounters {
  std::uint32_t wrong_dlc = 0;
  std::uint32_t bad_crc = 0;
  std::uint32_t bad_counter = 0;     // repeated, stale or jumped E2E alive counter
  std::uint32_t incomplete_set = 0;  // a feature set abandoned before its 4 corners arrived
  std::uint32_t mixed_set = 0;       // corners of one sequence with different timestamps, or a corner twice
  std::uint32_t stale_set = 0;       // a complete set whose sequence is not newer than the last one
  std::uint32_t out_of_range = 0;    // a field outside its documented range (incl. reserved bits)
  std::uint32_t unauthenticated = 0; // authenticated mode: a MAC or freshness that fails, an authenticator
                                     // with nothing to authenticate, data replaced before its authenticator

  std::uint32_t total() const {
    return wrong_dlc + bad_crc + bad_counter + incomplete_set + mixed_set + stale_set + out_of_range +
           unauthenticated;
  }
};

// Everything the status/heartbeat frames report.
struct ControllerStatus {
  ControllerState state;
  StopReason reason;
  CompensationMode mode;
  bool enabled;
  std::uint8_t fault_bits;
  std::uint32_t rejected_frames;  // RejectCounters::total()
  std::uint32_t overruns;
  bool authenticated = false;  // the link runs authenticated (docs/protocol.md, "Message authentication")
};

}  // namespace ilvs
