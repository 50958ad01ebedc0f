// AES-128 (FIPS 197) and AES-CMAC (NIST SP 800-38B, RFC 4493): the message authentication of
// the CAN protocol, shared by the firmware and every host-side peer. No heap, no exceptions, no
// state beyond the expanded key; the key is never logged or copied out.
//
// Two implementations of the block cipher behind one interface, chosen per target at build time:
//  - bit planes (the default): the state held as 8 words, word b carrying bit b of all 16 bytes,
//    and the S-box computed as the GF(2⁸) inverse (x²⁵⁴) and the affine map, on all 16 bytes at
//    once. No memory access and no branch depends on the key or the data: for cores with a data
//    cache (x86-64, the aarch64 Linux controllers), where a table lookup's time shows its index.
//  - lookup table (ILVS_AES_LOOKUP_TABLE): one 1 KiB table of S-box × MixColumns column words
//    (the "T-table" form), several times fewer instructions, for cores that read the table from
//    memory without a data cache (tightly coupled memory, or any memory with the cache off), where
//    a lookup takes the same time whatever its index. docs/protocol.md says which targets use which.
// On x86-64 the bit-plane build hands each block to the CPU's AES instructions (AES-NI: constant
// time by design, and some 50 times faster) when the CPU has them; useAesInstructions(false) pins
// the bit planes (the tests run both).
// Both are tested against FIPS 197 and RFC 4493 and against each other; CMAC against OpenSSL's.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

namespace ilvs::crypto {

inline constexpr std::size_t kAesBlockBytes = 16;
using AesBlock = std::array<std::uint8_t, kAesBlockBytes>;
using AesKey = std::array<std::uint8_t, 16>;

enum class AesImplementation { kBitPlanes, kLookupTable };

#if defined(ILVS_AES_LOOKUP_TABLE)
inline constexpr AesImplementation kDefaultAesImplementation = AesImplementation::kLookupTable;
#else
inline constexpr AesImplementation kDefaultAesImplementation = AesImplementation::kBitPlanes;
#endif

// AES-128 encryption of single blocks with one expanded key (FIPS 197, §5.1 and §5.2).
template <AesImplementation kImplementation>
class Aes128T {
 public:
  void setKey(const AesKey& key);
  // out = E_K(in); in and out may be the same block.
  void encrypt(const AesBlock& in, AesBlock& out) const;

 private:
  template <AesImplementation>
  friend class CmacT;
  // The block as 4 little-endian column words (word c = bytes 4c..4c+3), encrypted in place: CMAC
  // chains its blocks in this form, without converting to bytes and back between them.
  void encryptWords(std::uint32_t (&state)[4]) const;

  // The 11 round keys: as 44 little-endian column words (lookup table, AES instructions) or as
  // 11 × 8 bit planes.
  std::array<std::uint32_t, kImplementation == AesImplementation::kLookupTable ? 44 : 88> round_keys_{};
  bool instructions_ = false;  // bit planes: this key runs on the CPU's AES instructions
};

// AES-CMAC (RFC 4493): a 16-byte MAC of a message of any length under one key.
template <AesImplementation kImplementation>
class CmacT {
 public:
  void setKey(const AesKey& key);  // derives the subkeys K1, K2 (RFC 4493 §2.3)
  void compute(const std::uint8_t* message, std::size_t length, AesBlock& mac) const;
  // The MAC of `message`, truncated to its first `tag_bytes` (1..16), equals `tag`. The compare
  // reads every byte whatever differs (no early exit).
  bool verify(const std::uint8_t* message, std::size_t length, const std::uint8_t* tag, std::size_t tag_bytes) const;
  // The same MACs for a message in a buffer that may be padded in place: `buffer` holds the
  // `length` bytes of the message, then zeros to the end of its last 16-byte block (when `length`
  // is not a whole number of blocks, or is 0: at least one, where the padding's 0x80 is written).
  // Every block is then read as words, none byte by byte.
  void computeZeroPadded(std::uint8_t* buffer, std::size_t length, AesBlock& mac) const;
  bool verifyZeroPadded(std::uint8_t* buffer, std::size_t length, const std::uint8_t* tag, std::size_t tag_bytes) const;

 private:
  // RFC 4493 §2.4 into `x` (the MAC as column words); `padded`: the buffer form above.
  void chain(const std::uint8_t* message, std::size_t length, bool padded, std::uint32_t (&x)[4]) const;
  bool tagMatches(const std::uint32_t (&x)[4], const std::uint8_t* tag, std::size_t tag_bytes) const;

  Aes128T<kImplementation> aes_;
  std::uint32_t k1_[4] = {}, k2_[4] = {};  // the subkeys as little-endian words, as the state
};

// The target's implementation; the other one is only linked where a test names it.
using Aes128 = Aes128T<kDefaultAesImplementation>;
using Cmac = CmacT<kDefaultAesImplementation>;

// x86-64, bit planes: whether keys set from now on use the CPU's AES instructions where it has them
// (default: yes). Elsewhere a no-op. aesInstructionsInUse(): they are allowed and present.
void useAesInstructions(bool allowed);
bool aesInstructionsInUse();

// The S-box of either implementation for one byte (tests: the two agree on all 256).
std::uint8_t aesSubByte(std::uint8_t x, AesImplementation implementation);

}  // namespace ilvs::crypto
