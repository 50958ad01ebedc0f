#include "visp_controller.hpp"

#include <dlfcn.h>
#include <unistd.h>

#include <cstdlib>
#include <stdexcept>
#include <vector>

#include "ilvs/limits.hpp"

namespace ilvs::sim {

namespace {

constexpr const char* kPluginFile = "libilvs_visp_servo.so";
constexpr const char* kInstallHint = "ViSP's packages come with `bash toolchain/install-deps.sh` (libvisp-dev); "
                                     "the plugin is built with the host preset";

std::string executableDir() {
  char path[4096];
  const ssize_t n = readlink("/proc/self/exe", path, sizeof path - 1);
  if (n <= 0) return {};
  std::string exe(path, static_cast<std::size_t>(n));
  return exe.substr(0, exe.rfind('/'));
}

struct OpenedPlugin {
  VispServoFactory factory = nullptr;
  std::string failure;  // why not, when factory is null
};

OpenedPlugin openPlugin() {
  OpenedPlugin opened;
  std::vector<std::string> candidates;
  if (const char* env = std::getenv("ILVS_VISP_PLUGIN")) {
    candidates.push_back(env);
  } else {
    candidates.push_back(executableDir() + "/" + kPluginFile);
    if (!vispPluginPath().empty()) candidates.push_back(vispPluginPath());
  }
  for (const std::string& path : candidates) {
    void* handle = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
    if (handle == nullptr) {
      opened.failure += std::string(opened.failure.empty() ? "" : "; ") + dlerror();
      continue;
    }
    opened.factory = reinterpret_cast<VispServoFactory>(dlsym(handle, kVispServoFactorySymbol));
    if (opened.factory != nullptr) break;
    opened.failure += "; " + path + " has no " + kVispServoFactorySymbol;
  }
  return opened;
}

// Opened once per process (the experiments build tasks from several threads) and kept open: its
// tasks' code lives in it.
VispServoFactory factory() {
  static const OpenedPlugin opened = openPlugin();
  if (opened.factory == nullptr) {
    throw std::runtime_error("the ViSP controller's plugin " + std::string(kPluginFile) + " cannot be opened (" +
                             opened.failure + "). " + kInstallHint);
  }
  return opened.factory;
}

}  // namespace

AdaptiveGain defaultVispAdaptiveGain() { return {30.0, 2.0, 1200.0}; }

std::string vispPluginPath() {
#ifdef ILVS_VISP_PLUGIN_PATH
  return ILVS_VISP_PLUGIN_PATH;
#else
  return {};
#endif
}

std::unique_ptr<VispServo> makeVispServo(const VispServoConfig& config) {
  char error[512] = "";
  VispServo* servo = factory()(config, error, sizeof error);
  if (servo == nullptr) throw std::runtime_error(std::string("the ViSP controller: ") + error);
  return std::unique_ptr<VispServo>(servo);
}

VispServoConfig vispServoConfig(const GeometryTables& geometry, const AdaptiveGain& gain) {
  VispServoConfig config;
  config.camera = {geometry.camera.fx_px, geometry.camera.fy_px, geometry.camera.cx_px, geometry.camera.cy_px,
                   geometry.camera.width_px, geometry.camera.height_px};
  for (int i = 0; i < kFeatureDim; ++i) config.desired_px[i] = geometry.desired_px[i];
  config.depth_m = geometry.depth_m;
  config.gain = gain;
  return config;
}

Policy vispPolicy(std::shared_ptr<VispServo> servo, double control_rate_hz) {
  struct Held {
    OutputState output;
    Twist desired = Twist::Zero();
    bool seen = false;
    bool faulted = false;  // the last set's twist was not finite
  };
  auto held = std::make_shared<Held>();
  return [servo, held, control_rate_hz](std::uint64_t, const FeatureSet* features, ControllerState* reported) {
    if (features != nullptr) {
      Features8d s_px;
      for (int i = 0; i < kFeatureDim; ++i) s_px(i) = features->corners_px[i];
      const Twist6d twist = servo->command(s_px);
      // A set ViSP cannot make a finite twist of (non-finite corners): stop, as the firmware would.
      held->faulted = !twist.allFinite();
      held->desired = held->faulted ? Twist::Zero() : Twist(twist.cast<Scalar>());
      held->seen = true;
    }
    held->output = limitOutput(held->desired, held->output, pandaCartesianLimits(), Scalar(1.0 / control_rate_hz));
    if (reported != nullptr) {
      *reported = held->faulted ? ControllerState::kSafeStop
                  : held->seen  ? ControllerState::kServoing
                                : ControllerState::kWaitingForFeatures;
    }
    return Twist6d(held->output.velocity.cast<double>());
  };
}

}  // namespace ilvs::sim
