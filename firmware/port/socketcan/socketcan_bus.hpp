// SocketCAN (Linux raw CAN socket) as the firmware's CanBus, and as the host simulator's.
//
// - Receive filters: only the given standard IDs reach the socket (the kernel drops the rest),
//   plus error frames, which are counted and never returned as data. An error frame saying the
//   controller's receive FIFO overflowed (CAN_ERR_CRTL_RX_OVERFLOW) also counts as a loss: the
//   frames it dropped never reach the socket.
// - Non-blocking: receive() returns false when nothing is pending; waitReadable() polls with a
//   timeout for loops that want to sleep until a frame arrives.
// - A full transmit queue (ENOBUFS, EAGAIN) drops the frame and counts it: the loop never blocks.
// - Kernel receive timestamps (SO_TIMESTAMP, CLOCK_REALTIME) come with every frame; the kernel's
//   own receive-queue drops (SO_RXQ_OVFL) are counted.
//
// Error contract: open() returns false and fills `error` (errno text, and for EAFNOSUPPORT the
// plain reason "this kernel has no SocketCAN"). After a successful open(), receive() and send()
// make one system call each, do not allocate and never throw.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

#include "port/can_bus.hpp"

namespace ilvs::port {

struct SocketCanStats {
  std::uint64_t rx_frames = 0;        // data frames returned by receive()
  std::uint64_t rx_ignored = 0;       // extended-ID, remote or CAN FD frames (not ilvs frames)
  std::uint64_t rx_kernel_drops = 0;  // frames the kernel dropped on a full receive queue
  std::uint64_t error_frames = 0;     // CAN error frames (bus errors, controller problems, bus-off)
  std::uint64_t rx_controller_overruns = 0;  // of those, the controller's receive FIFO overflowed:
                                             // at least one frame lost each (the driver reports
                                             // overruns, not how many frames)
  std::uint32_t last_error_class = 0; // CAN_ERR_* class bits of the last error frame
  std::uint64_t tx_frames = 0;
  std::uint64_t tx_dropped = 0;       // transmit queue full (ENOBUFS/EAGAIN) or another write error
  int last_tx_errno = 0;
};

// The receive queue a host-side peer asks for (requestReceiveQueueBytes): a simulation on a
// starved machine may not read for seconds; 4 MiB holds some 5000 frames, 20 s of a slowed
// controller's stream. The firmware keeps the kernel's default: it reads every period.
inline constexpr int kHostReceiveQueueBytes = 4 << 20;

class SocketCanBus final : public CanBus {
 public:
  SocketCanBus() = default;
  SocketCanBus(const SocketCanBus&) = delete;
  SocketCanBus& operator=(const SocketCanBus&) = delete;
  ~SocketCanBus();

  // Opens a raw socket on `interface`, receiving only `rx_ids` (standard 11-bit IDs) and error
  // frames. `rx_ids` empty: receive every standard-ID frame.
  bool open(const std::string& interface, const std::uint32_t* rx_ids, std::size_t rx_id_count, std::string& error);
  void close();
  bool isOpen() const { return fd_ >= 0; }
  // Asks for a receive queue of `bytes` (SO_RCVBUFFORCE where privileged, else SO_RCVBUF up to the
  // kernel's rmem_max); returns the size the kernel granted, 0 on an error. For a peer that may
  // stall for longer than the default queue (about 200 KiB, a few hundred frames) lasts.
  int requestReceiveQueueBytes(int bytes);

  bool receive(can::CanFrame& frame) override;
  // The same, with the kernel's receive time in µs since the epoch (CLOCK_REALTIME).
  bool receive(can::CanFrame& frame, std::uint64_t& kernel_time_us);
  bool send(const can::CanFrame& frame) override;
  // The kernel queue's drops and the controller's receive overruns (a lower bound on its losses).
  std::uint64_t receiveQueueDrops() const override { return stats_.rx_kernel_drops + stats_.rx_controller_overruns; }

  // Sleeps until a frame (or an error frame) is pending or `timeout_us` passed; true if readable.
  bool waitReadable(std::int64_t timeout_us);
  // The socket, for a caller that polls several buses at once (-1 when closed).
  int fileDescriptor() const { return fd_; }

  const SocketCanStats& stats() const { return stats_; }
  const std::string& interface() const { return interface_; }

  // Whether this kernel can open CAN sockets at all; `reason` says why not.
  static bool kernelHasSocketCan(std::string& reason);

 private:
  int fd_ = -1;
  std::string interface_;
  SocketCanStats stats_{};
};

}  // namespace ilvs::port
