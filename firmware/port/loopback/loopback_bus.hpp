// In-process CAN bus: two endpoints joined by two fixed-size FIFOs (no heap), so the firmware
// and a host-side peer in the same process talk through real frames. Used by tests and by the
// main job on machines without SocketCAN.
//
// Like a real bus it drops frames when a receiver's queue is full (counted in dropped()).
// Not thread-safe: both endpoints are driven from one thread.
#pragma once

#include <cstddef>
#include <cstdint>

#include "port/can_bus.hpp"

namespace ilvs::port {

template <std::size_t Capacity> class FrameQueue {
 public:
  bool push(const can::CanFrame& frame) {
    if (size_ == Capacity) return false;
    frames_[(head_ + size_) % Capacity] = frame;
    ++size_;
    return true;
  }
  bool pop(can::CanFrame& frame) {
    if (size_ == 0) return false;
    frame = frames_[head_];
    head_ = (head_ + 1) % Capacity;
    --size_;
    return true;
  }
  std::size_t size() const { return size_; }

 private:
  can::CanFrame frames_[Capacity] = {};
  std::size_t head_ = 0;
  std::size_t size_ = 0;
};

class LoopbackBus {
 public:
  static constexpr std::size_t kQueueFrames = 64;

  class Endpoint final : public CanBus {
   public:
    bool receive(can::CanFrame& frame) override { return inbox_->pop(frame); }
    bool send(const can::CanFrame& frame) override {
      if (outbox_->push(frame)) return true;
      ++*dropped_;
      return false;
    }

   private:
    friend class LoopbackBus;
    FrameQueue<kQueueFrames>* inbox_ = nullptr;
    FrameQueue<kQueueFrames>* outbox_ = nullptr;
    std::uint32_t* dropped_ = nullptr;
  };

  LoopbackBus() {
    firmware_.inbox_ = &to_firmware_;
    firmware_.outbox_ = &to_host_;
    firmware_.dropped_ = &dropped_;
    host_.inbox_ = &to_host_;
    host_.outbox_ = &to_firmware_;
    host_.dropped_ = &dropped_;
  }
  LoopbackBus(const LoopbackBus&) = delete;
  LoopbackBus& operator=(const LoopbackBus&) = delete;

  Endpoint& firmware() { return firmware_; }
  Endpoint& host() { return host_; }
  std::uint32_t dropped() const { return dropped_; }

 private:
  FrameQueue<kQueueFrames> to_firmware_;
  FrameQueue<kQueueFrames> to_host_;
  std::uint32_t dropped_ = 0;
  Endpoint firmware_;
  Endpoint host_;
};

}  // namespace ilvs::port
