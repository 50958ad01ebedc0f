#include "model_codegen.hpp"

#include <cmath>
#include <cstdio>

#include <Eigen/Cholesky>
#include <sstream>

namespace ilvs::codegen {

namespace {

std::string literal(double value) {
  char buffer[40];
  std::snprintf(buffer, sizeof buffer, "%.9g", static_cast<double>(static_cast<float>(value)));
  std::string text(buffer);
  if (text.find_first_of(".eEn") == std::string::npos) text += ".0";
  return text;
}

template <int N> std::string row(const double (&values)[N]) {
  std::string text = "{";
  for (int i = 0; i < N; ++i) text += (i ? ", " : "") + literal(values[i]);
  return text + "}";
}

template <int R, int C> std::string matrix(const double (&values)[R][C], const std::string& indent) {
  std::string text = "{";
  for (int r = 0; r < R; ++r) text += (r ? ",\n" + indent + " " : "") + row(values[r]);
  return text + "}";
}

template <typename T, int N> void toFloat(const double (&in)[N], T (&out)[N]) {
  for (int i = 0; i < N; ++i) out[i] = static_cast<T>(static_cast<float>(in[i]));
}
template <typename T, int R, int C> void toFloat(const double (&in)[R][C], T (&out)[R][C]) {
  for (int r = 0; r < R; ++r) toFloat(in[r], out[r]);
}

}  // namespace

template <int In, int Out>
bool precomputeGmrOf(const GmmJointT<In, Out>& gmm, std::vector<GmrComponentT<double, In, Out>>& components,
                     std::string* error) {
  const std::size_t k_count = gmm.weights.size();
  auto fail = [error](const std::string& why) {
    if (error != nullptr) *error = why;
    return false;
  };
  if (k_count == 0 || gmm.means.size() != k_count || gmm.covariances.size() != k_count) {
    return fail("weights, means and covariances must have the same, non-zero count");
  }
  if (k_count > static_cast<std::size_t>(kGmrMaxComponents)) return fail("more components than kGmrMaxComponents");
  components.clear();
  for (std::size_t k = 0; k < k_count; ++k) {
    using MatIn = Eigen::Matrix<double, In, In>;
    const MatIn s_ee = gmm.covariances[k].template topLeftCorner<In, In>();
    const Eigen::Matrix<double, Out, In> s_re = gmm.covariances[k].template bottomLeftCorner<Out, In>();
    const Eigen::LLT<MatIn> llt(s_ee);
    if (llt.info() != Eigen::Success || !(gmm.weights[k] > 0)) {
      return fail("component " + std::to_string(k) + ": Sigma_ee is not positive definite or its weight is not positive");
    }
    const MatIn chol = llt.matrixL();
    const MatIn inv_chol = chol.template triangularView<Eigen::Lower>().solve(MatIn::Identity());
    const Eigen::Matrix<double, Out, In> gain = llt.solve(s_re.transpose()).transpose();  // Σ_ρε Σ_εε⁻¹
    GmrComponentT<double, In, Out> c{};
    for (int r = 0; r < In; ++r) {
      c.input_mean[r] = gmm.means[k](r);
      for (int col = 0; col < In; ++col) c.input_inv_chol[col][r] = col <= r ? inv_chol(r, col) : 0.0;  // [col][row]
    }
    for (int r = 0; r < Out; ++r) {
      c.output_mean[r] = gmm.means[k](In + r);
      for (int col = 0; col < In; ++col) c.gain[col][r] = gain(r, col);
    }
    c.log_weight = std::log(gmm.weights[k]) - chol.diagonal().array().log().sum();  // log π − ½ log det Σ_εε
    components.push_back(c);
  }
  return true;
}
template bool precomputeGmrOf(const GmmJointT<kIlvsPlusInputDim, kIlvsPlusOutputDim>&, std::vector<PlusComponent>&, std::string*);

bool precomputeGmr(const GmmJoint& gmm, std::vector<GmrComponentT<double>>& components, std::string* error) {
  return precomputeGmrOf(gmm, components, error);
}

template <typename T, int In, int Out>
GmrTables<T, In, Out> roundToFloat(const GmrScalingT<double, In, Out>& scaling,
                                   const std::vector<GmrComponentT<double, In, Out>>& components) {
  GmrTables<T, In, Out> out;
  toFloat(scaling.input_shift, out.scaling.input_shift);
  toFloat(scaling.input_inv_scale, out.scaling.input_inv_scale);
  toFloat(scaling.output_shift, out.scaling.output_shift);
  toFloat(scaling.output_scale, out.scaling.output_scale);
  for (const auto& c : components) {
    GmrComponentT<T, In, Out> f{};
    toFloat(c.input_mean, f.input_mean);
    toFloat(c.input_inv_chol, f.input_inv_chol);
    f.log_weight = static_cast<T>(static_cast<float>(c.log_weight));
    toFloat(c.gain, f.gain);
    toFloat(c.output_mean, f.output_mean);
    out.components.push_back(f);
  }
  return out;
}
template GmrTables<float> roundToFloat(const GmrScalingT<double>&, const std::vector<GmrComponentT<double>>&);
template GmrTables<double> roundToFloat(const GmrScalingT<double>&, const std::vector<GmrComponentT<double>>&);
template GmrTables<float, kIlvsPlusInputDim, kIlvsPlusOutputDim> roundToFloat(const PlusScaling&, const std::vector<PlusComponent>&);
template GmrTables<double, kIlvsPlusInputDim, kIlvsPlusOutputDim> roundToFloat(const PlusScaling&, const std::vector<PlusComponent>&);

IlvsPlusTablesT<float> roundToFloat(const IlvsPlusTablesT<double>& tables) {
  IlvsPlusTablesT<float> out{};
  toFloat(tables.fast_process_noise, out.fast_process_noise);
  toFloat(tables.slow_process_noise, out.slow_process_noise);
  toFloat(tables.measurement_variance, out.measurement_variance);
  out.error_gain = static_cast<float>(tables.error_gain);
  out.fade_full_log_density = static_cast<float>(tables.fade_full_log_density);
  out.fade_zero_log_density = static_cast<float>(tables.fade_zero_log_density);
  out.input_normalized = static_cast<float>(tables.input_normalized);
  out.estimate_noise = static_cast<float>(tables.estimate_noise);
  out.delay_update = static_cast<float>(tables.delay_update);
  toFloat(tables.sensor_noise_px, out.sensor_noise_px);
  toFloat(tables.sensor_latency_s, out.sensor_latency_s);
  toFloat(tables.sensor_period_s, out.sensor_period_s);
  return out;
}

ModelViewT<float> FirmwareTables::view() const {
  ModelViewT<float> v;
  v.format_version = kModelFormatVersion;
  v.model_version = model_version;
  v.geometry = &geometry;
  if (!gmr.components.empty()) v.gmr = gmr.view();
  if (!plus_gmr.components.empty()) {
    v.plus_gmr = plus_gmr.view();
    v.plus = &plus;
  }
  v.crc32 = crc32;
  return v;
}

FirmwareTables toFirmwareTables(const ModelData& data) {
  FirmwareTables t;
  const auto& g = data.geometry;
  t.model_version = data.model_version;
  t.geometry.camera = {float(g.camera.fx_px), float(g.camera.fy_px), float(g.camera.cx_px), float(g.camera.cy_px),
                       g.camera.width_px, g.camera.height_px};
  toFloat(g.desired_px, t.geometry.desired_px);
  t.geometry.depth_m = float(g.depth_m);
  t.geometry.tag_size_m = float(g.tag_size_m);
  t.geometry.lambda = float(g.lambda);
  toFloat(g.lplus, t.geometry.lplus);
  t.gmr = roundToFloat<float>(data.gmr_scaling, data.gmr_components);
  if (!data.plus_components.empty()) {
    t.plus_gmr = roundToFloat<float>(data.plus_scaling, data.plus_components);
    t.plus = roundToFloat(data.plus);
  }
  t.crc32 = modelCrc(t.view());
  return t;
}

std::uint32_t tablesCrc(const ModelData& data) { return toFirmwareTables(data).crc32; }

std::string generateModelHeader(const ModelData& data, const std::string& name) {
  const auto& g = data.geometry;
  const std::string ind = "    ";
  const std::size_t k = data.gmr_components.size();
  char crc_text[16];
  std::snprintf(crc_text, sizeof crc_text, "0x%08Xu", tablesCrc(data));
  std::ostringstream out;
  out << "// Generated model tables. Do not edit: regenerate with `ilvs-export compile`\n"
      << "// (docs/model_export.md). The firmware recomputes kCrc32 at init and refuses to servo\n"
      << "// with tables that do not match it.\n";
  for (const auto& line : data.provenance) out << "// " << line << "\n";
  out << "#pragma once\n\n#include \"ilvs/model.hpp\"\n\n"
      << "// The layout these tables were written for; a firmware with another one must not compile them.\n"
      << "static_assert(ilvs::kModelFormatVersion == " << kModelFormatVersion << ", \"model table format changed: regenerate\");\n"
      << "static_assert(ilvs::kFeatureDim == " << kFeatureDim << " && ilvs::kTwistDim == " << kTwistDim
      << " && ilvs::kGmrDim == " << kGmrDim << ", \"feature or twist dimension changed: regenerate\");\n";
  if (k > 0) {
    out << "static_assert(" << k << " <= ilvs::kGmrMaxComponents, \"more GMR components than the firmware supports\");\n";
  }
  out << "\nnamespace ilvs::generated::" << name << " {\n\n"
      << "inline constexpr std::uint32_t kModelVersion = " << data.model_version << ";\n"
      << "inline constexpr int kComponents = " << k << ";\n"
      << "inline constexpr std::uint32_t kCrc32 = " << crc_text << ";\n\n"
      << "inline constexpr GeometryTables kGeometry = {\n"
      << "    {" << literal(g.camera.fx_px) << ", " << literal(g.camera.fy_px) << ", " << literal(g.camera.cx_px) << ", "
      << literal(g.camera.cy_px) << ", " << g.camera.width_px << ", " << g.camera.height_px
      << "},  // camera: fx, fy, cx, cy [px], width, height\n"
      << "    " << row(g.desired_px) << ",  // s* [px]\n"
      << "    " << literal(g.depth_m) << ",  // Z* [m]\n"
      << "    " << literal(g.tag_size_m) << ",  // tag size [m]\n"
      << "    " << literal(g.lambda) << ",  // lambda [1/s]\n"
      << "    " << matrix(g.lplus, ind) << ",  // L+ (6 x 8, row-major)\n"
      << "};\n\n";
  if (k > 0) {
    const auto& s = data.gmr_scaling;
    out << "inline constexpr GmrScaling kGmrScaling = {\n"
        << "    " << row(s.input_shift) << ",  // input shift\n    " << row(s.input_inv_scale) << ",  // input 1/scale\n    "
        << row(s.output_shift) << ",  // output shift\n    " << row(s.output_scale) << ",  // output scale\n};\n\n"
        << "// Per component: mean of eps, inverse Cholesky factor of Sigma_ee (column-major), log weight,\n"
        << "// regression matrix Sigma_re Sigma_ee^-1 (column-major), mean of rho.\n"
        << "inline constexpr GmrComponent kGmrComponents[kComponents] = {\n";
    for (const auto& c : data.gmr_components) {
      out << "    {" << row(c.input_mean) << ",\n     " << matrix(c.input_inv_chol, ind + " ") << ",\n     "
          << literal(c.log_weight) << ",\n     " << matrix(c.gain, ind + " ") << ",\n     " << row(c.output_mean)
          << "},\n";
    }
    out << "};\n\n";
  }
  const std::size_t plus_k = data.plus_components.size();
  if (plus_k > 0) {
    const auto& s = data.plus_scaling;
    const auto& p = data.plus;
    out << "// ILVS+ (model.hpp): its regression c(eps, Delta), 12 -> 6, and the filters and fade it was trained with.\n"
        << "static_assert(ilvs::kIlvsPlusInputDim == " << kIlvsPlusInputDim << " && " << plus_k
        << " <= ilvs::kGmrMaxComponents, \"ILVS+ layout changed: regenerate\");\n"
        << "inline constexpr int kPlusComponents = " << plus_k << ";\n"
        << "inline constexpr GmrScalingT<Scalar, kIlvsPlusInputDim, kIlvsPlusOutputDim> kPlusScaling = {\n"
        << "    " << row(s.input_shift) << ",  // input shift\n    " << row(s.input_inv_scale) << ",  // input 1/scale\n    "
        << row(s.output_shift) << ",  // output shift\n    " << row(s.output_scale) << ",  // output scale\n};\n\n"
        << "inline constexpr GmrComponentT<Scalar, kIlvsPlusInputDim, kIlvsPlusOutputDim> kPlusComponents_[kPlusComponents] = {\n";
    for (const auto& c : data.plus_components) {
      out << "    {" << row(c.input_mean) << ",\n     " << matrix(c.input_inv_chol, ind + " ") << ",\n     "
          << literal(c.log_weight) << ",\n     " << matrix(c.gain, ind + " ") << ",\n     " << row(c.output_mean)
          << "},\n";
    }
    out << "};\n\n"
        << "inline constexpr IlvsPlusTables kPlus = {\n"
        << "    " << row(p.fast_process_noise) << ",  // fast filter q\n"
        << "    " << row(p.slow_process_noise) << ",  // slow filter q\n"
        << "    " << row(p.measurement_variance) << ",  // r\n"
        << "    " << literal(p.error_gain) << ",  // kappa [1/s]\n"
        << "    " << literal(p.fade_full_log_density) << ",  // full weight from this log-density\n"
        << "    " << literal(p.fade_zero_log_density) << ",  // zero weight below this one\n"
        << "    " << literal(p.input_normalized) << ",  // 1: the trust's input in units of the noise\n"
        << "    " << literal(p.estimate_noise) << ",  // 1: r and q follow the estimated noise\n"
        << "    " << literal(p.delay_update) << ",  // 1: a set updates the filters at its age\n"
        << "    " << row(p.sensor_noise_px) << ",  // trained corner noise [px]\n"
        << "    " << row(p.sensor_latency_s) << ",  // trained set age [s]\n"
        << "    " << row(p.sensor_period_s) << ",  // trained camera period [s]\n"
        << "};\n\n";
  }
  out << "inline ModelView view() {\n"
      << "  ModelView model;\n"
      << "  model.format_version = kModelFormatVersion;\n"
      << "  model.model_version = kModelVersion;\n"
      << "  model.geometry = &kGeometry;\n";
  if (k > 0) out << "  model.gmr = {&kGmrScaling, kGmrComponents, kComponents};\n";
  if (plus_k > 0) {
    out << "  model.plus_gmr = {&kPlusScaling, kPlusComponents_, kPlusComponents};\n"
        << "  model.plus = &kPlus;\n";
  }
  out << "  model.crc32 = kCrc32;\n"
      << "  return model;\n}\n\n}  // namespace ilvs::generated::" << name << "\n";
  return out.str();
}

}  // namespace ilvs::codegen
