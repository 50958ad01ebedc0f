// ilvs-m7-control: the firmware application as it runs on the target (CanNode, the default model,
// a CAN driver), with the driver playing the recorded lockstep runs from flash (the paper's ILVS,
// then ILVS+). No stdio: reports over direct semihosting. Exit status 0 only if every frame sent
// matched its recording.
//
// Each CanNode::step that steps (a batch ending in a Sync) is timed with SysTick. Under QEMU's
// -icount shift=N virtual time advances 2^N ns per guest instruction, so SysTick ticks convert to
// instructions; the ratio is calibrated against a loop of known instruction count. Without
// -icount ticks follow the host's clock: no instruction counts are reported then.
//
// The authenticated link (docs/protocol.md, "Message authentication"): the key comes from the
// flash key slot (mps2_an500.ld's .ilvs_key_slot), erased in the built image. Erased or invalid,
// the image checks that an authenticated node without a key refuses (kMissingKey) and times
// nothing authenticated; provisioned (provision_key.py, into a copy of the ELF: report.sh does it),
// it also replays the recorded runs through an authenticated node, the host's side signed by a
// host-role SessionAuth outside the timed region, and times its steps and a rekey step.
#include <array>
#include <cstddef>
#include <cstdint>
#include <utility>

#include "cortex_m7.h"
#include "ilvs/can_node.hpp"
#include "ilvs/crc.hpp"
#include "ilvs/protocol/aes_cmac.hpp"
#include "ilvs/protocol/authentication.hpp"
#include "model/default_model.hpp"
#include "model/default_model_tables.hpp"
#include "port/replay/frame_replay.hpp"
#include "semihosting.h"
#include "targets/replay/recorded_ilvs_plus_speed_step.hpp"
#include "targets/replay/recorded_similar_start.hpp"

namespace {

using namespace ilvs;
namespace gen = generated::default_model;

constexpr float kTolerance = 1.5e-4f;  // 1.5 LSB of the twist encoding
constexpr std::size_t kMaxSteps = 1024;  // the longer recording's 1000 steps

// K = 11 models for timing only (their twists differ from the recording):
// - cycled: the default model's components cycled to 11; responsibilities follow the default
//   model's, so about as many components are negligible (skipped in pass 2) as in it;
// - all active: component 0 eleven times, so no component is ever negligible: the GMR's worst
//   case for any K = 11 model.
constexpr int kTimingComponents = 11;
template <std::size_t... k>
constexpr std::array<GmrComponent, sizeof...(k)> cycledComponents(std::index_sequence<k...>) {
  return {{gen::kGmrComponents[k % gen::kComponents]...}};
}
template <std::size_t... k>
constexpr std::array<GmrComponent, sizeof...(k)> repeatedComponent(std::index_sequence<k...>) {
  return {{gen::kGmrComponents[k * 0]...}};
}
__attribute__((section(".test_data.gmr11c"))) const std::array<GmrComponent, kTimingComponents> kCycledGmr =
    cycledComponents(std::make_index_sequence<kTimingComponents>{});
__attribute__((section(".test_data.gmr11a"))) const std::array<GmrComponent, kTimingComponents> kAllActiveGmr =
    repeatedComponent(std::make_index_sequence<kTimingComponents>{});

// ILVS+ for timing only: the default model's trust GMR, and its component 0 repeated to the K
// train-plus allows by default (none ever negligible: its worst case). Filled at start-up, in the
// instrumentation RAM.
constexpr int kPlusTimingComponents = 4;
using PlusComponent = GmrComponentT<Scalar, kIlvsPlusInputDim, kIlvsPlusOutputDim>;
__attribute__((section(".measure"))) PlusComponent g_plus_all_active[kPlusTimingComponents];

// The harness around the timed steps (calibration, set-up, the simulated host, the reports) is
// optimized for size: it is instrumentation, and counts in the image's flash; so is the start-up's
// key slot reading. The timed code (timedStep, CanNode::step and everything it calls) keeps the
// build's -O3.
#define ILVS_M7_HARNESS __attribute__((optimize("Os")))

// The CRC of a timing model. Cold, as the firmware's only other call of modelCrc (its validation in
// Controller::init): the CRC is start-up code, optimized for size.
__attribute__((cold, noinline)) std::uint32_t timingModelCrc(const ModelView& model) { return modelCrc(model); }

// Timing buffer (instrumentation, reported apart from the application's RAM).
__attribute__((section(".measure"))) std::uint32_t g_step_ticks[kMaxSteps];

CanNode g_node;

struct Calibration {
  double ticks_per_instruction = 0;
  std::uint32_t overhead_ticks = 0;  // two back-to-back SysTick reads
  bool linear = false;               // ticks proportional to instructions: running under -icount
};

ILVS_M7_HARNESS std::uint32_t spinTicks(std::uint32_t iterations) {
  const std::uint32_t start = m7_systick_now();
  m7_spin(iterations);
  return m7_systick_elapsed(start, m7_systick_now());
}

ILVS_M7_HARNESS Calibration calibrate() {
  Calibration c;
  const std::uint32_t start = m7_systick_now();
  c.overhead_ticks = m7_systick_elapsed(start, m7_systick_now());
  constexpr std::uint32_t kShort = 1000, kMid = 51000, kLong = 101000;  // 2 instructions per iteration
  const std::uint32_t short_ticks = spinTicks(kShort);
  const std::uint32_t mid_ticks = spinTicks(kMid);
  const std::uint32_t long_ticks = spinTicks(kLong);
  c.ticks_per_instruction = double(long_ticks - short_ticks) / (2.0 * (kLong - kShort));
  const double mid_expected = short_ticks + c.ticks_per_instruction * 2.0 * (kMid - kShort);
  const double off = double(mid_ticks) - mid_expected;
  const double allowed = 2.0 + 1e-4 * mid_ticks;  // tick rounding; QEMU's tick period is not exact
  c.linear = c.ticks_per_instruction > 0 && off * off <= allowed * allowed;
  return c;
}

ILVS_M7_HARNESS double instructions(std::uint32_t ticks, const Calibration& c) {
  const double net = ticks > c.overhead_ticks ? double(ticks - c.overhead_ticks) : 0.0;
  return c.ticks_per_instruction > 0 ? net / c.ticks_per_instruction : 0.0;
}

// Every CanNode::step of the image is this one call (a firmware's main loop has one): the step is
// compiled once, whichever run calls it. `ticks`: its SysTick time.
__attribute__((noinline)) std::size_t timedStep(std::uint64_t now_us, const can::CanFrame* rx, std::size_t rx_count,
                                                can::CanFrame* tx, std::size_t tx_capacity, std::uint32_t& ticks) {
  const std::uint32_t start = m7_systick_now();
  const std::size_t sent = g_node.step(now_us, rx, rx_count, 0, tx, tx_capacity);
  ticks = m7_systick_elapsed(start, m7_systick_now());
  return sent;
}

// The port's main loop: drain the driver, step on each Sync (lockstep), send what the step made.
// `own_mode`: the recording's host selected `mode` itself. Otherwise (another law on the paper's
// recording, timing only) the host's commands are held back until the node servos: its host
// selects kGmr before servoing starts, and SetMode is ignored while servoing.
ILVS_M7_HARNESS std::uint32_t runReplay(port::FlashReplayBus& bus, const ModelView& model, ModelCheck& check,
                                        CompensationMode mode = CompensationMode::kGmr, bool own_mode = true) {
  CanNodeConfig config = port::lockstepConfig(mode, 2.0f, 500.0f);
  if (!own_mode) config.controller.start_enabled = true;  // the host's Enable is not taken (below)
  check = g_node.init(model, config);
  constexpr std::size_t kBatch = 16;
  can::CanFrame rx[kBatch];
  std::size_t batched = 0;
  std::uint32_t timed = 0;
  can::CanFrame frame;
  while (bus.receive(frame)) {
    const bool servoing = g_node.outputs().status.state == ControllerState::kServoing;
    if (!own_mode && frame.id == can::kIdHostCommand && !servoing) continue;
    rx[batched++] = frame;
    const bool sync = frame.id == can::kIdSync;
    if (!sync && batched < kBatch) continue;
    can::CanFrame tx[kMaxTxFramesPerStep];
    std::uint32_t ticks;
    const std::size_t sent = timedStep(0, rx, batched, tx, kMaxTxFramesPerStep, ticks);
    if (sync && timed < kMaxSteps) g_step_ticks[timed++] = ticks;
    for (std::size_t i = 0; i < sent; ++i) bus.send(tx[i]);
    batched = 0;
  }
  std::uint32_t ticks;
  if (batched > 0) timedStep(0, rx, batched, nullptr, 0, ticks);
  return timed;
}

ILVS_M7_HARNESS void sortTicks(std::uint32_t count) {  // insertion sort: small, no library code
  for (std::uint32_t i = 1; i < count; ++i) {
    const std::uint32_t value = g_step_ticks[i];
    std::uint32_t j = i;
    for (; j > 0 && g_step_ticks[j - 1] > value; --j) g_step_ticks[j] = g_step_ticks[j - 1];
    g_step_ticks[j] = value;
  }
}

ILVS_M7_HARNESS void reportSteps(int components, const char* variant, std::uint32_t count, const Calibration& c) {
  sortTicks(count);
  sh_write0("ilvs-m7-control: step_instructions K=");
  sh_write_i32(components);
  sh_write0(" model=");
  sh_write0(variant);
  sh_write0(" steps=");
  sh_write_u32(count);
  if (count == 0 || !c.linear) {
    sh_write0("\n");
    return;
  }
  sh_write0(" min=");
  sh_write_fixed(instructions(g_step_ticks[0], c), 0);
  sh_write0(" median=");
  sh_write_fixed(instructions(g_step_ticks[count / 2], c), 0);
  sh_write0(" max=");
  sh_write_fixed(instructions(g_step_ticks[count - 1], c), 0);
  sh_write0(" (ticks min=");
  sh_write_u32(g_step_ticks[0]);
  sh_write0(" median=");
  sh_write_u32(g_step_ticks[count / 2]);
  sh_write0(" max=");
  sh_write_u32(g_step_ticks[count - 1]);
  sh_write0(")\n");
}

ILVS_M7_HARNESS void reportReplay(const char* name, const port::ReplayResult& r, std::uint32_t steps, bool passed) {
  sh_write0("ilvs-m7-control: ");
  sh_write0(name);
  sh_write0(" steps=");
  sh_write_u32(steps);
  sh_write0(" twist_frames_compared=");
  sh_write_u32(r.twist_frames_compared);
  sh_write0(" twist_mismatches=");
  sh_write_u32(r.twist_mismatches);
  sh_write0(" max_twist_diff=");
  sh_write_fixed(r.max_twist_diff, 6);
  sh_write0(" status_frames_compared=");
  sh_write_u32(r.status_frames_compared);
  sh_write0(" status_mismatches=");
  sh_write_u32(r.status_mismatches);
  sh_write0(" twist_abs_sum=");
  sh_write_fixed(r.twist_abs_sum, 4);
  sh_write0(passed ? " result=pass\n" : " result=FAIL\n");
}

// ILVS+ (two Kalman filters, the trust GMR 12 -> 1, the fade): on its own recording, checked and
// timed; with its component 0 repeated (none negligible), timed only; and on the paper's
// recording, timed only. Returns whether its own recording's replay passed.
// Not inlined: main's own frame stays as small as it was for the replay it checks.
ILVS_M7_HARNESS __attribute__((noinline)) bool timeIlvsPlus(port::FlashReplayBus& paper_bus, const ModelView& model,
                                                            const Calibration& calibration) {
  if (!model.hasIlvsPlus()) {
    sh_write0("ilvs-m7-control: the default model has no ILVS+ part: ILVS+ not replayed\n");
    return false;
  }
  port::FlashReplayBus own_bus(replay::kIlvsPlusSpeedStepFrames, replay::kIlvsPlusSpeedStepFramesCount, kTolerance);
  bool passed = false;
  for (int variant = 0; variant < 3; ++variant) {
    ModelView plus_model = model;
    if (variant == 1) {
      for (PlusComponent& c : g_plus_all_active) c = model.plus_gmr.components[0];
      plus_model.plus_gmr.components = g_plus_all_active;
      plus_model.plus_gmr.count = kPlusTimingComponents;
      plus_model.crc32 = timingModelCrc(plus_model);
    }
    const bool own = variant < 2;
    port::FlashReplayBus& bus = own ? own_bus : paper_bus;
    bus.rewind();
    ModelCheck check;
    const std::uint32_t timed = runReplay(bus, plus_model, check, CompensationMode::kIlvsPlus, own);
    if (variant == 0) {
      const port::ReplayResult r = bus.result();
      passed = check == ModelCheck::kOk && r.passed() && g_node.steps() == 1000;
      reportReplay("ilvs_plus_replay", r, g_node.steps(), passed);
    }
    const char* const names[3] = {"ilvs-plus", "ilvs-plus-all-active", "ilvs-plus-on-paper-run"};
    reportSteps(plus_model.plus_gmr.count, names[variant], timed, calibration);
    if (check != ModelCheck::kOk || g_node.outputs().status.state != ControllerState::kServoing) {
      sh_write0("ilvs-m7-control: the ILVS+ timing model did not servo: timing not representative\n");
    }
  }
  return passed;
}

// AES-CMAC (the frames' authentication) per implementation and message length, timed like a
// step; RFC 4493's example 2 checked first on each, so a wrong cipher cannot report a cost.
ILVS_M7_HARNESS __attribute__((noinline)) bool timeCmac(const Calibration& c) {
  using namespace ilvs::crypto;
  static constexpr AesKey kKey = {0x2b, 0x7e, 0x15, 0x16, 0x28, 0xae, 0xd2, 0xa6,
                                  0xab, 0xf7, 0x15, 0x88, 0x09, 0xcf, 0x4f, 0x3c};
  static constexpr std::uint8_t kMessage[48] = {
      0x6b, 0xc1, 0xbe, 0xe2, 0x2e, 0x40, 0x9f, 0x96, 0xe9, 0x3d, 0x7e, 0x11, 0x73, 0x93, 0x17, 0x2a,
      0xae, 0x2d, 0x8a, 0x57, 0x1e, 0x03, 0xac, 0x9c, 0x9e, 0xb7, 0x6f, 0xac, 0x45, 0xaf, 0x8e, 0x51,
      0x30, 0xc8, 0x1c, 0x46, 0xa3, 0x5c, 0xe4, 0x11, 0xe5, 0xfb, 0xc1, 0x19, 0x1a, 0x0a, 0x52, 0xef};
  static constexpr AesBlock kMac16 = {0x07, 0x0a, 0x16, 0xb4, 0x6b, 0x4d, 0x41, 0x44,
                                      0xf7, 0x9b, 0xdd, 0x9d, 0xd0, 0x4a, 0x28, 0x7c};
  bool ok = true;
  Cmac cmac;  // the target's implementation (ILVS_AES_LOOKUP_TABLE on this one: see aes_cmac.hpp)
  cmac.setKey(kKey);
#pragma GCC unroll 1
  for (const std::size_t length : {std::size_t{16}, std::size_t{32}, std::size_t{48}}) {
    AesBlock mac;
    const std::uint32_t start = m7_systick_now();
    cmac.compute(kMessage, length, mac);
    const std::uint32_t ticks = m7_systick_elapsed(start, m7_systick_now());
    if (length == 16 && mac != kMac16) ok = false;
    sh_write0("ilvs-m7-control: cmac_instructions implementation=");
    sh_write0(kDefaultAesImplementation == AesImplementation::kBitPlanes ? "bit-planes" : "lookup-table");
    sh_write0(" bytes=");
    sh_write_u32(static_cast<std::uint32_t>(length));
    sh_write0(" instructions=");
    sh_write_fixed(instructions(ticks, c), 0);
    sh_write0("\n");
  }
  if (!ok) sh_write0("ilvs-m7-control: AES-CMAC does not reproduce RFC 4493 example 2\n");
  return ok;
}

// ---------------------------------------------------------------------------------------------
// The authenticated link

// The key slot, 32 bytes of flash of its own (mps2_an500.ld, .ilvs_key_slot): the AES-128 key (16),
// the boot seed (8, little endian), the marker "ILK1" (4) and the CRC-32 of the 28 bytes before it
// (4, little endian). Erased (0xFF) as built; provision_key.py writes it into a copy of the ELF.
extern "C" const std::uint8_t __ilvs_key_slot_start[];
constexpr std::size_t kKeySlotBytes = 32;
constexpr std::uint8_t kKeySlotMarker[4] = {'I', 'L', 'K', '1'};

enum class KeySlot : std::uint8_t { kProvisioned, kErased, kInvalid };

ILVS_M7_HARNESS std::uint32_t littleEndian(const std::uint8_t* bytes, int count) {  // up to 4 bytes
  std::uint32_t value = 0;
  for (int i = count - 1; i >= 0; --i) value = (value << 8) | bytes[i];
  return value;
}

// The port's start-up: the slot's key into `out` if it holds one (marker and CRC good). The caller
// hands it to CanNode::init (which expands it into the node's own state) and wipes its copy. The
// boot seed is the slot's as it is: the same at every boot, which only a timing image may do (a
// deployment's must never repeat under one key: docs/cross_targets.md).
ILVS_M7_HARNESS KeySlot readKeySlot(LinkKey& out) {
  const std::uint8_t* slot = __ilvs_key_slot_start;
  bool erased = true;
  bool marked = true;
  for (std::size_t i = 0; i < kKeySlotBytes; ++i) erased = erased && slot[i] == 0xFF;
  for (std::size_t i = 0; i < sizeof kKeySlotMarker; ++i) marked = marked && slot[24 + i] == kKeySlotMarker[i];
  Crc32 crc;
  crc.update(slot, 28);
  if (erased) return KeySlot::kErased;
  if (!marked || crc.value() != littleEndian(slot + 28, 4)) return KeySlot::kInvalid;
  for (std::size_t i = 0; i < out.key.size(); ++i) out.key[i] = slot[i];
  out.boot_seed = (std::uint64_t{littleEndian(slot + 20, 4)} << 32) | littleEndian(slot + 16, 4);
  return KeySlot::kProvisioned;
}

ILVS_M7_HARNESS void wipe(LinkKey& key) {  // through volatile, so that the stores are not dropped as dead
  volatile std::uint8_t* bytes = key.key.data();
  for (std::size_t i = 0; i < key.key.size(); ++i) bytes[i] = 0;
  *static_cast<volatile std::uint64_t*>(&key.boot_seed) = 0;
}

// The simulated host, in the instrumentation RAM: its session (its own boot seed: another
// device's), its receiver of the node's frames and its alive counters.
constexpr std::uint64_t kHostBootSeed = 0x686F7374u;
__attribute__((section(".measure"))) can::SessionAuth g_host_auth;
__attribute__((section(".measure"))) can::HostRx g_host_rx;
__attribute__((section(".measure"))) can::E2eSender g_host_tx;

ILVS_M7_HARNESS void startHost(bool authenticated, std::uint64_t boot_seed) {
  if (authenticated) {
    LinkKey key;
    readKeySlot(key);
    g_host_auth.start(can::AuthRole::kHost, key.key, boot_seed);
    wipe(key);
  }
  g_host_rx = can::HostRx{};
  g_host_rx.authenticateWith(authenticated ? &g_host_auth : nullptr);
}

struct HostTally {
  std::uint32_t pairs_sent = 0;    // twist pairs the node sent
  std::uint32_t pairs_taken = 0;   // of which the host's receiver took (authenticated: verified)
  std::uint32_t sessions = 0;      // the node's Session frames the host took
  std::uint32_t host_rejects = 0;  // frames of the node the host's receiver rejected
  bool overflow = false;           // a batch did not fit (a harness error)
  // The longest timed step (SysTick ticks) by what its period carried: a HostCommand (and perhaps a
  // feature set), a feature set and no command, neither.
  std::uint32_t worst_ticks[3] = {};
};

// The host's receiver takes what the node sent; twists also go to `bus` (compared with the recording).
ILVS_M7_HARNESS void hostTakes(const can::CanFrame* tx, std::size_t count, port::FlashReplayBus* bus,
                               HostTally& tally) {
  for (std::size_t i = 0; i < count; ++i) {
    const can::CanFrame& frame = tx[i];
    if (bus != nullptr && (frame.id == can::kIdTwistLinear || frame.id == can::kIdTwistAngular)) bus->send(frame);
    tally.pairs_sent += frame.id == can::kIdTwistLinear ? 1u : 0u;
    can::HostRxEvent event;
    if (g_host_rx.accept(frame, event) != can::FrameCheck::kOk) ++tally.host_rejects;
    tally.pairs_taken += event.has_twist ? 1u : 0u;
    tally.sessions += event.has_session ? 1u : 0u;
  }
}

// The paper's recorded run from the host's side, through a node with `model`: the recorded frames
// re-sent, each group followed by its authenticator when `authenticated` (signed here, outside the
// timed step). Lockstep: a step per Sync, the Sync authenticated too. Free-running (the port's
// fixed-rate loop): a step per recorded period at its Sync's time, no Sync sent. First the host
// sends its Session frame and learns the node's from the answer; free-running that answer is the
// node's first step, and the first period's frames wait for the second (so that Status falls on
// the same periods as in the recording). Returns the number of timed steps.
ILVS_M7_HARNESS __attribute__((noinline)) std::uint32_t runHostReplay(port::FlashReplayBus& bus, const ModelView& model,
                                                                      bool authenticated, bool lockstep,
                                                                      ModelCheck& check, HostTally& tally) {
  CanNodeConfig config = port::lockstepConfig(CompensationMode::kGmr, 2.0f, 500.0f);
  config.bus_synchronous = lockstep;
  config.authenticated = authenticated;
  {
    LinkKey key;
    readKeySlot(key);  // the caller saw it provisioned
    check = g_node.init(model, config, authenticated ? &key : nullptr);
    wipe(key);
  }
  startHost(authenticated, kHostBootSeed);
  g_host_tx = can::E2eSender{};
  tally = HostTally{};
  bus.rewind();

  constexpr std::size_t kBatch = 16;
  can::CanFrame rx[kBatch];
  can::CanFrame tx[kMaxTxFramesPerStep];
  std::size_t batched = 0;
  std::uint8_t fields[can::kMaxAuthFieldBytes];
  const auto add = [&](const can::CanFrame& frame) {
    if (batched < kBatch) {
      rx[batched++] = frame;
    } else {
      tally.overflow = true;
    }
  };
  const auto sign = [&](can::AuthGroup group, std::size_t length) {
    can::CanFrame authenticator;
    if (authenticated && can::encodeAuthenticator(group, fields, length, g_host_auth, g_host_tx, authenticator)) {
      add(authenticator);
    }
  };
  if (authenticated) add(can::encodeSession(can::kIdHostSession, g_host_auth.announcement(), g_host_tx));
  if (authenticated || !lockstep) {
    std::uint32_t ticks;
    hostTakes(tx, timedStep(0, rx, batched, tx, kMaxTxFramesPerStep, ticks), &bus, tally);
    batched = 0;
  }
  std::uint16_t set_raw[kFeatureDim] = {};
  std::uint8_t set_corners = 0;
  std::uint8_t set_sequence = 0;
  std::uint16_t set_time_ms = 0;
  bool first_period = !lockstep;
  bool period_command = false;
  bool period_set = false;
  std::uint32_t timed = 0;
  can::CanFrame frame;
  while (bus.receive(frame)) {
    const std::uint32_t id = frame.id;
    if (id == can::kIdHostCommand) {
      period_command = true;
      add(frame);
      const HostCommand command{static_cast<HostRequest>(frame.data[1] >> 4),
                                static_cast<CompensationMode>(frame.data[2])};
      sign(can::AuthGroup::kHostCommand, can::hostCommandAuthFields(command, fields));
      continue;
    }
    if (id != can::kIdSync) {  // a corner: the set's fields from its frames (docs/protocol.md)
      add(frame);
      const int corner = static_cast<int>(id - can::kIdFeatureCorner0) & 3;
      const std::uint8_t sequence = frame.data[3];
      if (set_corners == 0 || sequence != set_sequence) {
        set_corners = 0;
        set_sequence = sequence;
        set_time_ms = static_cast<std::uint16_t>((frame.data[1] >> 4) | (frame.data[2] << 4));
      }
      set_raw[2 * corner] = static_cast<std::uint16_t>(littleEndian(&frame.data[4], 2));
      set_raw[2 * corner + 1] = static_cast<std::uint16_t>(littleEndian(&frame.data[6], 2));
      set_corners = static_cast<std::uint8_t>(set_corners | (1u << corner));
      if (set_corners == 0xF) {
        period_set = true;
        sign(can::AuthGroup::kFeatureSet, can::featureSetAuthFields(set_sequence, set_time_ms, set_raw, fields));
        set_corners = 0;
      }
      continue;
    }
    const std::uint32_t sync_us = littleEndian(&frame.data[2], 4);
    if (lockstep) {
      add(frame);
      sign(can::AuthGroup::kSync, can::syncAuthFields(sync_us, fields));
    } else if (first_period) {
      first_period = false;
      continue;
    }
    std::uint32_t ticks;
    const std::size_t sent = timedStep(sync_us, rx, batched, tx, kMaxTxFramesPerStep, ticks);
    if (timed < kMaxSteps) g_step_ticks[timed++] = ticks;
    std::uint32_t& worst = tally.worst_ticks[period_command ? 0 : period_set ? 1 : 2];
    if (ticks > worst) worst = ticks;
    period_command = period_set = false;
    hostTakes(tx, sent, &bus, tally);
    batched = 0;
  }
  return timed;
}

// The rare rekey step, on the node of the last run (authenticated, free-running, servoing): the
// host restarts (another boot seed, so a new boot nonce) and announces it; the node redraws its
// own nonce (it has accepted frames under the old one), keys its three receive groups from it and
// its twist group from the host's nonce, and announces its new nonce at once. Timed at a Status
// step (its worst). The restarted host must then verify that step's twist and have a command of
// its own accepted under the node's new nonce. (The host's alive counters go on: a host that
// restarts them at 0 has its first Session frame dropped by the counter rule when the node's last
// one was 0 too, and rekeys with its next one, 100 ms later: docs/protocol.md.)
ILVS_M7_HARNESS __attribute__((noinline)) bool timeRekey(const Calibration& c) {
  constexpr std::uint32_t kPeriodUs = 2000;
  const std::uint32_t period = port::lockstepConfig(CompensationMode::kGmr, 2.0f, 500.0f).status_period_steps;
  std::uint64_t now_us = g_node.lastStepTimeUs();
  can::CanFrame tx[kMaxTxFramesPerStep];
  std::uint32_t ticks;
  while (g_node.steps() % period != 0) {  // unheard: the host is restarting
    now_us += kPeriodUs;
    timedStep(now_us, nullptr, 0, tx, kMaxTxFramesPerStep, ticks);
  }
  startHost(true, kHostBootSeed + 1);
  const std::uint32_t rejected = g_node.rejects().total();
  const can::CanFrame session = can::encodeSession(can::kIdHostSession, g_host_auth.announcement(), g_host_tx);
  now_us += kPeriodUs;
  std::size_t sent = timedStep(now_us, &session, 1, tx, kMaxTxFramesPerStep, ticks);
  const std::uint32_t rekey_ticks = ticks;
  HostTally tally;
  hostTakes(tx, sent, nullptr, tally);
  const HostCommand keep_alive{HostRequest::kKeepAlive, CompensationMode::kNone};
  can::CanFrame command[2] = {can::encodeHostCommand(keep_alive, g_host_tx), {}};
  std::uint8_t fields[can::kMaxAuthFieldBytes];
  const bool signed_command =
      can::encodeAuthenticator(can::AuthGroup::kHostCommand, fields, can::hostCommandAuthFields(keep_alive, fields),
                               g_host_auth, g_host_tx, command[1]);
  now_us += kPeriodUs;
  sent = timedStep(now_us, command, 2, tx, kMaxTxFramesPerStep, ticks);
  hostTakes(tx, sent, nullptr, tally);
  const bool passed = signed_command && tally.sessions == 1 && tally.pairs_sent == 2 && tally.pairs_taken == 2 &&
                      tally.host_rejects == 0 && g_node.rejects().total() == rejected &&
                      g_node.outputs().status.state == ControllerState::kServoing;
  sh_write0("ilvs-m7-control: rekey_step");
  if (c.linear) {
    sh_write0(" instructions=");
    sh_write_fixed(instructions(rekey_ticks, c), 0);
    sh_write0(" (ticks=");
    sh_write_u32(rekey_ticks);
    sh_write0(")");
  }
  sh_write0(passed ? " host_verified_twists=2 command_accepted=yes result=pass\n" : " result=FAIL\n");
  return passed;
}

// The recorded run through authenticated nodes (the slot holds a key): the paper's model (its
// twists checked against the recording), the all-active K = 11 model in lockstep (the same twists
// as its unauthenticated run) and free-running (the same twists as its unauthenticated free-running
// run, timed beside it), then the rekey step. Returns whether every check passed.
ILVS_M7_HARNESS __attribute__((noinline)) bool timeAuthenticated(port::FlashReplayBus& bus, const ModelView& model,
                                                                 const ModelView& all_active,
                                                                 std::uint64_t all_active_raw_sum,
                                                                 const Calibration& c) {
  struct Run {
    const char* name;
    bool authenticated;
    bool lockstep;
    bool all_active;
  };
  static constexpr Run kRuns[] = {
      {"auth-default-lockstep", true, true, false},
      {"auth-all-active-lockstep", true, true, true},
      {"all-active-free-running", false, false, true},
      {"auth-all-active-free-running", true, false, true},
  };
  bool passed = true;
  std::uint64_t free_running_raw_sum = 0;
#pragma GCC unroll 1
  for (const Run& run : kRuns) {
    HostTally tally;
    ModelCheck check;
    const ModelView& run_model = run.all_active ? all_active : model;
    const std::uint32_t timed = runHostReplay(bus, run_model, run.authenticated, run.lockstep, check, tally);
    const port::ReplayResult r = bus.result();
    bool ok = check == ModelCheck::kOk && !tally.overflow && tally.pairs_sent == 500 &&
              tally.pairs_taken == tally.pairs_sent && tally.host_rejects == 0 && g_node.rejects().total() == 0 &&
              g_node.outputs().status.state == ControllerState::kServoing &&
              g_node.outputs().status.authenticated == run.authenticated;
    if (!run.all_active) {
      ok = ok && r.twist_frames_compared == 1000 && r.twist_mismatches == 0;
    } else if (run.lockstep) {
      ok = ok && r.twist_abs_raw_sum == all_active_raw_sum;
    } else if (!run.authenticated) {
      free_running_raw_sum = r.twist_abs_raw_sum;
    } else {
      ok = ok && r.twist_abs_raw_sum == free_running_raw_sum;
    }
    sh_write0("ilvs-m7-control: host_replay model=");
    sh_write0(run.name);
    sh_write0(" twist_pairs_sent=");
    sh_write_u32(tally.pairs_sent);
    sh_write0(run.authenticated ? " verified_by_host=" : " taken_by_host=");
    sh_write_u32(tally.pairs_taken);
    sh_write0(" node_sessions=");
    sh_write_u32(tally.sessions);
    sh_write0(" node_rejects=");
    sh_write_u32(g_node.rejects().total());
    sh_write0(" twist_frames_compared=");
    sh_write_u32(r.twist_frames_compared);
    sh_write0(" twist_mismatches=");
    sh_write_u32(r.twist_mismatches);
    sh_write0(" twist_abs_sum=");
    sh_write_fixed(r.twist_abs_sum, 4);
    sh_write0(ok ? " result=pass\n" : " result=FAIL\n");
    if (c.linear) {
      const char* const kinds[3] = {" with_command=", " with_set=", " neither="};
      sh_write0("ilvs-m7-control: worst_step_by_period model=");
      sh_write0(run.name);
      for (int k = 0; k < 3; ++k) {
        sh_write0(kinds[k]);
        sh_write_fixed(instructions(tally.worst_ticks[k], c), 0);
      }
      sh_write0("\n");
    }
    reportSteps(run_model.gmr.count, run.name, timed, c);
    passed = passed && ok;
  }
  return timeRekey(c) && passed;
}

// Without a key an authenticated node refuses to run: no twist in 200 periods, and every Status
// says kSafeStop / kMissingKey.
ILVS_M7_HARNESS __attribute__((noinline)) bool checkMissingKey(port::FlashReplayBus& bus, const ModelView& model) {
  CanNodeConfig config = port::lockstepConfig(CompensationMode::kGmr, 2.0f, 500.0f);
  config.bus_synchronous = false;
  config.authenticated = true;
  g_node.init(model, config, nullptr);
  startHost(false, 0);
  bus.rewind();
  std::uint32_t twists = 0;
  std::uint32_t statuses = 0;
  bool refused = true;
  can::CanFrame frame;
  can::CanFrame tx[kMaxTxFramesPerStep];
  for (std::uint32_t i = 0; i < 200 && bus.receive(frame); ++i) {
    std::uint32_t ticks;
    const std::size_t sent = timedStep(2000u * i, &frame, 1, tx, kMaxTxFramesPerStep, ticks);
    for (std::size_t j = 0; j < sent; ++j) {
      const std::uint32_t id = tx[j].id;
      twists += (id == can::kIdTwistLinear || id == can::kIdTwistAngular || id == can::kIdTwistAuth) ? 1u : 0u;
      can::HostRxEvent event;
      g_host_rx.accept(tx[j], event);
      if (!event.has_status) continue;
      ++statuses;
      refused = refused && event.status.state == ControllerState::kSafeStop &&
                event.status.reason == StopReason::kMissingKey && event.status.authenticated;
    }
  }
  const bool passed = g_node.missingKey() && twists == 0 && statuses == 4 && refused;
  sh_write0("ilvs-m7-control: missing_key steps=200 twist_frames=");
  sh_write_u32(twists);
  sh_write0(" status_frames=");
  sh_write_u32(statuses);
  sh_write0(refused ? " all safe-stop/missing-key" : " NOT all safe-stop/missing-key");
  sh_write0(passed ? " result=pass\n" : " result=FAIL\n");
  return passed;
}

}  // namespace

ILVS_M7_HARNESS int main() {
  m7_systick_start();
  const Calibration calibration = calibrate();
  sh_write0("ilvs-m7-control: calibration ticks_per_instruction=");
  sh_write_fixed(calibration.ticks_per_instruction, 6);
  sh_write0(" overhead_ticks=");
  sh_write_u32(calibration.overhead_ticks);
  sh_write0(calibration.linear ? " icount=yes\n" : " icount=no (instruction counts need -icount)\n");

  port::FlashReplayBus bus(replay::kSimilarStartFrames, replay::kSimilarStartFramesCount, kTolerance);
  const ModelView model = defaultModel();
  ModelCheck check;
  const std::uint32_t timed = runReplay(bus, model, check);
  const port::ReplayResult r = bus.result();
  const bool passed = check == ModelCheck::kOk && r.passed() && g_node.steps() == 500;
  reportReplay("replay", r, g_node.steps(), passed);
  reportSteps(model.gmr.count, "default", timed, calibration);

  // The same frames through the K = 11 timing models.
  const GmrComponent* const timing_tables[2] = {kCycledGmr.data(), kAllActiveGmr.data()};
  const char* const timing_names[2] = {"cycled", "all-active"};
  ModelView all_active_model = model;
  std::uint64_t all_active_raw_sum = 0;
  for (int t = 0; t < 2; ++t) {
    ModelView timing_model = model;
    timing_model.gmr.components = timing_tables[t];
    timing_model.gmr.count = kTimingComponents;
    timing_model.crc32 = timingModelCrc(timing_model);
    bus.rewind();
    const std::uint32_t timed11 = runReplay(bus, timing_model, check);
    reportSteps(kTimingComponents, timing_names[t], timed11, calibration);
    all_active_model = timing_model;  // the last one
    all_active_raw_sum = bus.result().twist_abs_raw_sum;
    if (check != ModelCheck::kOk || g_node.outputs().status.state != ControllerState::kServoing) {
      sh_write0("ilvs-m7-control: the K=11 timing model did not servo: timing not representative\n");
    }
  }

  const bool plus_passed = timeIlvsPlus(bus, model, calibration);
  const bool cmac_passed = timeCmac(calibration);

  // The authenticated link: the key slot, the refusal without a key, and with one the timed runs.
  LinkKey key;
  const KeySlot slot = readKeySlot(key);
  wipe(key);
  sh_write0(slot == KeySlot::kProvisioned ? "ilvs-m7-control: key_slot=provisioned\n"
            : slot == KeySlot::kErased    ? "ilvs-m7-control: key_slot=erased (no key: authenticated steps not timed)\n"
                                          : "ilvs-m7-control: key_slot=invalid (marker or CRC wrong: no key)\n");
  const bool missing_key_passed = checkMissingKey(bus, model);
  const bool auth_passed =
      slot != KeySlot::kProvisioned || timeAuthenticated(bus, model, all_active_model, all_active_raw_sum, calibration);

  sh_write0("ilvs-m7-control: stack_peak_bytes=");
  sh_write_u32(m7_stack_peak_bytes());
  sh_write0(" stack_size_bytes=");
  sh_write_u32(m7_stack_size_bytes());
  sh_write0("\n");
  return passed && plus_passed && cmac_passed && missing_key_passed && auth_passed ? 0 : 1;
}
