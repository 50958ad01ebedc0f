#include "visp_controller.hpp"

#include <dlfcn.h>
#include <unistd.h>

#include <cstdlib>
#include <stdexcept>
#include <system_error>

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

// Opened once per process and kept: its tasks' code lives in it.
VispServoFactory openFactory() {
  static VispServoFactory factory = nullptr;
  static std::string failure;
  static bool tried = false;
  if (!tried) {
    tried = true;
    std::string candidates[3];
    if (const char* env = std::getenv("ILVS_VISP_PLUGIN")) {
      candidates[0] = env;
    } else {
      candidates[0] = executableDir() + "/" + kPluginFile;
      candidates[1] = vispPluginPath();
    }
    for (const std::string& path : candidates) {
      if (path.empty()) continue;
      void* handle = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
      if (handle == nullptr) {
        failure += std::string(failure.empty() ? "" : "; ") + dlerror();
        continue;
      }
      factory = reinterpret_cast<VispServoFactory>(dlsym(handle, kVispServoFactorySymbol));
      if (factory != nullptr) break;
      failure += "; " + path + " has no " + kVispServoFactorySymbol;
    }
  }
  if (factory == nullptr) {
    throw std::runtime_error("the ViSP controller's plugin " + std::string(kPluginFile) + " cannot be opened (" +
                             failure + "). " + kInstallHint);
  }
  return factory;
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
  const VispServoFactory factory = openFactory();
  char error[512] = "";
  VispServo* servo = factory(config, error, sizeof error);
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
  };
  auto held = std::make_shared<Held>();
  return [servo, held, control_rate_hz](std::uint64_t, const FeatureSet* features, ControllerState* reported) {
    if (features != nullptr) {
      Features8d s_px;
      for (int i = 0; i < kFeatureDim; ++i) s_px(i) = features->corners_px[i];
      held->desired = servo->command(s_px).cast<Scalar>();
      held->seen = true;
    }
    held->output = limitOutput(held->desired, held->output, pandaCartesianLimits(), Scalar(1.0 / control_rate_hz));
    if (reported != nullptr) *reported = held->seen ? ControllerState::kServoing : ControllerState::kWaitingForFeatures;
    return Twist6d(held->output.velocity.cast<double>());
  };
}

}  // namespace ilvs::sim
