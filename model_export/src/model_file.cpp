#include "model_file.hpp"

#include <cmath>
#include <fstream>
#include <sstream>

#include <Eigen/Cholesky>

namespace ilvs::model_export {

namespace {

using nlohmann::json;

class Field {
 public:
  Field(const std::string& file, const json& value, std::string path) : file_(file), value_(value), path_(std::move(path)) {}
  [[noreturn]] void fail(const std::string& message) const {
    throw FormatError(file_ + ": " + (path_.empty() ? "" : path_ + ": ") + message);
  }
  Field at(const std::string& key) const {
    if (!value_.is_object()) fail("expected an object");
    const auto it = value_.find(key);
    if (it == value_.end()) Field(file_, value_, join(key)).fail("missing");
    return Field(file_, *it, join(key));
  }
  bool has(const std::string& key) const { return value_.is_object() && value_.contains(key); }
  Field at(std::size_t index) const { return Field(file_, value_.at(index), path_ + "[" + std::to_string(index) + "]"); }
  std::size_t arraySize(std::size_t expected) const {
    if (!value_.is_array()) fail("expected an array");
    if (expected != 0 && value_.size() != expected) {
      fail("expected " + std::to_string(expected) + " entries, got " + std::to_string(value_.size()));
    }
    return value_.size();
  }
  double number() const {
    if (!value_.is_number()) fail("expected a number");
    const double v = value_.get<double>();
    if (!std::isfinite(v)) fail("not finite");
    return v;
  }
  long integer() const {
    if (!value_.is_number_integer()) fail("expected a whole number");
    return value_.get<long>();
  }
  std::string text() const {
    if (!value_.is_string()) fail("expected a string");
    return value_.get<std::string>();
  }
  Eigen::VectorXd vector(std::size_t size) const {
    arraySize(size);
    Eigen::VectorXd v(static_cast<Eigen::Index>(size));
    for (std::size_t i = 0; i < size; ++i) v(static_cast<Eigen::Index>(i)) = at(i).number();
    return v;
  }
  Eigen::MatrixXd matrix(std::size_t rows, std::size_t cols) const {
    arraySize(rows);
    Eigen::MatrixXd m(static_cast<Eigen::Index>(rows), static_cast<Eigen::Index>(cols));
    for (std::size_t r = 0; r < rows; ++r) m.row(static_cast<Eigen::Index>(r)) = at(r).vector(cols).transpose();
    return m;
  }
  const json& raw() const { return value_; }

 private:
  std::string join(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }
  const std::string& file_;
  const json& value_;
  std::string path_;
};

json vectorJson(const Eigen::VectorXd& v) { return json(std::vector<double>(v.data(), v.data() + v.size())); }

json matrixJson(const Eigen::MatrixXd& m) {
  json rows = json::array();
  for (Eigen::Index r = 0; r < m.rows(); ++r) rows.push_back(vectorJson(m.row(r).transpose()));
  return rows;
}

// A GMM in scikit-learn's layout (weights, means, covariances, full) and its standardization
// ("scaling": shift, scale), `dim` dimensions, under `at` (the file's root, or its ILVS+ section).
void parseGmm(const Field& at, std::size_t dim, Gmm& gmm, Scaling& scaling) {
  if (at.at("covariance_type").text() != "full") at.at("covariance_type").fail("only \"full\" is supported");
  const Field weights = at.at("weights");
  const std::size_t k = weights.arraySize(0);
  if (k == 0) weights.fail("at least one component is needed");
  if (k > static_cast<std::size_t>(kGmrMaxComponents)) {
    weights.fail(std::to_string(k) + " components; the firmware holds at most " + std::to_string(kGmrMaxComponents));
  }
  gmm.weights = weights.vector(k);
  for (std::size_t i = 0; i < k; ++i) {
    if (!(gmm.weights(static_cast<Eigen::Index>(i)) > 0)) weights.at(i).fail("weights must be positive");
  }
  if (std::abs(gmm.weights.sum() - 1.0) > 1e-6) weights.fail("weights must sum to 1");
  const Field means = at.at("means");
  const Field covariances = at.at("covariances");
  means.arraySize(k);
  covariances.arraySize(k);
  for (std::size_t i = 0; i < k; ++i) {
    gmm.means.push_back(means.at(i).vector(dim));
    const Eigen::MatrixXd cov = covariances.at(i).matrix(dim, dim);
    if (!cov.isApprox(cov.transpose(), 1e-9)) covariances.at(i).fail("not symmetric");
    if (Eigen::LLT<Eigen::MatrixXd>(cov).info() != Eigen::Success) covariances.at(i).fail("not positive definite");
    gmm.covariances.push_back(cov);
  }
  const Field scale_field = at.at("scaling");
  scaling.shift = scale_field.at("shift").vector(dim);
  scaling.scale = scale_field.at("scale").vector(dim);
  for (std::size_t i = 0; i < dim; ++i) {
    if (!(scaling.scale(static_cast<Eigen::Index>(i)) > 0)) scale_field.at("scale").at(i).fail("scales must be positive");
  }
}

void gmmJson(const Gmm& gmm, const Scaling& scaling, json& document) {
  document["covariance_type"] = "full";
  document["n_components"] = gmm.components();
  document["weights"] = vectorJson(gmm.weights);
  document["means"] = json::array();
  document["covariances"] = json::array();
  for (int k = 0; k < gmm.components(); ++k) {
    document["means"].push_back(vectorJson(gmm.means[static_cast<std::size_t>(k)]));
    document["covariances"].push_back(matrixJson(gmm.covariances[static_cast<std::size_t>(k)]));
  }
  document["scaling"] = {{"shift", vectorJson(scaling.shift)}, {"scale", vectorJson(scaling.scale)}};
}

template <std::size_t N> void positiveNumbers(const Field& field, double (&out)[N]) {
  const Eigen::VectorXd v = field.vector(N);
  for (std::size_t i = 0; i < N; ++i) {
    out[i] = v(static_cast<Eigen::Index>(i));
    if (!(out[i] > 0)) field.at(i).fail("must be positive");
  }
}

IlvsPlusModel parsePlus(const Field& at) {
  IlvsPlusModel plus;
  parseGmm(at, kPlusJointDim, plus.gmm, plus.scaling);
  const Field filters = at.at("filters");
  positiveNumbers(filters.at("fast_process_noise"), plus.tables.fast_process_noise);
  positiveNumbers(filters.at("slow_process_noise"), plus.tables.slow_process_noise);
  positiveNumbers(filters.at("measurement_variance"), plus.tables.measurement_variance);
  plus.tables.error_gain = at.at("error_gain").number();
  if (!(plus.tables.error_gain >= 0)) at.at("error_gain").fail("must not be negative");
  const Field fade = at.at("fade");
  plus.tables.fade_full_log_density = fade.at("full_log_density").number();
  plus.tables.fade_zero_log_density = fade.at("zero_log_density").number();
  if (!(plus.tables.fade_full_log_density > plus.tables.fade_zero_log_density)) {
    fade.fail("full_log_density must be above zero_log_density");
  }
  // Optional (models trained before the sensor estimate): x = (ε, Δ) raw, any sensor.
  const std::pair<const char*, double*> flags[] = {{"input_normalized", &plus.tables.input_normalized},
                                                   {"estimate_noise", &plus.tables.estimate_noise},
                                                   {"delay_update", &plus.tables.delay_update}};
  for (const auto& [key, flag] : flags) {
    *flag = 0;
    if (!at.has(key)) continue;
    const Field field = at.at(key);
    if (!field.raw().is_boolean()) field.fail("must be true or false");
    *flag = field.raw().get<bool>() ? 1 : 0;
  }
  for (double* range : {plus.tables.sensor_noise_px, plus.tables.sensor_latency_s, plus.tables.sensor_period_s}) {
    range[0] = 0;
    range[1] = 1e6;
  }
  if (at.has("sensor")) {
    const Field sensor = at.at("sensor");
    const std::pair<const char*, double*> ranges[] = {{"noise_px", plus.tables.sensor_noise_px},
                                                      {"latency_s", plus.tables.sensor_latency_s},
                                                      {"period_s", plus.tables.sensor_period_s}};
    for (const auto& [key, range] : ranges) {
      const Field field = sensor.at(key);
      const Eigen::VectorXd v = field.vector(2);
      if (!(v(0) >= 0 && v(1) >= v(0) && v(1) <= 1e6)) field.fail("must be [low, high] with 0 <= low <= high <= 1e6");
      range[0] = v(0);
      range[1] = v(1);
    }
  }
  if (at.has("training")) plus.training = at.at("training").raw();
  return plus;
}

json plusJson(const IlvsPlusModel& plus) {
  json section;
  section["input"] = plus.tables.input_normalized != 0
                         ? "epsilon / sqrt(r) (6), Delta / sqrt(p_dd of the fast filter) (6): in units of the noise"
                         : "epsilon (6), Delta = fast - slow motion estimate (6)";
  section["output"] = "tau: trust in the slow estimate, fast error^2 / (fast error^2 + slow error^2) against the truth";
  gmmJson(plus.gmm, plus.scaling, section);
  const auto& t = plus.tables;
  section["filters"] = {{"fast_process_noise", std::vector<double>(std::begin(t.fast_process_noise), std::end(t.fast_process_noise))},
                        {"slow_process_noise", std::vector<double>(std::begin(t.slow_process_noise), std::end(t.slow_process_noise))},
                        {"measurement_variance",
                         std::vector<double>(std::begin(t.measurement_variance), std::end(t.measurement_variance))}};
  section["error_gain"] = t.error_gain;
  section["fade"] = {{"full_log_density", t.fade_full_log_density}, {"zero_log_density", t.fade_zero_log_density}};
  section["input_normalized"] = t.input_normalized != 0;
  section["estimate_noise"] = t.estimate_noise != 0;
  section["delay_update"] = t.delay_update != 0;
  section["sensor"] = {{"noise_px", {t.sensor_noise_px[0], t.sensor_noise_px[1]}},
                       {"latency_s", {t.sensor_latency_s[0], t.sensor_latency_s[1]}},
                       {"period_s", {t.sensor_period_s[0], t.sensor_period_s[1]}}};
  section["training"] = plus.training;
  return section;
}

}  // namespace

ModelFile parseModelFile(const std::string& text, const std::string& name) {
  json document;
  try {
    document = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for a number beyond double (1e400)
    throw FormatError(name + ": not valid JSON: " + e.what());
  }
  const Field root(name, document, "");
  if (root.at("format").text() != kModelFormat) root.at("format").fail(std::string("expected \"") + kModelFormat + "\"");
  if (root.at("format_version").integer() != kModelFileVersion) {
    root.at("format_version").fail("this tool reads version " + std::to_string(kModelFileVersion));
  }
  ModelFile model;
  const long version = root.at("model_version").integer();
  if (version < 0 || version > 0xFFFFFFFFL) root.at("model_version").fail("must fit in 32 bits");
  model.model_version = static_cast<std::uint32_t>(version);
  parseGmm(root, kJointDim, model.gmm, model.scaling);

  const Field meta = root.at("metadata");
  DemoMetadata& m = model.metadata;
  m.lambda = meta.at("lambda").number();
  m.depth_m = meta.at("depth_m").number();
  if (!(m.lambda > 0)) meta.at("lambda").fail("must be positive");
  if (!(m.depth_m > 0)) meta.at("depth_m").fail("must be positive");
  const Field camera = meta.at("camera_px");
  const Eigen::VectorXd c = camera.vector(6);
  const double values[6] = {c(0), c(1), c(2), c(3), c(4), c(5)};
  const std::string wrong = cameraFromValues(values, m.camera);
  if (!wrong.empty()) camera.fail(wrong);
  m.desired_px = meta.at("desired_px").vector(kFeatureDim);
  m.tag_size_m = meta.has("tag_size_m") ? meta.at("tag_size_m").number() : 0.0;
  if (meta.has("source")) m.source = meta.at("source").text();
  if (root.has("training")) {
    const Field training = root.at("training");
    if (training.has("data_sha256")) training.at("data_sha256").text();  // compile copies it into the header
    model.training = training.raw();
  }
  if (root.has("ilvs_plus")) model.plus = parsePlus(root.at("ilvs_plus"));
  return model;
}

ModelFile readModelFile(const std::string& path) { return parseModelFile(readTextFile(path), path); }

json toJson(const ModelFile& model) {
  json document;
  document["format"] = kModelFormat;
  document["format_version"] = kModelFileVersion;
  document["model_version"] = model.model_version;
  gmmJson(model.gmm, model.scaling, document);
  const DemoMetadata& m = model.metadata;
  document["metadata"] = {
      {"lambda", m.lambda},
      {"depth_m", m.depth_m},
      {"camera_px", {m.camera.fx_px, m.camera.fy_px, m.camera.cx_px, m.camera.cy_px, m.camera.width_px, m.camera.height_px}},
      {"desired_px", vectorJson(m.desired_px)},
  };
  if (m.tag_size_m > 0) document["metadata"]["tag_size_m"] = m.tag_size_m;
  if (!m.source.empty()) document["metadata"]["source"] = m.source;
  document["training"] = model.training;
  if (model.plus) document["ilvs_plus"] = plusJson(*model.plus);
  return document;
}

void writeModelFile(const std::string& path, const ModelFile& model) {
  std::ofstream out(path, std::ios::binary);
  out << toJson(model).dump(1) << "\n";
  if (!out) throw FormatError(path + ": cannot write");
}

}  // namespace ilvs::model_export
