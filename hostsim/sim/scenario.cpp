#include "scenario.hpp"

#include <cmath>
#include <fstream>
#include <set>
#include <sstream>

#include <toml++/toml.h>

namespace ilvs::sim {

namespace {

std::string where(const std::string& file, const toml::node& node, const std::string& key) {
  const auto line = node.source().begin.line;
  return file + ":" + std::to_string(line) + ": " + key + ": ";
}

class Table {
 public:
  Table(const std::string& file, const toml::table& table, std::string path)
      : file_(file), table_(table), path_(std::move(path)) {}

  // Throws for any key not in `known`.
  void allowOnly(const std::set<std::string>& known) const {
    for (const auto& [key, node] : table_) {
      if (!known.count(std::string(key.str()))) {
        std::string list;
        for (const auto& k : known) list += (list.empty() ? "" : ", ") + k;
        throw ScenarioError(where(file_, node, full(std::string(key.str()))) + "unknown key (known: " + list + ")");
      }
    }
  }
  bool has(const std::string& key) const { return table_.contains(key); }
  double number(const std::string& key, double fallback, bool positive = false, bool non_negative = false) const {
    const toml::node* node = table_.get(key);
    if (node == nullptr) return fallback;
    std::optional<double> value = node->value<double>();
    if (!value || !std::isfinite(*value)) fail(*node, key, "expected a finite number");
    if (positive && !(*value > 0)) fail(*node, key, "must be positive");
    if (non_negative && !(*value >= 0)) fail(*node, key, "must not be negative");
    return *value;
  }
  // A finite number in [min, max], else an error naming the range ("must be in [0, 0.05] s").
  double numberIn(const std::string& key, double fallback, double min, double max, const std::string& unit) const {
    const double value = number(key, fallback);
    if (!(value >= min && value <= max)) {
      std::ostringstream range;
      range << "must be in [" << min << ", " << max << "]" << (unit.empty() ? "" : " ") << unit;
      fail(*table_.get(key), key, range.str());
    }
    return value;
  }
  std::int64_t integer(const std::string& key, std::int64_t fallback, std::int64_t min, std::int64_t max) const {
    const toml::node* node = table_.get(key);
    if (node == nullptr) return fallback;
    // is_integer() first: toml++ 3.3 casts a float to int64 before its range check (UB for 1e308).
    const auto value = node->is_integer() ? node->value<std::int64_t>() : std::nullopt;
    if (!value) fail(*node, key, "expected a whole number");
    if (*value < min || *value > max) fail(*node, key, "must be in " + std::to_string(min) + ".." + std::to_string(max));
    return *value;
  }
  std::string text(const std::string& key, const std::string& fallback) const {
    const toml::node* node = table_.get(key);
    if (node == nullptr) return fallback;
    if (!node->is_string()) fail(*node, key, "expected a string");
    return *node->value<std::string>();
  }
  template <int N> Eigen::Matrix<double, N, 1> vector(const std::string& key, const Eigen::Matrix<double, N, 1>& fallback,
                                                      bool required = false) const {
    const toml::node* node = table_.get(key);
    if (node == nullptr) {
      if (required) throw ScenarioError(file_ + ": " + full(key) + ": missing");
      return fallback;
    }
    return vectorOf<N>(*node, key);
  }
  template <int N> Eigen::Matrix<double, N, 1> vectorOf(const toml::node& node, const std::string& key) const {
    const toml::array* array = node.as_array();
    if (array == nullptr || array->size() != N) fail(node, key, "expected an array of " + std::to_string(N) + " numbers");
    Eigen::Matrix<double, N, 1> v;
    for (int i = 0; i < N; ++i) {
      const auto value = (*array)[static_cast<std::size_t>(i)].value<double>();
      if (!value || !std::isfinite(*value)) fail(node, key, "element " + std::to_string(i) + " is not a finite number");
      v(i) = *value;
    }
    return v;
  }
  Table sub(const std::string& key) const {
    const toml::node* node = table_.get(key);
    static const toml::table empty;
    if (node == nullptr) return Table(file_, empty, full(key));
    if (!node->is_table()) fail(*node, key, "expected a table");
    return Table(file_, *node->as_table(), full(key));
  }
  const toml::array* array(const std::string& key) const {
    const toml::node* node = table_.get(key);
    if (node == nullptr) return nullptr;
    if (!node->is_array_of_tables()) fail(*node, key, "expected an array of tables ([[" + full(key) + "]])");
    return node->as_array();
  }
  [[noreturn]] void fail(const toml::node& node, const std::string& key, const std::string& message) const {
    throw ScenarioError(where(file_, node, full(key)) + message);
  }
  const std::string& file() const { return file_; }
  const std::string& path() const { return path_; }
  std::string full(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }

 private:
  const std::string& file_;
  const toml::table& table_;
  std::string path_;
};

}  // namespace

const char* toString(ControllerKind kind) {
  switch (kind) {
    case ControllerKind::kOracle: return "oracle";
    case ControllerKind::kIbvs: return "ibvs";
    case ControllerKind::kIntegral: return "pi";
    case ControllerKind::kIlvs: return "ilvs";
    case ControllerKind::kKalman: return "kf";
    case ControllerKind::kIlvsPlus: return "ilvs-plus";
    case ControllerKind::kVisp: return "visp";
  }
  return "unknown";
}

CompensationMode compensationModeOf(ControllerKind kind) {
  switch (kind) {
    case ControllerKind::kIbvs: return CompensationMode::kNone;
    case ControllerKind::kIntegral: return CompensationMode::kIntegral;
    case ControllerKind::kKalman: return CompensationMode::kKalman;
    case ControllerKind::kIlvsPlus: return CompensationMode::kIlvsPlus;
    case ControllerKind::kVisp: return CompensationMode::kNone;
    case ControllerKind::kIlvs:
    case ControllerKind::kOracle: break;
  }
  return CompensationMode::kGmr;
}

bool runsInSimulation(ControllerKind kind) { return kind == ControllerKind::kOracle || kind == ControllerKind::kVisp; }

Scenario parseScenario(const std::string& text, const std::string& name) {
  toml::table document;
  try {
    document = toml::parse(text, name);
  } catch (const toml::parse_error& e) {
    throw ScenarioError(name + ":" + std::to_string(e.source().begin.line) + ": " + std::string(e.description()));
  }
  const Table root(name, document, "");
  root.allowOnly({"name", "description", "duration_s", "seed", "arm", "conveyor", "camera", "controller", "demonstrations"});
  Scenario s;
  s.name = root.text("name", name);
  s.description = root.text("description", "");
  s.duration_s = root.number("duration_s", s.duration_s, true);
  s.seed = static_cast<std::uint64_t>(root.integer("seed", 1, 0, INT64_MAX));

  const Table arm = root.sub("arm");
  arm.allowOnly({"q0"});
  s.q0 = arm.vector<7>("q0", s.q0, true);

  const Table belt = root.sub("conveyor");
  belt.allowOnly({"speed_mps", "ramp_s", "direction", "start_m", "tag_yaw_deg", "speed_changes", "displacements"});
  s.tag_yaw_rad = belt.number("tag_yaw_deg", 0) * 3.14159265358979323846 / 180.0;
  if (!std::isfinite(s.tag_yaw_rad)) throw ScenarioError(name + ": conveyor.tag_yaw_deg: too large to be an angle");
  s.conveyor.speed_mps = belt.number("speed_mps", s.conveyor.speed_mps, false, true);
  s.conveyor.ramp_s = belt.number("ramp_s", s.conveyor.ramp_s, false, true);
  const Eigen::Vector3d direction = belt.vector<3>("direction", s.conveyor.direction);
  if (!(direction.cwiseAbs().maxCoeff() > 0)) throw ScenarioError(name + ": conveyor.direction: must not be zero");
  s.conveyor.direction = direction.stableNormalized();  // normalized() under- or overflows beyond ~1e±154
  s.conveyor.start_m = belt.vector<3>("start_m", s.conveyor.start_m, true);
  if (const toml::array* changes = belt.array("speed_changes")) {
    for (const toml::node& node : *changes) {
      const Table change(name, *node.as_table(), "conveyor.speed_changes");
      change.allowOnly({"time_s", "speed_mps", "ramp_s"});
      SpeedChange c;
      c.time_s = change.number("time_s", -1, false, true);
      if (!change.has("time_s") || !change.has("speed_mps")) {
        throw ScenarioError(name + ": conveyor.speed_changes: each needs time_s and speed_mps");
      }
      c.speed_mps = change.number("speed_mps", 0, false, true);
      c.ramp_s = change.number("ramp_s", 0, false, true);
      if (!s.conveyor.speed_changes.empty() && c.time_s < s.conveyor.speed_changes.back().time_s) {
        throw ScenarioError(name + ": conveyor.speed_changes: time_s must not decrease");
      }
      s.conveyor.speed_changes.push_back(c);
    }
  }
  if (const toml::array* events = belt.array("displacements")) {
    for (const toml::node& node : *events) {
      const Table event(name, *node.as_table(), "conveyor.displacements");
      event.allowOnly({"time_s", "offset_m"});
      SuddenDisplacement d;
      d.time_s = event.number("time_s", 0, false, true);
      d.offset_m = event.vector<3>("offset_m", d.offset_m, true);
      s.conveyor.displacements.push_back(d);
    }
  }

  const Table camera = root.sub("camera");
  camera.allowOnly({"rate_hz", "latency_s", "source", "pixel_noise_px", "decimate", "threads", "supersample",
                    "image_noise", "exposure_s", "exposure_samples"});
  s.camera.rate_hz = camera.number("rate_hz", s.camera.rate_hz, true);
  s.camera.latency_s = camera.number("latency_s", s.camera.latency_s, false, true);
  const std::string source = camera.text("source", "ideal");
  if (source == "ideal") {
    s.camera.source = FeatureSource::kIdeal;
  } else if (source == "rendered") {
    s.camera.source = FeatureSource::kRendered;
  } else {
    throw ScenarioError(name + ": camera.source: '" + source + "' is neither \"ideal\" nor \"rendered\"");
  }
  s.camera.pixel_noise_px = camera.number("pixel_noise_px", 0, false, true);
  s.camera.decimate = camera.number("decimate", s.camera.decimate, true);
  s.camera.threads = static_cast<int>(camera.integer("threads", s.camera.threads, 1, 64));
  s.camera.supersample = static_cast<int>(camera.integer("supersample", s.camera.supersample, 1, 16));
  s.camera.image_noise = camera.number("image_noise", s.camera.image_noise, false, true);
  s.camera.exposure_s = camera.numberIn("exposure_s", s.camera.exposure_s, 0, 0.05, "s");
  s.camera.exposure_samples = static_cast<int>(camera.integer("exposure_samples", s.camera.exposure_samples, 0, 32));

  const Table controller = root.sub("controller");
  controller.allowOnly({"kind", "lambda", "integral_gain", "rate_hz", "adaptive_gain"});
  const std::string kind = controller.text("kind", "ilvs");
  if (kind == "oracle") {
    s.controller.kind = ControllerKind::kOracle;
  } else if (kind == "ibvs") {
    s.controller.kind = ControllerKind::kIbvs;
  } else if (kind == "pi") {
    s.controller.kind = ControllerKind::kIntegral;
  } else if (kind == "ilvs") {
    s.controller.kind = ControllerKind::kIlvs;
  } else if (kind == "kf") {
    s.controller.kind = ControllerKind::kKalman;
  } else if (kind == "ilvs-plus") {
    s.controller.kind = ControllerKind::kIlvsPlus;
  } else if (kind == "visp") {
    s.controller.kind = ControllerKind::kVisp;
  } else {
    throw ScenarioError(name + ": controller.kind: '" + kind +
                        "' is not one of oracle, ibvs, pi, kf, ilvs, ilvs-plus, visp");
  }
  s.controller.lambda = controller.number("lambda", s.controller.lambda, true);
  s.controller.integral_gain = controller.number("integral_gain", s.controller.integral_gain, true);
  s.controller.rate_hz = controller.number("rate_hz", s.controller.rate_hz, true);
  if (controller.has("adaptive_gain")) {
    const std::string key = name + ": controller.adaptive_gain: ";
    if (s.controller.kind != ControllerKind::kVisp) throw ScenarioError(key + "only the ViSP controller (kind = \"visp\") has one");
    const Eigen::Vector3d gain = controller.vector<3>("adaptive_gain", Eigen::Vector3d::Zero());
    if (!(gain(1) > 0) || !(gain(0) >= gain(1)) || !(gain(2) >= 0)) {
      throw ScenarioError(key + "expected [gain at zero, gain at infinity, slope at zero] with 0 < the second <= the first "
                                "and the slope >= 0");
    }
    s.controller.adaptive_gain = std::array<double, 3>{gain(0), gain(1), gain(2)};
  }

  if (const toml::array* starts = root.array("demonstrations")) {
    for (const toml::node& node : *starts) {
      const Table start(name, *node.as_table(), "demonstrations");
      start.allowOnly({"q0"});
      s.demonstration_starts.push_back(start.vector<7>("q0", JointVector::Zero(), true));
    }
  }
  return s;
}

Scenario readScenario(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw ScenarioError(path + ": cannot open");
  std::ostringstream text;
  text << in.rdbuf();
  return parseScenario(text.str(), path);
}

}  // namespace ilvs::sim
