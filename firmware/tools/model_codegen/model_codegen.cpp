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

bool precomputeGmr(const GmmJoint& gmm, std::vector<GmrComponentT<double>>& components, std::string* error) {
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
    using Mat6 = Eigen::Matrix<double, 6, 6>;
    const Mat6 s_ee = gmm.covariances[k].topLeftCorner<6, 6>();
    const Mat6 s_re = gmm.covariances[k].bottomLeftCorner<6, 6>();
    const Eigen::LLT<Mat6> llt(s_ee);
    if (llt.info() != Eigen::Success || !(gmm.weights[k] > 0)) {
      return fail("component " + std::to_string(k) + ": Sigma_ee is not positive definite or its weight is not positive");
    }
    const Mat6 chol = llt.matrixL();
    const Mat6 inv_chol = chol.triangularView<Eigen::Lower>().solve(Mat6::Identity());
    const Mat6 gain = llt.solve(s_re.transpose()).transpose();  // Σ_ρε Σ_εε⁻¹
    GmrComponentT<double> c{};
    for (int r = 0; r < 6; ++r) {
      c.input_mean[r] = gmm.means[k](r);
      c.output_mean[r] = gmm.means[k](6 + r);
      for (int col = 0; col < 6; ++col) {  // tables are column-major: [col][row]
        c.input_inv_chol[col][r] = col <= r ? inv_chol(r, col) : 0.0;
        c.gain[col][r] = gain(r, col);
      }
    }
    c.log_weight = std::log(gmm.weights[k]) - chol.diagonal().array().log().sum();  // log π − ½ log det Σ_εε
    components.push_back(c);
  }
  return true;
}

template <typename T>
GmrTables<T> roundToFloat(const GmrScalingT<double>& scaling, const std::vector<GmrComponentT<double>>& components) {
  GmrTables<T> out;
  toFloat(scaling.input_shift, out.scaling.input_shift);
  toFloat(scaling.input_inv_scale, out.scaling.input_inv_scale);
  toFloat(scaling.output_shift, out.scaling.output_shift);
  toFloat(scaling.output_scale, out.scaling.output_scale);
  for (const auto& c : components) {
    GmrComponentT<T> f{};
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

std::uint32_t tablesCrc(const ModelData& data) {
  const auto& g = data.geometry;
  GeometryTablesT<float> geometry{};
  geometry.camera = {float(g.camera.fx_px), float(g.camera.fy_px), float(g.camera.cx_px), float(g.camera.cy_px),
                     g.camera.width_px, g.camera.height_px};
  toFloat(g.desired_px, geometry.desired_px);
  geometry.depth_m = float(g.depth_m);
  geometry.tag_size_m = float(g.tag_size_m);
  geometry.lambda = float(g.lambda);
  toFloat(g.lplus, geometry.lplus);
  const GmrTables<float> gmr = roundToFloat<float>(data.gmr_scaling, data.gmr_components);
  ModelViewT<float> view;
  view.format_version = kModelFormatVersion;
  view.model_version = data.model_version;
  view.geometry = &geometry;
  if (!gmr.components.empty()) view.gmr = gmr.view();
  return modelCrc(view);
}

std::string generateModelSource(const ModelData& data, const std::string& function_name,
                                const std::string& header_include) {
  const auto& g = data.geometry;
  const std::string ind = "    ";
  std::ostringstream out;
  out << "// Generated model tables. Do not edit: regenerate (see docs/firmware.md).\n";
  for (const auto& line : data.provenance) out << "// " << line << "\n";
  char crc_text[16];
  std::snprintf(crc_text, sizeof crc_text, "0x%08Xu", tablesCrc(data));
  out << "#include \"" << header_include << "\"\n\n"
      << "namespace ilvs {\n\nnamespace {\n\n"
      << "const GeometryTables kGeometry = {\n"
      << "    {" << literal(g.camera.fx_px) << ", " << literal(g.camera.fy_px) << ", " << literal(g.camera.cx_px) << ", "
      << literal(g.camera.cy_px) << ", " << g.camera.width_px << ", " << g.camera.height_px
      << "},  // camera: fx, fy, cx, cy [px], width, height\n"
      << "    " << row(g.desired_px) << ",  // s* [px]\n"
      << "    " << literal(g.depth_m) << ",  // Z* [m]\n"
      << "    " << literal(g.tag_size_m) << ",  // tag size [m]\n"
      << "    " << literal(g.lambda) << ",  // lambda [1/s]\n"
      << "    " << matrix(g.lplus, ind) << ",  // L+ (6 x 8)\n"
      << "};\n\n";
  const std::size_t k = data.gmr_components.size();
  if (k > 0) {
    const auto& s = data.gmr_scaling;
    out << "const GmrScaling kGmrScaling = {\n"
        << "    " << row(s.input_shift) << ",\n    " << row(s.input_inv_scale) << ",\n    " << row(s.output_shift)
        << ",\n    " << row(s.output_scale) << ",\n};\n\n"
        << "const GmrComponent kGmrComponents[" << k << "] = {\n";
    for (const auto& c : data.gmr_components) {
      out << "    {" << row(c.input_mean) << ",\n     " << matrix(c.input_inv_chol, ind + " ") << ",\n     "
          << literal(c.log_weight) << ",\n     " << matrix(c.gain, ind + " ") << ",\n     " << row(c.output_mean)
          << "},\n";
    }
    out << "};\n\n";
  }
  out << "}  // namespace\n\n"
      << "ModelView " << function_name << "() {\n"
      << "  ModelView view;\n"
      << "  view.format_version = " << kModelFormatVersion << ";\n"
      << "  view.model_version = " << data.model_version << ";\n"
      << "  view.geometry = &kGeometry;\n";
  if (k > 0) out << "  view.gmr = {&kGmrScaling, kGmrComponents, " << k << "};\n";
  out << "  view.crc32 = " << crc_text << ";\n"
      << "  return view;\n}\n\n}  // namespace ilvs\n";
  return out.str();
}

}  // namespace ilvs::codegen
