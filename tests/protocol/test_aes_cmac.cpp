// AES-128 and AES-CMAC: the published vectors (FIPS 197, RFC 4493) for both implementations, the
// two against each other, and the truncated verification.
#include <gtest/gtest.h>

#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "ilvs/protocol/aes_cmac.hpp"

namespace ilvs::crypto {
namespace {

std::vector<std::uint8_t> fromHex(const std::string& hex) {
  std::vector<std::uint8_t> out;
  for (std::size_t i = 0; i + 1 < hex.size(); i += 2) out.push_back(static_cast<std::uint8_t>(std::stoi(hex.substr(i, 2), nullptr, 16)));
  return out;
}

template <std::size_t N>
std::array<std::uint8_t, N> array(const std::string& hex) {
  const std::vector<std::uint8_t> bytes = fromHex(hex);
  std::array<std::uint8_t, N> out{};
  EXPECT_EQ(bytes.size(), N);
  for (std::size_t i = 0; i < N && i < bytes.size(); ++i) out[i] = bytes[i];
  return out;
}

// Every implementation through one test body: the bit planes in software, the bit-plane build on
// the CPU's AES instructions (x86-64 with AES-NI; elsewhere the same software again), the table.
template <typename Test>
void withEach(Test test) {
  useAesInstructions(false);
  test(Aes128T<AesImplementation::kBitPlanes>{}, CmacT<AesImplementation::kBitPlanes>{}, "bit planes");
  useAesInstructions(true);
  test(Aes128T<AesImplementation::kBitPlanes>{}, CmacT<AesImplementation::kBitPlanes>{},
       aesInstructionsInUse() ? "AES instructions" : "bit planes (no AES instructions on this CPU)");
  test(Aes128T<AesImplementation::kLookupTable>{}, CmacT<AesImplementation::kLookupTable>{}, "lookup table");
}

TEST(AesCmac, EncryptsTheFips197Vectors) {
  struct Vector {
    const char *key, *plain, *cipher;
  };
  const Vector vectors[] = {
      // Appendix B (the cipher example) and Appendix C.1 (AES-128).
      {"2b7e151628aed2a6abf7158809cf4f3c", "3243f6a8885a308d313198a2e0370734", "3925841d02dc09fbdc118597196a0b32"},
      {"000102030405060708090a0b0c0d0e0f", "00112233445566778899aabbccddeeff", "69c4e0d86a7b0430d8cdb78070b4c55a"},
  };
  withEach([&](auto aes, auto, const char* name) {
    for (const Vector& v : vectors) {
      aes.setKey(array<16>(v.key));
      AesBlock out;
      aes.encrypt(array<16>(v.plain), out);
      EXPECT_EQ(out, array<16>(v.cipher)) << name << ", key " << v.key;
    }
  });
}

TEST(AesCmac, ComputesTheRfc4493Examples) {
  const AesKey key = array<16>("2b7e151628aed2a6abf7158809cf4f3c");
  const std::vector<std::uint8_t> message = fromHex(
      "6bc1bee22e409f96e93d7e117393172aae2d8a571e03ac9c9eb76fac45af8e51"
      "30c81c46a35ce411e5fbc1191a0a52eff69f2445df4f9b17ad2b417be66c3710");
  struct Example {
    std::size_t length;
    const char* mac;
  };
  const Example examples[] = {{0, "bb1d6929e95937287fa37d129b756746"},
                              {16, "070a16b46b4d4144f79bdd9dd04a287c"},
                              {40, "dfa66747de9ae63030ca32611497c827"},
                              {64, "51f0bebf7e3b9d92fc49741779363cfe"}};
  withEach([&](auto, auto cmac, const char* name) {
    cmac.setKey(key);
    for (const Example& e : examples) {
      AesBlock mac;
      cmac.compute(message.data(), e.length, mac);
      EXPECT_EQ(mac, array<16>(e.mac)) << name << ", length " << e.length;
      EXPECT_TRUE(cmac.verify(message.data(), e.length, mac.data(), 16));
    }
  });
}

TEST(AesCmac, AcceptsOnlyTheExactTruncatedTag) {
  withEach([&](auto, auto cmac, const char* name) {
    cmac.setKey(array<16>("000102030405060708090a0b0c0d0e0f"));
    const std::vector<std::uint8_t> message = fromHex("0140c0112233445566778899");
    AesBlock mac;
    cmac.compute(message.data(), message.size(), mac);
    EXPECT_TRUE(cmac.verify(message.data(), message.size(), mac.data(), 4)) << name;
    for (std::size_t bit = 0; bit < 32; ++bit) {  // every bit of a 32-bit tag matters
      AesBlock tampered = mac;
      tampered[bit / 8] = static_cast<std::uint8_t>(tampered[bit / 8] ^ (1u << (bit % 8)));
      EXPECT_FALSE(cmac.verify(message.data(), message.size(), tampered.data(), 4)) << name << ", tag bit " << bit;
    }
    for (std::size_t bit = 0; bit < 8 * message.size(); ++bit) {  // and every bit of the message
      std::vector<std::uint8_t> tampered = message;
      tampered[bit / 8] = static_cast<std::uint8_t>(tampered[bit / 8] ^ (1u << (bit % 8)));
      EXPECT_FALSE(cmac.verify(tampered.data(), tampered.size(), mac.data(), 4)) << name << ", message bit " << bit;
    }
    EXPECT_FALSE(cmac.verify(message.data(), message.size(), mac.data(), 0)) << name;
    EXPECT_FALSE(cmac.verify(message.data(), message.size(), mac.data(), 17)) << name;
    auto other = cmac;
    other.setKey(array<16>("000102030405060708090a0b0c0d0e0e"));  // one key bit off
    EXPECT_FALSE(other.verify(message.data(), message.size(), mac.data(), 4)) << name;
  });
}

TEST(AesImplementations, AgreeOnEverySboxEntryAndOnRandomBlocksAndMacs) {
  for (int x = 0; x < 256; ++x) {
    const auto byte = static_cast<std::uint8_t>(x);
    ASSERT_EQ(aesSubByte(byte, AesImplementation::kBitPlanes), aesSubByte(byte, AesImplementation::kLookupTable)) << x;
  }
  std::mt19937 rng(4493);
  std::uniform_int_distribution<int> byte(0, 255), length(0, 80);
  for (int trial = 0; trial < 200; ++trial) {
    AesKey key;
    for (auto& b : key) b = static_cast<std::uint8_t>(byte(rng));
    std::vector<std::uint8_t> message(static_cast<std::size_t>(length(rng)));
    for (auto& b : message) b = static_cast<std::uint8_t>(byte(rng));
    CmacT<AesImplementation::kBitPlanes> planes, instructions;
    CmacT<AesImplementation::kLookupTable> table;
    useAesInstructions(false);
    planes.setKey(key);
    useAesInstructions(true);
    instructions.setKey(key);
    table.setKey(key);
    AesBlock a, b, c;
    planes.compute(message.data(), message.size(), a);
    table.compute(message.data(), message.size(), b);
    instructions.compute(message.data(), message.size(), c);
    ASSERT_EQ(a, b) << "trial " << trial << ", " << message.size() << " bytes";
    ASSERT_EQ(a, c) << "trial " << trial << ", " << message.size() << " bytes";
  }
}

}  // namespace
}  // namespace ilvs::crypto
