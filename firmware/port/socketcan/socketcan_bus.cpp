#include "port/socketcan/socketcan_bus.hpp"

#include <cerrno>
#include <cstring>

#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

namespace ilvs::port {

namespace {
constexpr std::size_t kMaxFilters = 64;

std::string errnoText(const char* what, int err) {
  if (err == EAFNOSUPPORT) return std::string(what) + ": this kernel has no SocketCAN (CONFIG_CAN, can-raw)";
  return std::string(what) + ": " + std::strerror(err);
}
}  // namespace

SocketCanBus::~SocketCanBus() { close(); }

void SocketCanBus::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

bool SocketCanBus::kernelHasSocketCan(std::string& reason) {
  const int fd = ::socket(PF_CAN, SOCK_RAW, CAN_RAW);
  if (fd < 0) {
    reason = errnoText("socket(PF_CAN, SOCK_RAW, CAN_RAW)", errno);
    return false;
  }
  ::close(fd);
  return true;
}

bool SocketCanBus::open(const std::string& interface, const std::uint32_t* rx_ids, std::size_t rx_id_count,
                        std::string& error) {
  close();
  stats_ = SocketCanStats{};
  interface_ = interface;
  if (interface.empty() || interface.size() >= IFNAMSIZ) {
    error = "CAN interface name '" + interface + "' is empty or too long";
    return false;
  }
  if (rx_id_count > kMaxFilters) {
    error = "too many receive filters";
    return false;
  }
  const int fd = ::socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
  if (fd < 0) {
    error = errnoText("socket(PF_CAN)", errno);
    return false;
  }
  auto fail = [&](const char* what) {
    error = errnoText(what, errno);
    ::close(fd);
    return false;
  };
  // Only our IDs: standard frames, data (not remote) frames.
  can_filter filters[kMaxFilters];
  for (std::size_t i = 0; i < rx_id_count; ++i) {
    filters[i].can_id = rx_ids[i] & CAN_SFF_MASK;
    filters[i].can_mask = CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG;
  }
  if (rx_id_count > 0 &&
      ::setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FILTER, filters, static_cast<socklen_t>(rx_id_count * sizeof(can_filter))) < 0) {
    return fail("setsockopt(CAN_RAW_FILTER)");
  }
  const can_err_mask_t error_mask = CAN_ERR_MASK;
  if (::setsockopt(fd, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &error_mask, sizeof error_mask) < 0) {
    return fail("setsockopt(CAN_RAW_ERR_FILTER)");
  }
  const int on = 1;
  if (::setsockopt(fd, SOL_SOCKET, SO_TIMESTAMP, &on, sizeof on) < 0) return fail("setsockopt(SO_TIMESTAMP)");
  if (::setsockopt(fd, SOL_SOCKET, SO_RXQ_OVFL, &on, sizeof on) < 0) return fail("setsockopt(SO_RXQ_OVFL)");

  ifreq request{};
  std::strncpy(request.ifr_name, interface.c_str(), IFNAMSIZ - 1);
  if (::ioctl(fd, SIOCGIFINDEX, &request) < 0) {
    error = "CAN interface '" + interface + "': " + std::strerror(errno);
    ::close(fd);
    return false;
  }
  sockaddr_can address{};
  address.can_family = AF_CAN;
  address.can_ifindex = request.ifr_ifindex;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&address), sizeof address) < 0) return fail("bind(CAN socket)");
  fd_ = fd;
  return true;
}

int SocketCanBus::requestReceiveQueueBytes(int bytes) {
  if (fd_ < 0) return 0;
  if (::setsockopt(fd_, SOL_SOCKET, SO_RCVBUFFORCE, &bytes, sizeof bytes) < 0 &&
      ::setsockopt(fd_, SOL_SOCKET, SO_RCVBUF, &bytes, sizeof bytes) < 0) {
    return 0;
  }
  int granted = 0;
  socklen_t length = sizeof granted;
  if (::getsockopt(fd_, SOL_SOCKET, SO_RCVBUF, &granted, &length) < 0) return 0;
  return granted;  // the kernel doubles the request for its bookkeeping and reports that
}

bool SocketCanBus::receive(can::CanFrame& frame) {
  std::uint64_t ignored;
  return receive(frame, ignored);
}

bool SocketCanBus::receive(can::CanFrame& frame, std::uint64_t& kernel_time_us) {
  if (fd_ < 0) return false;
  for (;;) {
    can_frame raw{};
    iovec io{&raw, sizeof raw};
    alignas(cmsghdr) char control[CMSG_SPACE(sizeof(timeval)) + CMSG_SPACE(sizeof(std::uint32_t))];
    msghdr message{};
    message.msg_iov = &io;
    message.msg_iovlen = 1;
    message.msg_control = control;
    message.msg_controllen = sizeof control;
    const ssize_t n = ::recvmsg(fd_, &message, MSG_DONTWAIT);
    if (n < 0) return false;  // EAGAIN: nothing pending (other errors: nothing usable either)
    kernel_time_us = 0;
    for (cmsghdr* c = CMSG_FIRSTHDR(&message); c != nullptr; c = CMSG_NXTHDR(&message, c)) {
      if (c->cmsg_level != SOL_SOCKET) continue;
      if (c->cmsg_type == SO_TIMESTAMP) {
        timeval tv;
        std::memcpy(&tv, CMSG_DATA(c), sizeof tv);
        kernel_time_us = static_cast<std::uint64_t>(tv.tv_sec) * 1000000u + static_cast<std::uint64_t>(tv.tv_usec);
      } else if (c->cmsg_type == SO_RXQ_OVFL) {
        std::uint32_t dropped;  // the kernel's running total for this socket
        std::memcpy(&dropped, CMSG_DATA(c), sizeof dropped);
        stats_.rx_kernel_drops = dropped;
      }
    }
    if (static_cast<std::size_t>(n) != sizeof(can_frame)) {  // a CAN FD frame or a short read
      ++stats_.rx_ignored;
      continue;
    }
    if ((raw.can_id & CAN_ERR_FLAG) != 0) {
      ++stats_.error_frames;
      stats_.last_error_class = raw.can_id & CAN_ERR_MASK;
      // linux/can/error.h: a controller problem's kind is in data[1].
      if ((raw.can_id & CAN_ERR_CRTL) != 0 && raw.can_dlc >= 2 && (raw.data[1] & CAN_ERR_CRTL_RX_OVERFLOW) != 0) {
        ++stats_.rx_controller_overruns;
      }
      continue;
    }
    if ((raw.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG)) != 0 || raw.can_dlc > 8) {
      ++stats_.rx_ignored;
      continue;
    }
    frame.id = raw.can_id & CAN_SFF_MASK;
    frame.dlc = raw.can_dlc;
    std::memset(frame.data, 0, sizeof frame.data);
    std::memcpy(frame.data, raw.data, raw.can_dlc);
    ++stats_.rx_frames;
    return true;
  }
}

bool SocketCanBus::send(const can::CanFrame& frame) {
  if (fd_ < 0) return false;
  can_frame raw{};
  raw.can_id = frame.id & CAN_SFF_MASK;
  raw.can_dlc = frame.dlc <= 8 ? frame.dlc : 8;
  std::memcpy(raw.data, frame.data, raw.can_dlc);
  const ssize_t n = ::send(fd_, &raw, sizeof raw, MSG_DONTWAIT);
  if (n != static_cast<ssize_t>(sizeof raw)) {
    ++stats_.tx_dropped;  // ENOBUFS / EAGAIN: the queue is full; the next period sends anew
    stats_.last_tx_errno = n < 0 ? errno : EIO;
    return false;
  }
  ++stats_.tx_frames;
  return true;
}

bool SocketCanBus::waitReadable(std::int64_t timeout_us) {
  if (fd_ < 0) return false;
  if (timeout_us < 0) timeout_us = 0;
  pollfd p{fd_, POLLIN, 0};
  const timespec timeout{static_cast<time_t>(timeout_us / 1000000), static_cast<long>((timeout_us % 1000000) * 1000)};
  return ::ppoll(&p, 1, &timeout, nullptr) > 0 && (p.revents & POLLIN) != 0;
}

}  // namespace ilvs::port
