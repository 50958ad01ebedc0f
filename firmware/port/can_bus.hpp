// The firmware's view of a CAN bus: the only way the application reaches the bus.
//
// Implementations: loopback/ (in-process, for tests and machines without CAN); SocketCAN and
// a Cortex-M driver live beside it when a port needs them.
//
// Error contract: receive() returns false when no frame is pending; send() returns false when
// the frame could not be queued (full queue, bus off): the caller counts it and goes on, it never
// blocks or retries inside the control period.
// Real-time: both calls are non-blocking and do not allocate.
#pragma once

#include <cstdint>

#include "ilvs/protocol/can_protocol.hpp"

namespace ilvs::port {

class CanBus {
 public:
  virtual bool receive(can::CanFrame& frame) = 0;
  virtual bool send(const can::CanFrame& frame) = 0;
  // Frames lost on the way in, before receive() could return them (a full kernel receive queue,
  // a controller's receive FIFO overrun): losses, not rejects. 0 where the port cannot lose any.
  virtual std::uint64_t receiveQueueDrops() const { return 0; }

 protected:
  ~CanBus() = default;  // not owned through this interface
};

}  // namespace ilvs::port
