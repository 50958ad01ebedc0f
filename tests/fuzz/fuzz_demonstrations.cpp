// libFuzzer harness: demonstration file → parseDemonstrations() → the training set built from it
// (what `ilvs-export training-set` does). FormatError and TrainingError are the documented refusals;
// any other exception, a crash, a sanitizer report, or a broken invariant below is a finding.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <map>
#include <string>

#include "fuzz_check.hpp"
#include "demonstrations.hpp"
#include "training_set.hpp"

namespace mx = ilvs::model_export;

namespace {

// What parseDemonstrations() promises about what it returns (docs/model_export.md).
void checkParsed(const mx::Demonstrations& demos) {
  const mx::DemoMetadata& m = demos.metadata;
  FUZZ_CHECK(std::isfinite(m.lambda) && m.lambda > 0 && std::isfinite(m.depth_m) && m.depth_m > 0);
  FUZZ_CHECK(std::isfinite(m.tag_size_m) && m.tag_size_m >= 0);
  FUZZ_CHECK(std::isfinite(m.camera.fx_px) && m.camera.fx_px > 0 && std::isfinite(m.camera.fy_px) && m.camera.fy_px > 0);
  FUZZ_CHECK(std::isfinite(m.camera.cx_px) && std::isfinite(m.camera.cy_px));
  FUZZ_CHECK(m.camera.width_px >= 1 && m.camera.height_px >= 1);
  FUZZ_CHECK(m.desired_px.allFinite());
  FUZZ_CHECK(!demos.samples.empty());
  std::map<int, double> last_time;
  for (const mx::DemoSample& s : demos.samples) {
    FUZZ_CHECK(std::isfinite(s.t_s) && s.e_px.allFinite() && s.v.allFinite());
    FUZZ_CHECK(s.demo >= 0);
    const auto last = last_time.find(s.demo);
    FUZZ_CHECK(last == last_time.end() || s.t_s >= last->second);  // time does not go backwards
    last_time[s.demo] = s.t_s;
  }
  FUZZ_CHECK(demos.demoIds().size() == last_time.size());
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  mx::Demonstrations demos;
  try {
    demos = mx::parseDemonstrations(text, "fuzz.csv");
  } catch (const mx::FormatError&) {
    return 0;
  }
  checkParsed(demos);
  try {
    const mx::TrainingSet set = mx::buildTrainingSet(demos);
    FUZZ_CHECK(set.joint.rows() == static_cast<Eigen::Index>(demos.samples.size()) && set.joint.cols() == mx::kJointDim);
    FUZZ_CHECK(set.demo_of_row.size() == demos.samples.size());
    const mx::Scaling scaling = mx::fitScaling(set.joint, 0.2);
    const mx::SampleMatrix standardized = mx::standardize(set.joint, scaling);
    FUZZ_CHECK(standardized.rows() == set.joint.rows());
  } catch (const mx::TrainingError&) {
  }
  return 0;
}
