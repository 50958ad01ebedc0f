// Our AES-CMAC against OpenSSL's (an independent implementation) on random keys and messages of
// every length from 0 to 100 bytes, both of our implementations. Host only (libssl).
#include <gtest/gtest.h>
#include <openssl/core_names.h>
#include <openssl/evp.h>
#include <openssl/params.h>

#include <cstdint>
#include <random>
#include <vector>

#include "ilvs/protocol/aes_cmac.hpp"

namespace ilvs::crypto {
namespace {

AesBlock opensslCmac(const AesKey& key, const std::vector<std::uint8_t>& message) {
  EVP_MAC* mac = EVP_MAC_fetch(nullptr, "CMAC", nullptr);
  EXPECT_NE(mac, nullptr);
  EVP_MAC_CTX* ctx = EVP_MAC_CTX_new(mac);
  char cipher[] = "AES-128-CBC";
  const OSSL_PARAM params[] = {OSSL_PARAM_construct_utf8_string(OSSL_MAC_PARAM_CIPHER, cipher, 0), OSSL_PARAM_construct_end()};
  AesBlock out{};
  std::size_t written = 0;
  EXPECT_EQ(EVP_MAC_init(ctx, key.data(), key.size(), params), 1);
  EXPECT_EQ(EVP_MAC_update(ctx, message.data(), message.size()), 1);
  EXPECT_EQ(EVP_MAC_final(ctx, out.data(), &written, out.size()), 1);
  EXPECT_EQ(written, out.size());
  EVP_MAC_CTX_free(ctx);
  EVP_MAC_free(mac);
  return out;
}

TEST(AesCmacOpenssl, AgreesWithOpensslOnRandomKeysAndMessages) {
  std::mt19937_64 rng(800038);
  std::uniform_int_distribution<int> byte(0, 255);
  for (std::size_t length = 0; length <= 100; ++length) {
    for (int trial = 0; trial < 5; ++trial) {
      AesKey key;
      for (auto& b : key) b = static_cast<std::uint8_t>(byte(rng));
      std::vector<std::uint8_t> message(length);
      for (auto& b : message) b = static_cast<std::uint8_t>(byte(rng));
      const AesBlock expected = opensslCmac(key, message);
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
      ASSERT_EQ(a, expected) << "bit planes, " << length << " bytes, trial " << trial;
      ASSERT_EQ(b, expected) << "lookup table, " << length << " bytes, trial " << trial;
      ASSERT_EQ(c, expected) << "AES instructions, " << length << " bytes, trial " << trial;
    }
  }
}

}  // namespace
}  // namespace ilvs::crypto
