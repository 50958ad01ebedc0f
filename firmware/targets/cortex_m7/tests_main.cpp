// ilvs-m7-tests: checks of the firmware core on the Cortex-M7 itself (its float unit, newlib's
// libm, this compiler's code). Output over semihosting; exit status = number of failed checks.
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>

#include "cortex_m7.h"
#include "ilvs/can_node.hpp"
#include "ilvs/controller.hpp"
#include "ilvs/crc.hpp"
#include "ilvs/gmr.hpp"
#include "ilvs/limits.hpp"
#include "ilvs/supervisor.hpp"
#include "model/default_model.hpp"
#include "port/replay/frame_replay.hpp"
#include "targets/replay/recorded_ilvs_plus_speed_step.hpp"
#include "targets/replay/recorded_similar_start.hpp"

// printf's stdout buffer comes from malloc: a bounded heap (mps2_an500.ld, __heap_size).
extern "C" char __heap_start[], __heap_end[];
extern "C" void* _sbrk(std::ptrdiff_t increment) {
  static char* brk = __heap_start;
  if (increment > __heap_end - brk || increment < __heap_start - brk) {
    errno = ENOMEM;
    return reinterpret_cast<void*>(-1);
  }
  char* previous = brk;
  brk += increment;
  return previous;
}

// Through newlib's exit(), which flushes stdout before librdimon's _exit.
extern "C" void m7_exit(int status) { std::exit(status); }

namespace {

using namespace ilvs;

int g_checks = 0;
int g_failures = 0;

bool check(bool ok, const char* what, int line) {
  ++g_checks;
  if (!ok) {
    ++g_failures;
    std::printf("FAIL line %d: %s\n", line, what);
  }
  return ok;
}

bool checkNear(double actual, double expected, double tolerance, const char* what, int line) {
  const bool ok = std::fabs(actual - expected) <= tolerance;  // NaN fails
  if (!check(ok, what, line)) std::printf("  actual %.9g expected %.9g tolerance %.3g\n", actual, expected, tolerance);
  return ok;
}

#define CHECK(condition) check((condition), #condition, __LINE__)
#define CHECK_NEAR(actual, expected, tolerance) checkNear((actual), (expected), (tolerance), #actual, __LINE__)

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr Scalar kDt = Scalar(0.002);

using Vec6 = Eigen::Matrix<Scalar, 6, 1>;

// evaluateGmr() over the default model at raw inputs ε, against the host build (x86-64, float,
// build/host's core): ε = input_shift + z / input_inv_scale for z = 0, two points near the data,
// a distant one and a clamped one (|z| = 1e7).
struct GmrCase {
  float epsilon[6];
  float rho[6];
};
constexpr GmrCase kGmrCases[] = {
    {{-0.000153616202f, 6.77411736e-05f, -0.000765409553f, -0.000146126316f, 3.0559353e-05f, 5.11307735e-05f},
     {0.0994298458f, -3.37264419e-06f, -8.04656884e-06f, 1.334665e-07f, 5.4562932e-09f, 6.69228975e-05f}},
    {{0.000653934898f, -0.00031683562f, -0.000200774361f, 0.000757289934f, -0.000421148812f, 0.000276984851f},
     {0.0999212787f, 1.28560223e-05f, -3.72122049e-05f, 7.85737541e-07f, 6.57045547e-08f, -0.000147866915f}},
    {{-0.00176871836f, 0.00122147147f, -0.00302395015f, -1.06138632e-05f, 0.000346755027f, -0.000490919047f},
     {0.0709132925f, 9.77639502e-07f, -0.00559600024f, -4.03992885e-07f, -2.14465871e-07f, 2.86580835e-05f}},
    {{0.0402239412f, -0.0383899398f, 0.0669908151f, -0.000146126316f, 3.0559353e-05f, 0.0045682122f},
     {0.695316613f, 7.34070272e-06f, -0.000180160467f, 9.32063813e-06f, -1.45072738e-06f, 0.000518166635f}},
    {{8075.51074f, -7691.53662f, 22585.4062f, 4517.08105f, -4517.08105f, 4517.08105f},
     {19.9154701f, 0.00470745284f, -0.044926092f, -0.00809690915f, 8.456668e-05f, -0.362610757f}},
};

void testGmr() {
  const ModelView model = defaultModel();
  double worst = 0;
  for (const GmrCase& c : kGmrCases) {
    Vec6 epsilon, rho;
    for (int i = 0; i < 6; ++i) epsilon(i) = c.epsilon[i];
    CHECK(evaluateGmr(model.gmr, epsilon, rho) == GmrStatus::kOk);
    CHECK(rho.allFinite());
    for (int i = 0; i < 6; ++i) {
      // A few float ulps: expf and the order of operations may differ from the host's.
      const double tolerance = 1e-9 + 2e-6 * std::fabs(c.rho[i]);
      CHECK_NEAR(rho(i), c.rho[i], tolerance);
      worst = std::fmax(worst, std::fabs(double(rho(i)) - c.rho[i]));
    }
  }
  Vec6 rho;
  Vec6 bad = Vec6::Zero();
  bad(2) = kNaN;
  CHECK(evaluateGmr(model.gmr, bad, rho) == GmrStatus::kNonFinite && rho.isZero(0));
  bad(2) = kInf;
  CHECK(evaluateGmr(model.gmr, bad, rho) == GmrStatus::kNonFinite && rho.isZero(0));
  std::printf("gmr: %d cases, largest difference from the host %.3g\n", int(sizeof kGmrCases / sizeof kGmrCases[0]),
              worst);
}

// The GMR's exp on the target (the scalar kernel uses it): against newlib's expf over [−60, 0],
// within 3 ulp (2 for expNonPositive, test_gmr on the host, and 1 for expf).
void testFastExp() {
  constexpr int kPoints = 6001;
  double worst_ulps = 0;
  bool positive = true;
  for (int i = 0; i < kPoints; ++i) {
    const float x = -60.0f * float(i) / float(kPoints - 1);
    const float got = detail::expNonPositive(x);
    const float reference = std::exp(x);
    positive = positive && got > 0.0f;
    const double ulp = std::ldexp(1.0, std::ilogb(reference) - 23);
    worst_ulps = std::fmax(worst_ulps, std::fabs(double(got) - double(reference)) / ulp);
  }
  CHECK(positive);
  CHECK(worst_ulps <= 3.0);
  CHECK(detail::expNonPositive(0.0f) == 1.0f);
  std::printf("exp: %d points in [-60, 0], worst %.2f ulp from expf\n", kPoints, worst_ulps);
}

// The output stage from pseudo-random desired twists, NaN and ±Inf among them: every command is
// finite, within the velocity limit and within the acceleration limit of the previous one.
void testLimits() {
  const OutputLimits limits = pandaCartesianLimits();
  OutputState state;
  std::uint32_t lcg = 12345;
  auto next = [&lcg]() {
    lcg = lcg * 1664525u + 1013904223u;
    return lcg >> 8;
  };
  int violations = 0, non_finite_reported = 0, non_finite_inputs = 0;
  for (int step = 0; step < 3000; ++step) {
    Twist desired;
    for (int i = 0; i < 6; ++i) {
      const std::uint32_t r = next();
      switch (r % 16) {
        case 0: desired(i) = kNaN; break;
        case 1: desired(i) = kInf; break;
        case 2: desired(i) = -kInf; break;
        case 3: desired(i) = 1e30f; break;
        default: desired(i) = (float(r % 20001) - 10000.0f) * 4e-4f;  // ±4 m/s, rad/s
      }
    }
    const bool any_non_finite = !desired.allFinite();
    non_finite_inputs += any_non_finite ? 1 : 0;
    LimitReport report;
    const OutputState limited = limitOutput(desired, state, limits, kDt, &report);
    non_finite_reported += report.non_finite_input ? 1 : 0;
    for (int i = 0; i < 6; ++i) {
      const Scalar v = limited.velocity(i);
      const Scalar a_step = std::fabs(v - state.velocity(i)) / kDt;
      const bool ok = std::isfinite(v) && std::isfinite(limited.acceleration(i)) &&
                      std::fabs(v) <= limits.max_velocity(i) &&
                      a_step <= limits.max_acceleration(i) * (1 + 1e-4f);
      violations += ok ? 0 : 1;
    }
    state = limited;
  }
  CHECK(violations == 0);
  CHECK(non_finite_reported == non_finite_inputs);
  // From anywhere, a stop (zero desired) reaches exact rest within stopTimeBound().
  const int bound_steps = int(std::ceil(stopTimeBound(limits, kDt) / kDt));
  int steps = 0;
  while (!isAtRest(state) && steps <= bound_steps) {
    state = limitOutput(Twist::Constant(kNaN), state, limits, kDt);
    ++steps;
  }
  CHECK(isAtRest(state));
  std::printf("limits: 3000 steps, %d violations, %d/%d non-finite inputs reported, at rest after %d of %d steps\n",
              violations, non_finite_reported, non_finite_inputs, steps, bound_steps);
}

FeatureSet offsetFeatures(const GeometryTables& g, float offset_px, std::uint8_t sequence) {
  FeatureSet set{};
  set.sequence = sequence;
  for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = g.desired_px[i] + offset_px;
  return set;
}

// Features stop arriving while servoing: safe stop (stale) once older than the timeout, the
// command ramps to exact rest within stopTimeBound(), then the controller waits for features.
void testSupervisorStaleFeatures() {
  SupervisorInputs in;
  in.model_ok = in.config_ok = in.enabled = in.mode_available = true;
  in.features_stale = true;
  const SupervisorState next = nextSupervisorState({ControllerState::kServoing, StopReason::kNone}, in);
  CHECK(next.state == ControllerState::kSafeStop && next.reason == StopReason::kStaleFeatures);

  const ModelView model = defaultModel();
  ControllerConfig config;
  config.mode = CompensationMode::kGmr;
  config.start_enabled = true;
  Controller controller;
  CHECK(controller.init(model, config) == ModelCheck::kOk);
  std::uint64_t now_us = 0;
  ControllerOutputs out;
  for (int i = 0; i < 10; ++i) {
    const FeatureSet set = offsetFeatures(*model.geometry, 25.0f, std::uint8_t(i));
    ControllerInputs inputs;
    inputs.features = &set;
    out = controller.step(now_us += 2000, inputs);
  }
  CHECK(out.status.state == ControllerState::kServoing);
  CHECK(!out.velocity.isZero(0));
  const std::uint64_t last_features_us = now_us;
  int stop_step = -1, rest_step = -1;
  bool bounded = true;
  for (int i = 0; i < 200; ++i) {
    out = controller.step(now_us += 2000, ControllerInputs{});
    bounded = bounded && out.velocity.allFinite() &&
              (out.velocity.cwiseAbs().array() <= config.limits.max_velocity.array()).all();
    if (stop_step < 0 && out.status.state == ControllerState::kSafeStop) {
      stop_step = i;
      CHECK(out.status.reason == StopReason::kStaleFeatures);
      CHECK(now_us - last_features_us > config.feature_timeout_us);
      CHECK(now_us - last_features_us <= config.feature_timeout_us + 2000);
    }
    if (stop_step >= 0 && rest_step < 0 && out.velocity.isZero(0)) rest_step = i;
  }
  CHECK(stop_step >= 0);
  CHECK(bounded);
  CHECK(rest_step >= 0 && (rest_step - stop_step) * kDt <= stopTimeBound(config.limits, kDt));
  CHECK(out.status.state == ControllerState::kWaitingForFeatures);
  std::printf("supervisor: stale safe stop %d steps after the last features, at rest %d steps later\n",
              stop_step + 1, rest_step - stop_step);
}

// A copy of the default tables validates; the same copy with one flipped bit is refused.
void testModelCrc() {
  const ModelView original = defaultModel();
  CHECK(validateModel(original) == ModelCheck::kOk);
  static GeometryTables geometry;
  static GmrScaling scaling;
  static GmrComponent components[kGmrMaxComponents];
  geometry = *original.geometry;
  scaling = *original.gmr.scaling;
  for (int k = 0; k < original.gmr.count; ++k) components[k] = original.gmr.components[k];
  ModelView copy = original;
  copy.geometry = &geometry;
  copy.gmr.scaling = &scaling;
  copy.gmr.components = components;
  CHECK(validateModel(copy) == ModelCheck::kOk);

  float& victim = components[original.gmr.count - 1].gain[2][4];
  std::uint32_t bits;
  std::memcpy(&bits, &victim, sizeof bits);
  bits ^= 1u;  // the lowest mantissa bit: still finite, still plausible
  std::memcpy(&victim, &bits, sizeof bits);
  CHECK(validateModel(copy) == ModelCheck::kCrcMismatch);
  CanNode node;
  CHECK(node.init(copy, CanNodeConfig{}) == ModelCheck::kCrcMismatch);
  can::CanFrame tx[kMaxTxFramesPerStep];
  node.step(2000, nullptr, 0, 0, tx, kMaxTxFramesPerStep);
  CHECK(node.outputs().status.state == ControllerState::kSafeStop &&
        node.outputs().status.reason == StopReason::kModelIntegrity);
  CHECK(node.outputs().velocity.isZero(0));

  bits ^= 1u;
  std::memcpy(&victim, &bits, sizeof bits);
  CHECK(validateModel(copy) == ModelCheck::kOk);
  geometry.lambda = 2.5f;
  CHECK(validateModel(copy) == ModelCheck::kCrcMismatch);
  std::printf("model: CRC-32 0x%08lX, a flipped bit and an edited lambda refused\n",
              static_cast<unsigned long>(modelCrc(original)));
}

// E2E: the CRC-8 check value, and a frame corrupted on the bus is dropped and counted.
void testE2e() {
  const std::uint8_t check_input[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
  CHECK(crc8J1850(check_input, sizeof check_input) == 0x4B);
  Crc32 crc32;
  crc32.update(check_input, sizeof check_input);
  CHECK(crc32.value() == 0xCBF43926u);

  can::E2eSender host;
  can::ControllerRx rx;
  can::RxEvent event;
  const can::CanFrame command = can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, host);
  CHECK(rx.accept(command, event) == can::FrameCheck::kOk && event.has_command);
  CHECK(rx.accept(command, event) == can::FrameCheck::kBadCounter);  // the same frame again

  can::CanFrame corrupted = can::encodeSync(123456u, host);
  corrupted.data[3] ^= 0x10u;
  CHECK(rx.accept(corrupted, event) == can::FrameCheck::kBadCrc && !event.has_sync);
  CHECK(rx.rejects().bad_crc == 1);
  can::CanFrame short_frame = can::encodeSync(123458u, host);
  short_frame.dlc = 7;
  CHECK(rx.accept(short_frame, event) == can::FrameCheck::kWrongDlc);
  const can::CanFrame sync = can::encodeSync(123460u, host);
  CHECK(rx.accept(sync, event) == can::FrameCheck::kOk && event.has_sync && event.sync_time_us == 123460u);
  CHECK(rx.rejects().total() == 3);
  std::printf("e2e: crc8(\"123456789\") = 0x%02X, corrupted/short/repeated frames rejected\n",
              crc8J1850(check_input, sizeof check_input));
}

// The recorded lockstep run, closed loop on the target.
void testReplay() {
  const CanNodeConfig config = port::lockstepConfig(CompensationMode::kGmr, 2.0f, 500.0f);
  const port::ReplayResult r = port::replayRecordedRun(replay::kSimilarStartFrames, replay::kSimilarStartFramesCount,
                                                       defaultModel(), config, 1.5e-4f);
  CHECK(r.model_check == ModelCheck::kOk);
  CHECK(r.steps == 500);
  CHECK(r.twist_frames_compared == 1000);
  CHECK(r.status_frames_compared == 20);
  CHECK(r.twist_mismatches == 0);
  CHECK(r.status_mismatches == 0);
  const port::ReplayResult exact = port::replayRecordedRun(
      replay::kSimilarStartFrames, replay::kSimilarStartFramesCount, defaultModel(), config, 0.0f);
  std::printf("replay: %lu steps, %lu twist frames compared, %lu mismatches at 1.5e-4 (%lu at 0), "
              "max diff %.6f, status frames %lu (%lu mismatches), twist abs sum %.4f\n",
              static_cast<unsigned long>(r.steps), static_cast<unsigned long>(r.twist_frames_compared),
              static_cast<unsigned long>(r.twist_mismatches), static_cast<unsigned long>(exact.twist_mismatches),
              double(r.max_twist_diff), static_cast<unsigned long>(r.status_frames_compared),
              static_cast<unsigned long>(r.status_mismatches), r.twist_abs_sum);
}

// The recorded ILVS+ run (a yawed start, 0.07 m/s, a step to 0.12 m/s), closed loop on the target:
// both filters, the trust GMR (its scalar kernel here), the fade and the slow filter's restart.
void testReplayIlvsPlus() {
  const CanNodeConfig config = port::lockstepConfig(CompensationMode::kIlvsPlus, 2.0f, 500.0f);
  const port::ReplayResult r = port::replayRecordedRun(
      replay::kIlvsPlusSpeedStepFrames, replay::kIlvsPlusSpeedStepFramesCount, defaultModel(), config, 1.5e-4f);
  CHECK(r.model_check == ModelCheck::kOk);
  CHECK(r.steps == 1000);
  CHECK(r.twist_frames_compared == 2000);
  CHECK(r.status_frames_compared == 40);
  CHECK(r.twist_mismatches == 0);
  CHECK(r.status_mismatches == 0);
  CHECK(r.plus_fast_steps > 50 && r.plus_slow_steps > 200);
  const port::ReplayResult exact = port::replayRecordedRun(
      replay::kIlvsPlusSpeedStepFrames, replay::kIlvsPlusSpeedStepFramesCount, defaultModel(), config, 0.0f);
  std::printf("ILVS+ replay: %lu steps (%lu fed the slow filter forward, %lu the fast one), %lu twist frames "
              "compared, %lu mismatches at 1.5e-4 (%lu at 0), max diff %.6f, status frames %lu (%lu mismatches), "
              "twist abs sum %.4f\n",
              static_cast<unsigned long>(r.steps), static_cast<unsigned long>(r.plus_slow_steps),
              static_cast<unsigned long>(r.plus_fast_steps), static_cast<unsigned long>(r.twist_frames_compared),
              static_cast<unsigned long>(r.twist_mismatches), static_cast<unsigned long>(exact.twist_mismatches),
              double(r.max_twist_diff), static_cast<unsigned long>(r.status_frames_compared),
              static_cast<unsigned long>(r.status_mismatches), r.twist_abs_sum);
}

}  // namespace

int main() {
  std::printf("ilvs-m7-tests: Cortex-M7, %u-byte stack\n", static_cast<unsigned>(m7_stack_size_bytes()));
  testGmr();
  testFastExp();
  testLimits();
  testSupervisorStaleFeatures();
  testModelCrc();
  testE2e();
  testReplay();
  testReplayIlvsPlus();
  std::printf("ilvs-m7-tests: %d checks, %d failed; stack peak %u bytes\n", g_checks, g_failures,
              static_cast<unsigned>(m7_stack_peak_bytes()));
  return g_failures;
}
