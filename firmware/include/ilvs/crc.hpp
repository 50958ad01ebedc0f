// Checksums used by the CAN protection (CRC-8) and by the model integrity check (CRC-32).
//
// Both are table-driven with tables built at compile time; pure functions, no state, real-time safe.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

namespace ilvs {

// CRC-8 SAE J1850 as used by AUTOSAR E2E Profile 1: polynomial 0x1D, MSB first.
// The protocol starts from kCrc8Init and applies kCrc8XorOut at the end, so that
// crc8J1850("123456789") == 0x4B.
inline constexpr std::uint8_t kCrc8Init = 0xFF;
inline constexpr std::uint8_t kCrc8XorOut = 0xFF;

namespace detail {
constexpr std::array<std::uint8_t, 256> makeCrc8Table() {
  std::array<std::uint8_t, 256> table{};
  for (int i = 0; i < 256; ++i) {
    std::uint8_t crc = static_cast<std::uint8_t>(i);
    for (int bit = 0; bit < 8; ++bit) {
      crc = static_cast<std::uint8_t>((crc & 0x80u) ? ((crc << 1) ^ 0x1Du) : (crc << 1));
    }
    table[static_cast<std::size_t>(i)] = crc;
  }
  return table;
}
inline constexpr std::array<std::uint8_t, 256> kCrc8Table = makeCrc8Table();

// CRC-32 (IEEE 802.3, reflected, polynomial 0xEDB88320).
constexpr std::array<std::uint32_t, 256> makeCrc32Table() {
  std::array<std::uint32_t, 256> table{};
  for (std::uint32_t i = 0; i < 256; ++i) {
    std::uint32_t crc = i;
    for (int bit = 0; bit < 8; ++bit) crc = (crc & 1u) ? ((crc >> 1) ^ 0xEDB88320u) : (crc >> 1);
    table[i] = crc;
  }
  return table;
}
inline constexpr std::array<std::uint32_t, 256> kCrc32Table = makeCrc32Table();
}  // namespace detail

// Continues a CRC-8 J1850 register over `size` bytes (no init, no final xor).
constexpr std::uint8_t crc8J1850Update(std::uint8_t crc, const std::uint8_t* bytes, std::size_t size) {
  for (std::size_t i = 0; i < size; ++i) crc = detail::kCrc8Table[crc ^ bytes[i]];
  return crc;
}

// Complete CRC-8 J1850 (init 0xFF, final xor 0xFF) of a byte string.
constexpr std::uint8_t crc8J1850(const std::uint8_t* bytes, std::size_t size) {
  return static_cast<std::uint8_t>(crc8J1850Update(kCrc8Init, bytes, size) ^ kCrc8XorOut);
}

// Running CRC-32: start with Crc32{}, feed bytes, read value(). crc32("123456789") == 0xCBF43926.
class Crc32 {
 public:
  constexpr void update(const std::uint8_t* bytes, std::size_t size) {
    for (std::size_t i = 0; i < size; ++i) register_ = detail::kCrc32Table[(register_ ^ bytes[i]) & 0xFFu] ^ (register_ >> 8);
  }
  constexpr void updateU32(std::uint32_t word) {  // little-endian, whatever the host's order
    const std::uint8_t bytes[4] = {static_cast<std::uint8_t>(word), static_cast<std::uint8_t>(word >> 8),
                                   static_cast<std::uint8_t>(word >> 16), static_cast<std::uint8_t>(word >> 24)};
    update(bytes, 4);
  }
  constexpr std::uint32_t value() const { return register_ ^ 0xFFFFFFFFu; }

 private:
  std::uint32_t register_ = 0xFFFFFFFFu;
};

}  // namespace ilvs
