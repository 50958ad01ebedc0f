// The simulated work cell: the Panda (Simbody, 1 kHz joint control), the conveyor with the
// tagged box, and the eye-in-hand camera (ideal projection or rendered image + libapriltag),
// closed around a controller policy through the boundary "timestamped features in, camera twist
// out" (policies.hpp).
//
// Per 1 ms tick: the camera captures when a frame is due (delivered after its latency); the
// controller steps at its own rate on the features delivered since its last step; the camera
// twist is turned into joint velocities (damped least squares + joint-limit avoidance) with the
// current Jacobian; the arm and the belt advance.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "arm_sim.hpp"
#include "camera_ik.hpp"
#include "demonstrations.hpp"
#include "ilvs/model.hpp"
#include "policies.hpp"
#include "scenario.hpp"

namespace ilvs::sim {

// How the work cell is computed. The defaults are the fast path; previousPath() is the path the
// simulation took before it (the bench's old column, hostsim/bench/): the same physics, a
// costlier integrator, Jacobian, IK and detection.
struct SimulationOptions {
  ArmSimConfig arm;
  CameraIkOptions ik;
  // Rendered features: libapriltag searches a window around the rendered tag (TagDetector::
  // detectWithin with the window's left and top edges), not the image from its origin.
  bool detect_in_window = true;
  bool render_level_squares = true;  // TagRendererConfig::level_squares (the same image)
  static SimulationOptions previousPath();
};

// The rendered feature source: the tag drawn at a pose and detected by libapriltag, set up from
// a scenario's camera settings, the model's geometry and the simulation options (ArmScene's
// rendered frames; bench-sim times it alone). Its sensor model (CameraSettings::image_noise,
// exposure_s, exposure_samples): the frame integrates the scene over the exposure, then gets
// per-pixel Gaussian noise, and the detector's corners carry what both do to them.
class RenderedCamera {
 public:
  // noise_seed (the scenario's seed) and a frame's index seed that frame's pixel noise.
  RenderedCamera(const CameraSettings& camera, const GeometryTables& geometry, const SimulationOptions& options,
                 std::uint64_t noise_seed = 0);
  ~RenderedCamera();
  RenderedCamera(const RenderedCamera&) = delete;
  RenderedCamera& operator=(const RenderedCamera&) = delete;
  // An instantaneous frame at cam_T_tag (no exposure), numbered by the single-pose captures before
  // it for its noise. False (corners_px untouched) when the tag is not detected.
  bool capture(const Eigen::Isometry3d& cam_T_tag, Features8d& corners_px);
  // A frame integrated over its exposure: cam_T_tag at the times of exposurePoses(), in time
  // order, rendered and averaged (TagRenderer::render over an exposure; one pose: the
  // instantaneous frame, to the bit), then image_noise drawn from (noise_seed, frame_index).
  bool capture(const std::vector<Eigen::Isometry3d>& cam_T_tag_over_exposure, std::uint64_t frame_index,
               Features8d& corners_px);

  // The poses a frame due at t_s integrates: cam_T_tag_at(τ) at the midpoints of n equal slices
  // of [t − exposure_s, t], in time order; n = exposure_samples, or if 0 automaticExposureSamples()
  // of the tag's image motion over the exposure (its corners' path start → middle → end, the
  // longest of the 4). {cam_T_tag_at(t)} when exposure_s = 0.
  std::vector<Eigen::Isometry3d> exposurePoses(const std::function<Eigen::Isometry3d(double t_s)>& cam_T_tag_at,
                                               double t_s) const;
  // One pose per kExposureSampleSpacing_px of the corners' motion, at least 2, at most 32.
  static constexpr double kExposureSampleSpacing_px = 1.0;
  static int automaticExposureSamples(double motion_px);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

struct RunSample {
  double t_s = 0;
  ControllerState state = ControllerState::kBoot;
  bool visible = false;   // the ideal projection of all 4 corners lies in the image
  bool frame = false;     // a feature set was delivered to the controller in this step
  Features8d s_px = Features8d::Zero();         // true (ideal) corner positions
  Features8d measured_px = Features8d::Zero();  // what the controller received (valid when `frame`)
  std::uint16_t camera_time_ms = 0;             // its camera time (valid when `frame`)
  Twist6d twist = Twist6d::Zero();       // commanded camera twist
  Eigen::Isometry3d world_T_cam = Eigen::Isometry3d::Identity();
  Eigen::Vector3d tag_m = Eigen::Vector3d::Zero();  // tag centre, world
  JointVector q = JointVector::Zero();
  double error_rms_px = 0;  // RMS of s − s* over the 8 coordinates (true features)
  Features8d target_rate_px_s = Features8d::Zero();  // ∂s/∂t caused by the belt alone (the oracle's knowledge)
};

struct RunResult {
  std::vector<RunSample> samples;  // one per controller step
  int frames_sent = 0;             // feature sets delivered
  int frames_missed = 0;           // camera frames without features (tag out of view, not detected)
  double first_lost_s = -1;        // first time the tag left the view, -1 if never
};

// A controller outside the simulation, reached over a bus (hostsim/link/can_link.hpp). The scene
// calls it on every 1 ms tick; `features` is the set delivered at a control tick, else nullptr.
class ExternalController {
 public:
  virtual ~ExternalController() = default;
  virtual void beginRun(const Scenario& scenario) = 0;
  virtual Twist6d tick(std::uint64_t now_us, bool control_tick, const FeatureSet* features, ControllerState* state) = 0;
};

// Loads the URDF (hostsim/models/panda.urdf by default).
class ArmScene {
 public:
  ArmScene(const Scenario& scenario, const ModelView& model, const std::string& urdf_path,
           const SimulationOptions& options = {});
  ~ArmScene();

  // Runs the scenario from joint configuration q0 with the scenario's controller: in-process, or
  // the external one if set (the oracle always runs in-process: it needs the simulation's truth).
  RunResult run(const JointVector& q0);
  void setExternalController(ExternalController* controller) { external_ = controller; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  ExternalController* external_ = nullptr;
};

// A camera pose looking down (cam z = −world z) with cam x = world x rotated by `yaw` about
// world z, then tilted about the camera's own x and y axes [rad].
Eigen::Isometry3d cameraLookingDown(const Eigen::Vector3d& position_m, double yaw, double tilt_x = 0, double tilt_y = 0);

// Joint positions that put the camera at world_T_cam, by resolved-rate iterations from `seed`
// (the camera-frame pose error as a twist through the arm's IK); within the joint limits.
Eigen::VectorXd solveCameraPose(ArmSim& arm, const Eigen::Isometry3d& world_T_cam, Eigen::VectorXd seed);

// Mean RMS image error over samples with t ≥ from_s, or -1 if the tag was out of view then.
double steadyStateErrorPx(const RunResult& result, double from_s);

// Per-step CSV (time, state, features, errors, twist, camera and tag poses, joints).
void writeRunLog(const std::string& path, const RunResult& result, const GeometryTables& geometry,
                 const Scenario& scenario);

// The oracle's demonstrations: one run per scenario.demonstration_starts, controller forced to the
// oracle, one sample per delivered camera frame.
model_export::Demonstrations recordDemonstrations(const Scenario& scenario, const ModelView& model,
                                                  const std::string& urdf_path);

}  // namespace ilvs::sim
