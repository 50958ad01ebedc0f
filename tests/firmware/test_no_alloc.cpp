// No heap inside the real-time path: CanNode::step (decode, law in every mode incl. GMR K = 11,
// the Kalman filter and ILVS+ with the default model's tables, limits, encode) and Controller::step
// run with a counting global operator new, counting malloc/calloc/realloc, and Eigen's
// EIGEN_RUNTIME_NO_MALLOC check armed (this target compiles the core with it, asserts on).
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <new>
#include <vector>

#include <Eigen/Core>

#include "ilvs/can_node.hpp"
#include "ilvs/protocol/authentication.hpp"
#include "model/default_model.hpp"
#include "random_gmm.hpp"

#ifndef EIGEN_RUNTIME_NO_MALLOC
#error "this test needs the core built with EIGEN_RUNTIME_NO_MALLOC"
#endif

namespace {
std::atomic<long> g_new_calls{0};
std::atomic<long> g_malloc_calls{0};
std::atomic<bool> g_counting{false};
}  // namespace

void* operator new(std::size_t size) {
  if (g_counting) ++g_new_calls;
  if (void* p = std::malloc(size == 0 ? 1 : size)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size) { return operator new(size); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }

#if !defined(__SANITIZE_ADDRESS__)
// glibc lets a program replace malloc; these count and forward to glibc's own allocator.
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void __libc_free(void*);
void* malloc(std::size_t size) {
  if (g_counting) ++g_malloc_calls;
  return __libc_malloc(size);
}
void* calloc(std::size_t n, std::size_t size) {
  if (g_counting) ++g_malloc_calls;
  return __libc_calloc(n, size);
}
void* realloc(void* p, std::size_t size) {
  if (g_counting) ++g_malloc_calls;
  return __libc_realloc(p, size);
}
void free(void* p) { __libc_free(p); }
}
constexpr bool kCountsMalloc = true;
#else
constexpr bool kCountsMalloc = false;  // ASan owns malloc; operator new and Eigen are still checked
#endif

namespace ilvs {
namespace {

// Arms every counter for the lifetime of the object.
class AllocationWindow {
 public:
  AllocationWindow() {
    g_new_calls = 0;
    g_malloc_calls = 0;
    Eigen::internal::set_is_malloc_allowed(false);
    g_counting = true;
  }
  ~AllocationWindow() {
    g_counting = false;
    Eigen::internal::set_is_malloc_allowed(true);
  }
};

TEST(NoAlloc, TheCountersCanSeeAnAllocation) {
  long seen_new = 0;
  long seen_malloc = 0;
  {
    AllocationWindow window;
    std::vector<int> v(100);
    void* raw = std::malloc(64);
    seen_new = g_new_calls;
    seen_malloc = g_malloc_calls;
    std::free(raw);
  }
  EXPECT_GE(seen_new, 1);
  if (kCountsMalloc) {
    EXPECT_GE(seen_malloc, 2);  // operator new goes through malloc too
  }
}

TEST(NoAllocDeathTest, EigenCheckFiresOnADynamicMatrix) {
  EXPECT_DEATH(
      {
        AllocationWindow window;
        Eigen::MatrixXf m(20, 20);
        m.setZero();
      },
      "malloc");
}

struct Fixture {
  testing::RandomGmr random = testing::makeRandomGmr(11, 2024);
  ModelView model = defaultModel();
  Fixture() {
    model.gmr = random.tables.view();
    model.crc32 = modelCrc(model);
  }
};

std::array<can::CanFrame, kCorners> featureFrames(can::E2eSender& sender, std::uint8_t sequence, float shift) {
  FeatureSet set{};
  set.sequence = sequence;
  set.camera_time_ms = static_cast<std::uint16_t>(sequence * 33u % 4096u);
  const GeometryTables& g = *defaultModel().geometry;
  for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = g.desired_px[i] + shift;
  return can::encodeFeatureSet(set, sender);
}

TEST(NoAlloc, CanNodeStepInEveryModeAndStateFreeRunningAndBusSynchronous) {
  Fixture f;
  for (int run = 0; run < 2 * kCompensationModeCount; ++run) {
    const auto mode = static_cast<CompensationMode>(run % kCompensationModeCount);
    const bool bus_synchronous = run >= kCompensationModeCount;
    CanNodeConfig config;
    config.bus_synchronous = bus_synchronous;
    config.controller.mode = mode;
    config.controller.start_enabled = true;
    CanNode node;
    ASSERT_EQ(node.init(f.model, config), ModelCheck::kOk);
    can::E2eSender host;
    can::CanFrame tx[kMaxTxFramesPerStep];
    std::uint64_t now_us = 0;
    std::uint8_t sequence = 0;
    int servoing_steps = 0;
    int stopped_steps = 0;
    {
      AllocationWindow window;
      for (int step = 0; step < 3000; ++step, now_us += 2000) {
        can::CanFrame rx[7];
        std::size_t rx_count = 0;
        const bool camera_frame = step % 16 == 0 && (step < 1500 || step > 2000);  // a 1 s gap: watchdog
        if (camera_frame) {
          for (const can::CanFrame& frame : featureFrames(host, ++sequence, float(step % 7) - 3.0f)) rx[rx_count++] = frame;
          rx[rx_count] = rx[0];  // a replayed frame: rejected and counted
          rx[rx_count++].data[3] ^= 0x40;  // and corrupted: bad CRC
        }
        if (bus_synchronous) rx[rx_count++] = can::encodeSync(static_cast<std::uint32_t>(now_us), host);
        node.step(now_us, rx, rx_count, 0, tx, kMaxTxFramesPerStep);
        const ControllerState state = node.outputs().status.state;
        servoing_steps += state == ControllerState::kServoing;
        stopped_steps += state == ControllerState::kSafeStop;
      }
    }
    EXPECT_EQ(g_new_calls, 0) << "mode " << int(mode) << (bus_synchronous ? ", bus-synchronous" : "");
    EXPECT_EQ(g_malloc_calls, 0) << "mode " << int(mode) << (bus_synchronous ? ", bus-synchronous" : "");
    EXPECT_EQ(node.steps(), 3000u);
    EXPECT_GT(servoing_steps, 1000) << "the test really servoed";
    EXPECT_GT(stopped_steps, 0) << "the test really went through a safe stop";
    EXPECT_GT(node.rejects().bad_crc, 0u);
  }
}

// The authenticated node: the MACs, the freshness and the Session frames, a host restart (a new
// boot nonce: the node redraws its own), forged authenticators, all without an allocation. The
// host side is set up outside the window and signs inside it (it is not under test).
TEST(NoAlloc, AuthenticatedCanNodeStepFreeRunningAndBusSynchronous) {
  Fixture f;
  for (bool bus_synchronous : {false, true}) {
    CanNodeConfig config;
    config.bus_synchronous = bus_synchronous;
    config.controller.mode = CompensationMode::kIlvsPlus;
    config.controller.start_enabled = true;
    config.authenticated = true;
    LinkKey key;
    for (std::size_t i = 0; i < key.key.size(); ++i) key.key[i] = static_cast<std::uint8_t>(i * 7 + 1);
    key.boot_seed = 11;
    CanNode node;
    ASSERT_EQ(node.init(f.model, config, &key), ModelCheck::kOk);
    can::SessionAuth host_auth;
    host_auth.start(can::AuthRole::kHost, key.key, 12);
    can::HostRx host_rx;
    host_rx.authenticateWith(&host_auth);
    can::E2eSender host;
    can::CanFrame tx[kMaxTxFramesPerStep];
    std::uint64_t now_us = 0;
    std::uint8_t sequence = 0;
    int servoing_steps = 0;
    {
      AllocationWindow window;
      for (int step = 0; step < 3000; ++step, now_us += 2000) {
        if (step == 1200) host_auth.start(can::AuthRole::kHost, key.key, 13);  // the host restarts
        can::CanFrame rx[12];
        std::size_t rx_count = 0;
        if (step % 50 == 0) rx[rx_count++] = can::encodeSession(can::kIdHostSession, host_auth.announcement(), host);
        if (step % 16 == 0) {
          can::CanFrame set[kCorners + 1];
          FeatureSet features{};
          features.sequence = ++sequence;
          features.camera_time_ms = static_cast<std::uint16_t>(sequence * 33u % 4096u);
          for (int i = 0; i < kFeatureDim; ++i) features.corners_px[i] = defaultModel().geometry->desired_px[i] + float(step % 7) - 3.0f;
          const std::size_t n = can::encodeFeatureSetAuthenticated(features, host, host_auth, set);
          for (std::size_t i = 0; i < n; ++i) rx[rx_count++] = set[i];
          if (n > 0) {
            can::CanFrame& forged = rx[rx_count++] = set[kCorners];  // a forged authenticator (valid CRC): counted
            forged.data[6] ^= 0x01;
            can::protect(forged, can::counterOf(forged));
          }
        }
        if (bus_synchronous) {
          can::CanFrame sync[2];
          const std::size_t n = can::encodeSyncAuthenticated(static_cast<std::uint32_t>(now_us), host, host_auth, sync);
          for (std::size_t i = 0; i < n; ++i) rx[rx_count++] = sync[i];
        }
        const std::size_t sent = node.step(now_us, rx, rx_count, 0, tx, kMaxTxFramesPerStep);
        for (std::size_t i = 0; i < sent; ++i) {
          can::HostRxEvent event;
          host_rx.accept(tx[i], event);  // the host learns the firmware's nonces and verifies its twists
        }
        servoing_steps += node.outputs().status.state == ControllerState::kServoing;
      }
    }
    EXPECT_EQ(g_new_calls, 0) << (bus_synchronous ? "bus-synchronous" : "free-running");
    EXPECT_EQ(g_malloc_calls, 0) << (bus_synchronous ? "bus-synchronous" : "free-running");
    EXPECT_GT(servoing_steps, 1000) << "the test really servoed, authenticated";
    EXPECT_GT(node.rejects().unauthenticated, 100u) << "the forged authenticators were counted";
  }
}

// ILVS+ with every part of its sensor handling on (the noise estimate, the update at the set's age,
// x in noise units, the sensor check against the model's range): a bus-synchronous node, whose sets'
// age is measured from the Sync time, fed noisy sets 60 ms old (some 300 ms, beyond the 128-step
// motion history), and the law itself through computeLawInto() with a SetTiming of an age. The
// run must really take those paths: the age, the period and a noise estimate off the model's σ₀,
// and fault bit 7 both set and clear.
TEST(NoAlloc, IlvsPlusWithItsSensorEstimateAndSetsOfAnAge) {
  IlvsPlusTables plus = *defaultModel().plus;
  plus.input_normalized = 1;
  plus.estimate_noise = 1;
  plus.delay_update = 1;
  plus.sensor_latency_s[0] = 0;
  plus.sensor_latency_s[1] = Scalar(0.1);  // the 300 ms sets are outside it
  plus.sensor_noise_px[0] = plus.sensor_period_s[0] = 0;  // any noise and period
  plus.sensor_noise_px[1] = plus.sensor_period_s[1] = Scalar(1e6);
  ModelView model = defaultModel();
  model.plus = &plus;
  model.crc32 = modelCrc(model);
  CanNodeConfig config;
  config.bus_synchronous = true;
  config.controller.mode = CompensationMode::kIlvsPlus;
  config.controller.start_enabled = true;
  CanNode node;
  ASSERT_EQ(node.init(model, config), ModelCheck::kOk);
  can::E2eSender host;
  can::CanFrame tx[kMaxTxFramesPerStep];
  // Pseudo-random corner noise drawn before the window (a generator is not under test).
  float noise[64][kFeatureDim];
  std::uint32_t seed = 12345;
  for (auto& set_noise : noise) {
    for (float& n : set_noise) {
      seed = seed * 1664525u + 1013904223u;
      n = (float(seed >> 8) / float(1u << 24) - 0.5f) * 1.5f;  // ±0.75 px
    }
  }
  int flagged_steps = 0, clear_steps = 0;
  Scalar noise_px = 0, latency_s = 0, period_s = 0;
  std::uint8_t sequence = 0;
  {
    AllocationWindow window;
    for (int step = 0; step < 3000; ++step) {
      const auto now_us = static_cast<std::uint32_t>(1000000 + 2000 * step);
      can::CanFrame rx[kCorners + 1];
      std::size_t rx_count = 0;
      if (step % 17 == 0) {
        FeatureSet set{};
        set.sequence = ++sequence;
        const std::uint32_t age_ms = step >= 2000 && step < 2500 ? 300 : 60;
        set.camera_time_ms = static_cast<std::uint16_t>((now_us / 1000 - age_ms) % 4096);
        const GeometryTables& g = *model.geometry;
        for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = g.desired_px[i] + noise[sequence % 64][i];
        for (const can::CanFrame& frame : can::encodeFeatureSet(set, host)) rx[rx_count++] = frame;
      }
      rx[rx_count++] = can::encodeSync(now_us, host);
      node.step(now_us, rx, rx_count, 0, tx, kMaxTxFramesPerStep);
      const ControllerOutputs& out = node.outputs();
      if (out.law_evaluated) {
        noise_px = out.law.noise_px;
        latency_s = std::max(latency_s, out.law.latency_s);
        period_s = out.law.period_s;
        ((out.status.fault_bits & fault_bits::kSensorOutsideModel) != 0 ? flagged_steps : clear_steps) += 1;
      }
    }
  }
  EXPECT_EQ(g_new_calls, 0);
  EXPECT_EQ(g_malloc_calls, 0);
  EXPECT_NEAR(latency_s, 0.300, 1e-6) << "the sets' age was measured";
  EXPECT_NEAR(period_s, 0.034, 1e-3) << "the camera's period was measured";
  LawConfig law;
  law.mode = CompensationMode::kIlvsPlus;
  setIlvsPlusFilters(*model.geometry, plus, law);
  const Scalar model_noise_px = std::sqrt(law.plus_model_noise_var_px2);
  EXPECT_GT(std::abs(noise_px - model_noise_px), Scalar(0.05)) << "the noise estimate moved off σ₀ = " << model_noise_px;
  EXPECT_GT(flagged_steps, 0) << "fault bit 7 was set (the 300 ms sets)";
  EXPECT_GT(clear_steps, 1000);

  // The law alone, stepped with an age (SetTiming) and a command (the motion history in use).
  LawState state;
  LawOutput out;
  Twist command = Twist::Zero();
  {
    AllocationWindow window;
    for (int step = 0; step < 2000; ++step) {
      const bool fresh = step % 17 == 0;
      FeatureVector s = Eigen::Map<const FeatureVector>(model.geometry->desired_px);
      for (int i = 0; i < kFeatureDim; ++i) s(i) += Scalar(noise[(step / 17) % 64][i]);
      SetTiming timing;
      timing.camera_time_ms = static_cast<std::uint16_t>((2 * step - 40 + 4096) % 4096);
      timing.age_s = Scalar(0.040);
      timing.age_known = true;
      computeLawInto(s, model, law, state, Scalar(0.002), false, fresh, command, out, timing);
      command = out.velocity * Scalar(0.5);
    }
  }
  EXPECT_EQ(g_new_calls, 0);
  EXPECT_EQ(g_malloc_calls, 0);
  EXPECT_NEAR(out.latency_s, 0.040, 1e-6);
  EXPECT_EQ(state.motion.filled, kIlvsPlusMotionSteps) << "the motion history was filled and used";
}

}  // namespace
}  // namespace ilvs
