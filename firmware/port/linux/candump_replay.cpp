#include "port/linux/candump_replay.hpp"

#include <cstdio>
#include <deque>
#include <fstream>
#include <stdexcept>

namespace ilvs::port {

namespace {

std::string hexOf(const can::CanFrame& frame) {
  char text[can::kDlc * 2 + 8];
  int n = std::snprintf(text, sizeof text, "%03X#", static_cast<unsigned>(frame.id));
  for (int i = 0; i < frame.dlc && i < 8; ++i) n += std::snprintf(text + n, sizeof text - n, "%02X", frame.data[i]);
  return text;
}

// Status without what only the live loop knows: the overrun count and the Overrun fault bit.
bool sameStatusButOverruns(const can::CanFrame& a, const can::CanFrame& b) {
  if (a.dlc != b.dlc) return false;
  for (int i = 1; i < 7; ++i) {  // byte 0 is the CRC over byte 7 too
    const std::uint8_t mask = i == 3 ? static_cast<std::uint8_t>(~fault_bits::kOverrun) : 0xFF;
    if ((a.data[i] & mask) != (b.data[i] & mask)) return false;
  }
  return true;
}

}  // namespace

std::vector<CandumpEntry> readCandumpLog(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open");
  std::vector<CandumpEntry> entries;
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (line.empty()) continue;
    CandumpEntry entry;
    std::string reason;
    switch (parseCandumpLine(line, entry, reason)) {
      case CandumpParse::kFrame: entries.push_back(entry); break;
      case CandumpParse::kNotIlvs: break;
      case CandumpParse::kMalformed:
        throw std::runtime_error(path + ":" + std::to_string(number) + ": not a candump log line (" + reason + ")");
    }
  }
  return entries;
}

ReplayReport replayIntoCore(const std::vector<CandumpEntry>& log, const ModelView& model, const CanNodeConfig& config,
                            const LinkKey* key) {
  ReplayReport report;
  CanNode node;
  report.model_check = node.init(model, config, key);
  std::vector<can::CanFrame> pending;
  std::deque<can::CanFrame> expected;  // what the replayed step sent, still to be matched
  auto mismatch = [&](const std::string& what) {
    if (report.mismatches++ == 0) report.first_mismatch = what;
  };
  for (std::size_t i = 0; i < log.size(); ++i) {
    const can::CanFrame& frame = log[i].frame;
    if (can::receivedByFirmware(frame.id)) {
      pending.push_back(frame);
      ++report.frames_in;
      continue;
    }
    if (!can::receivedByHost(frame.id)) {
      ++report.foreign_frames;
      continue;
    }
    ++report.frames_out;
    // A new step: the previous one's frames all matched, or a twist pair where the replay sent none.
    if (expected.empty() || (frame.id == can::kIdTwistLinear && expected.front().id != can::kIdTwistLinear)) {
      for (const can::CanFrame& left : expected) mismatch("step " + std::to_string(report.steps) + ": the replay also sent " + hexOf(left));
      expected.clear();
      can::CanFrame tx[kMaxTxFramesPerStep];
      const std::size_t sent = node.step(log[i].time_us, pending.data(), pending.size(), 0, tx, kMaxTxFramesPerStep);
      pending.clear();
      ++report.steps;
      for (std::size_t k = 0; k < sent; ++k) expected.push_back(tx[k]);
    }
    const std::string where = "log entry " + std::to_string(i + 1) + " (step " + std::to_string(report.steps) + ")";
    if (expected.empty()) {
      mismatch(where + ": logged " + hexOf(frame) + ", the replay sent nothing");
      continue;
    }
    const can::CanFrame replayed = expected.front();
    expected.pop_front();
    bool same = replayed.id == frame.id && replayed.dlc == frame.dlc;
    if (same && frame.id == can::kIdStatus) {
      same = sameStatusButOverruns(replayed, frame);
    } else if (same) {
      for (int k = 0; k < frame.dlc; ++k) same = same && replayed.data[k] == frame.data[k];
    }
    if (!same) mismatch(where + ": logged " + hexOf(frame) + ", replayed " + hexOf(replayed));
  }
  return report;
}

}  // namespace ilvs::port
