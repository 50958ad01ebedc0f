#include "ilvs/protocol/aes_cmac.hpp"

#if defined(__x86_64__)
#include <immintrin.h>
#endif

namespace ilvs::crypto {

namespace {

#if defined(__x86_64__)
bool g_instructions_allowed = true;

bool cpuHasAes() {
  static const bool has = __builtin_cpu_supports("aes") != 0;
  return has;
}

// AES-NI: the 11 round keys as the expanded key's bytes in FIPS 197 order.
__attribute__((target("aes,sse2"))) void instructionsEncrypt(const std::uint32_t* round_keys, const AesBlock& in,
                                                               AesBlock& out) {
  const auto key = [round_keys](int round) {
    return _mm_loadu_si128(reinterpret_cast<const __m128i*>(round_keys + 4 * round));
  };
  __m128i state = _mm_xor_si128(_mm_loadu_si128(reinterpret_cast<const __m128i*>(in.data())), key(0));
  for (int round = 1; round < 10; ++round) state = _mm_aesenc_si128(state, key(round));
  state = _mm_aesenclast_si128(state, key(10));
  _mm_storeu_si128(reinterpret_cast<__m128i*>(out.data()), state);
}
#endif

// ---- GF(2⁸) with the AES polynomial x⁸ + x⁴ + x³ + x + 1 (FIPS 197 §4) --------------------------

constexpr std::uint8_t xtime(std::uint8_t a) {  // a·x, branch-free
  return static_cast<std::uint8_t>((a << 1) ^ (0x1Bu & (0u - (a >> 7))));
}

constexpr std::uint8_t gfMultiply(std::uint8_t a, std::uint8_t b) {
  std::uint8_t product = 0;
  for (int i = 0; i < 8; ++i) {
    product = static_cast<std::uint8_t>(product ^ (a & (0u - ((b >> i) & 1u))));
    a = xtime(a);
  }
  return product;
}

// S(x) = A·x⁻¹ + 0x63 (FIPS 197 §5.1.1), x⁻¹ = x²⁵⁴ (0 ↦ 0), A the affine map below.
constexpr std::uint8_t affine(std::uint8_t b) {
  auto rotl = [](std::uint8_t v, int n) { return static_cast<std::uint8_t>((v << n) | (v >> (8 - n))); };
  return static_cast<std::uint8_t>(b ^ rotl(b, 1) ^ rotl(b, 2) ^ rotl(b, 3) ^ rotl(b, 4) ^ 0x63);
}

constexpr std::uint8_t subByteArithmetic(std::uint8_t x) {
  std::uint8_t inverse = 1, power = x;  // x²⁵⁴ by square and multiply (cheap enough for any constexpr budget)
  for (unsigned e = 254; e != 0; e >>= 1) {
    if (e & 1u) inverse = gfMultiply(inverse, power);
    power = gfMultiply(power, power);
  }
  return affine(inverse);
}

// The lookup table: column words of S-box × MixColumns, byte r of kColumnTable[x] the
// contribution of S(x) in row 0 to row r of its column, (2·S, S, S, 3·S); rows 1..3 take it
// rotated by 8, 16, 24 bits, and S(x) itself is byte 1. A target whose cached memory would show
// the index puts it elsewhere (ILVS_AES_TABLE_SECTION, e.g. a TCM section) or uses the bit planes.
constexpr std::array<std::uint32_t, 256> makeColumnTable() {
  std::array<std::uint32_t, 256> table{};
  for (int i = 0; i < 256; ++i) {
    const std::uint32_t s = subByteArithmetic(static_cast<std::uint8_t>(i));
    const std::uint32_t s2 = xtime(static_cast<std::uint8_t>(s));
    table[static_cast<std::size_t>(i)] = s2 | (s << 8) | (s << 16) | ((s2 ^ s) << 24);
  }
  return table;
}
#if defined(ILVS_AES_TABLE_SECTION)
__attribute__((section(ILVS_AES_TABLE_SECTION)))
#endif
constexpr std::array<std::uint32_t, 256> kColumnTable = makeColumnTable();
static_assert(((kColumnTable[0x00] >> 8) & 0xFF) == 0x63 && ((kColumnTable[0x53] >> 8) & 0xFF) == 0xED &&
                  ((kColumnTable[0xFF] >> 8) & 0xFF) == 0x16,
              "FIPS 197 Figure 7");

std::uint8_t tableSubByte(std::uint8_t x) { return static_cast<std::uint8_t>(kColumnTable[x] >> 8); }

constexpr std::uint8_t kRoundConstants[10] = {0x01, 0x02, 0x04, 0x08, 0x10, 0x20, 0x40, 0x80, 0x1B, 0x36};

// ---- Bit planes: word b holds bit b of state byte j at bit j (j = 4·column + row) --------------

using Planes = std::array<std::uint32_t, 8>;

Planes toPlanes(const std::uint8_t* bytes) {
  Planes p{};
  for (int j = 0; j < 16; ++j) {
    const std::uint32_t byte = bytes[j];
    for (int b = 0; b < 8; ++b) p[static_cast<std::size_t>(b)] |= ((byte >> b) & 1u) << j;
  }
  return p;
}

void fromPlanes(const Planes& p, std::uint8_t* bytes) {
  for (int j = 0; j < 16; ++j) {
    std::uint32_t byte = 0;
    for (int b = 0; b < 8; ++b) byte |= ((p[static_cast<std::size_t>(b)] >> j) & 1u) << b;
    bytes[j] = static_cast<std::uint8_t>(byte);
  }
}

// a·b in GF(2⁸), 16 bytes at once: the schoolbook product, then x^k = x^(k−8)·(x⁴ + x³ + x + 1)
// from the top down.
Planes planesMultiply(const Planes& a, const Planes& b) {
  std::uint32_t c[15] = {};
  for (int i = 0; i < 8; ++i)
    for (int j = 0; j < 8; ++j) c[i + j] ^= a[static_cast<std::size_t>(i)] & b[static_cast<std::size_t>(j)];
  for (int k = 14; k >= 8; --k) {
    c[k - 8] ^= c[k];
    c[k - 7] ^= c[k];
    c[k - 5] ^= c[k];
    c[k - 4] ^= c[k];
  }
  Planes out;
  for (int i = 0; i < 8; ++i) out[static_cast<std::size_t>(i)] = c[i];
  return out;
}

// a² in GF(2⁸) is linear in a's bits: a_i·x^(2i), x⁸ … x¹⁴ reduced (0x1B, 0x6C, 0xAB, 0x9A for
// x⁸, x¹⁰, x¹², x¹⁴).
Planes planesSquare(const Planes& a) {
  return {a[0] ^ a[4] ^ a[6], a[4] ^ a[6] ^ a[7], a[1] ^ a[5], a[4] ^ a[5] ^ a[6] ^ a[7],
          a[2] ^ a[4] ^ a[7], a[5] ^ a[6],        a[3] ^ a[5], a[6] ^ a[7]};
}

// SubBytes on all 16 bytes: x²⁵⁴ by the chain x³, x¹⁵, x⁶³, x¹²⁷, (x¹²⁷)², then the affine map.
Planes planesSubBytes(const Planes& x) {
  const Planes x3 = planesMultiply(planesSquare(x), x);
  const Planes x15 = planesMultiply(planesSquare(planesSquare(x3)), x3);
  const Planes x63 = planesMultiply(planesSquare(planesSquare(x15)), x3);
  const Planes x127 = planesMultiply(planesSquare(x63), x);
  const Planes v = planesSquare(x127);
  // s_i = v_i ⊕ v_(i+4) ⊕ v_(i+5) ⊕ v_(i+6) ⊕ v_(i+7) ⊕ c_i, c = 0x63 (bits 0, 1, 5, 6).
  constexpr std::uint32_t kOnes = 0xFFFFu;
  Planes s;
  for (int i = 0; i < 8; ++i) {
    auto at = [&](int k) { return v[static_cast<std::size_t>(k % 8)]; };
    s[static_cast<std::size_t>(i)] = at(i) ^ at(i + 4) ^ at(i + 5) ^ at(i + 6) ^ at(i + 7);
  }
  s[0] ^= kOnes, s[1] ^= kOnes, s[5] ^= kOnes, s[6] ^= kOnes;
  return s;
}

std::uint32_t rotateRight16(std::uint32_t v, int n) { return ((v >> n) | (v << (16 - n))) & 0xFFFFu; }

// Row r (bits r, 4 + r, 8 + r, 12 + r) moves r columns left: byte (r, c) ← (r, c + r).
void planesShiftRows(Planes& p) {
  for (std::uint32_t& w : p)
    w = (w & 0x1111u) | rotateRight16(w & 0x2222u, 4) | rotateRight16(w & 0x4444u, 8) | rotateRight16(w & 0x8888u, 12);
}

// Within each column, byte r ← byte r + n (mod 4).
std::uint32_t rotateRows1(std::uint32_t w) { return ((w >> 1) & 0x7777u) | ((w << 3) & 0x8888u); }
std::uint32_t rotateRows2(std::uint32_t w) { return ((w >> 2) & 0x3333u) | ((w << 2) & 0xCCCCu); }
std::uint32_t rotateRows3(std::uint32_t w) { return ((w >> 3) & 0x1111u) | ((w << 1) & 0xEEEEu); }

// b_r = 2·a_r ⊕ 3·a_(r+1) ⊕ a_(r+2) ⊕ a_(r+3) = x·(a_r ⊕ a_(r+1)) ⊕ a_(r+1) ⊕ a_(r+2) ⊕ a_(r+3)
// (FIPS 197 §5.1.3); x· on planes: the top plane folds into planes 0, 1, 3, 4 (0x1B).
void planesMixColumns(Planes& p) {
  Planes t, rest;
  for (std::size_t b = 0; b < 8; ++b) {
    const std::uint32_t r1 = rotateRows1(p[b]);
    t[b] = p[b] ^ r1;
    rest[b] = r1 ^ rotateRows2(p[b]) ^ rotateRows3(p[b]);
  }
  const Planes xt = {t[7], t[0] ^ t[7], t[1], t[2] ^ t[7], t[3] ^ t[7], t[4], t[5], t[6]};
  for (std::size_t b = 0; b < 8; ++b) p[b] = xt[b] ^ rest[b];
}

std::uint8_t planesSubByte(std::uint8_t x) {
  std::uint8_t block[16] = {x};
  fromPlanes(planesSubBytes(toPlanes(block)), block);
  return block[0];
}

// ---- Column words (the lookup table) --------------------------------------------------------------

constexpr std::uint32_t rotl(std::uint32_t v, int n) { return (v << n) | (v >> (32 - n)); }
constexpr std::uint32_t byteAt(std::uint32_t w, int r) { return (w >> (8 * r)) & 0xFFu; }

std::uint32_t loadColumn(const std::uint8_t* b) {
  return std::uint32_t{b[0]} | (std::uint32_t{b[1]} << 8) | (std::uint32_t{b[2]} << 16) | (std::uint32_t{b[3]} << 24);
}

// Word c holds column c, row r in byte r. A round: column c of the result takes row r from
// column c + r (ShiftRows), each through S and MixColumns at once (kColumnTable); the last round
// has no MixColumns (S alone).
void tableEncrypt(const std::uint32_t* round_keys, const AesBlock& in, AesBlock& out) {
  const std::uint32_t* t = kColumnTable.data();
  std::uint32_t w[4];
  for (int c = 0; c < 4; ++c) w[c] = loadColumn(&in[static_cast<std::size_t>(4 * c)]) ^ round_keys[c];
  for (int round = 1; round < 10; ++round) {
    const std::uint32_t* k = round_keys + 4 * round;
    std::uint32_t n[4];
    for (int c = 0; c < 4; ++c) {
      n[c] = t[byteAt(w[c], 0)] ^ rotl(t[byteAt(w[(c + 1) & 3], 1)], 8) ^ rotl(t[byteAt(w[(c + 2) & 3], 2)], 16) ^
             rotl(t[byteAt(w[(c + 3) & 3], 3)], 24) ^ k[c];
    }
    for (int c = 0; c < 4; ++c) w[c] = n[c];
  }
  const std::uint32_t* k = round_keys + 40;
  for (int c = 0; c < 4; ++c) {
    const std::uint32_t v = ((t[byteAt(w[c], 0)] >> 8) & 0xFFu) | (t[byteAt(w[(c + 1) & 3], 1)] & 0xFF00u) |
                            ((t[byteAt(w[(c + 2) & 3], 2)] << 8) & 0xFF0000u) |
                            ((t[byteAt(w[(c + 3) & 3], 3)] << 16) & 0xFF000000u);
    const std::uint32_t o = v ^ k[c];
    for (int r = 0; r < 4; ++r) out[static_cast<std::size_t>(4 * c + r)] = static_cast<std::uint8_t>(byteAt(o, r));
  }
}

void planesEncrypt(const std::uint32_t* round_planes, const AesBlock& in, AesBlock& out) {
  Planes p = toPlanes(in.data());
  for (std::size_t b = 0; b < 8; ++b) p[b] ^= round_planes[b];
  for (int round = 1; round <= 10; ++round) {
    p = planesSubBytes(p);
    planesShiftRows(p);
    if (round != 10) planesMixColumns(p);
    const std::uint32_t* k = round_planes + 8 * round;
    for (std::size_t b = 0; b < 8; ++b) p[b] ^= k[b];
  }
  fromPlanes(p, out.data());
}

// RFC 4493 §2.3: L·x in GF(2¹²⁸) (a left shift by one bit, R_128 = 0x87 folded in if the top bit was set).
AesBlock doubled(const AesBlock& l) {
  AesBlock out;
  const std::uint8_t carry = static_cast<std::uint8_t>(0x87u & (0u - (l[0] >> 7)));
  for (std::size_t i = 0; i < 15; ++i) out[i] = static_cast<std::uint8_t>((l[i] << 1) | (l[i + 1] >> 7));
  out[15] = static_cast<std::uint8_t>((l[15] << 1) ^ carry);
  return out;
}

// FIPS 197 §5.2: w[i] = w[i−4] ⊕ (i mod 4 = 0 ? SubWord(RotWord(w[i−1])) ⊕ Rcon : w[i−1]), as bytes.
template <typename SubByte>
std::array<std::uint8_t, 176> expandKey(const AesKey& key, SubByte sub) {
  std::array<std::uint8_t, 176> bytes{};
  for (std::size_t i = 0; i < 16; ++i) bytes[i] = key[i];
  for (std::size_t i = 4; i < 44; ++i) {
    std::uint8_t word[4];
    for (std::size_t j = 0; j < 4; ++j) word[j] = bytes[4 * (i - 1) + j];
    if (i % 4 == 0) {
      const std::uint8_t first = word[0];
      for (std::size_t j = 0; j < 3; ++j) word[j] = sub(word[j + 1]);
      word[3] = sub(first);
      word[0] = static_cast<std::uint8_t>(word[0] ^ kRoundConstants[i / 4 - 1]);
    }
    for (std::size_t j = 0; j < 4; ++j) bytes[4 * i + j] = static_cast<std::uint8_t>(bytes[4 * (i - 4) + j] ^ word[j]);
  }
  return bytes;
}

}  // namespace

void useAesInstructions(bool allowed) {
#if defined(__x86_64__)
  g_instructions_allowed = allowed;
#else
  (void)allowed;
#endif
}

bool aesInstructionsInUse() {
#if defined(__x86_64__)
  return g_instructions_allowed && cpuHasAes();
#else
  return false;
#endif
}

std::uint8_t aesSubByte(std::uint8_t x, AesImplementation implementation) {
  return implementation == AesImplementation::kLookupTable ? tableSubByte(x) : planesSubByte(x);
}

template <AesImplementation kImplementation>
void Aes128T<kImplementation>::setKey(const AesKey& key) {
  if constexpr (kImplementation == AesImplementation::kLookupTable) {
    const std::array<std::uint8_t, 176> bytes = expandKey(key, tableSubByte);
    for (std::size_t i = 0; i < 44; ++i) round_keys_[i] = loadColumn(&bytes[4 * i]);
  } else {
    std::array<std::uint8_t, 176> bytes = expandKey(key, planesSubByte);
    instructions_ = aesInstructionsInUse();
    for (std::size_t round = 0; instructions_ && round < 11; ++round) {
      for (std::size_t c = 0; c < 4; ++c) round_keys_[4 * round + c] = loadColumn(&bytes[16 * round + 4 * c]);
    }
    for (std::size_t round = 0; !instructions_ && round < 11; ++round) {
      const Planes p = toPlanes(&bytes[16 * round]);
      for (std::size_t b = 0; b < 8; ++b) round_keys_[8 * round + b] = p[b];
    }
    for (std::uint8_t& b : bytes) b = 0;  // no copy of the key schedule left on the stack
    volatile std::uint8_t sink = bytes[0];
    (void)sink;
  }
}

template <AesImplementation kImplementation>
void Aes128T<kImplementation>::encrypt(const AesBlock& in, AesBlock& out) const {
  if constexpr (kImplementation == AesImplementation::kLookupTable) {
    tableEncrypt(round_keys_.data(), in, out);
  } else {
#if defined(__x86_64__)
    if (instructions_) return instructionsEncrypt(round_keys_.data(), in, out);
#endif
    planesEncrypt(round_keys_.data(), in, out);
  }
}

template <AesImplementation kImplementation>
void CmacT<kImplementation>::setKey(const AesKey& key) {
  aes_.setKey(key);
  AesBlock l{};
  aes_.encrypt(l, l);  // L = E_K(0¹²⁸)
  k1_ = doubled(l);
  k2_ = doubled(k1_);
}

template <AesImplementation kImplementation>
void CmacT<kImplementation>::compute(const std::uint8_t* message, std::size_t length, AesBlock& mac) const {
  // RFC 4493 §2.4: every block but the last chained through E_K; the last one XORed with K1 when
  // it is complete, else padded with 10…0 and XORed with K2 (an empty message is one padded block).
  const std::size_t blocks = length == 0 ? 1 : (length + kAesBlockBytes - 1) / kAesBlockBytes;
  const bool last_complete = length != 0 && length % kAesBlockBytes == 0;
  AesBlock x{};
  for (std::size_t n = 0; n + 1 < blocks; ++n) {
    for (std::size_t i = 0; i < kAesBlockBytes; ++i) x[i] = static_cast<std::uint8_t>(x[i] ^ message[n * kAesBlockBytes + i]);
    aes_.encrypt(x, x);
  }
  const std::size_t start = (blocks - 1) * kAesBlockBytes;
  const std::size_t rest = length - start;
  const AesBlock& subkey = last_complete ? k1_ : k2_;
  for (std::size_t i = 0; i < kAesBlockBytes; ++i) {
    std::uint8_t m = 0;
    if (i < rest) {
      m = message[start + i];
    } else if (i == rest) {
      m = 0x80;
    }
    x[i] = static_cast<std::uint8_t>(x[i] ^ m ^ subkey[i]);
  }
  aes_.encrypt(x, mac);
}

template <AesImplementation kImplementation>
bool CmacT<kImplementation>::verify(const std::uint8_t* message, std::size_t length, const std::uint8_t* tag,
                                    std::size_t tag_bytes) const {
  if (tag_bytes == 0 || tag_bytes > kAesBlockBytes) return false;
  AesBlock mac;
  compute(message, length, mac);
  std::uint8_t difference = 0;
  for (std::size_t i = 0; i < tag_bytes; ++i) difference = static_cast<std::uint8_t>(difference | (mac[i] ^ tag[i]));
  return difference == 0;
}

template class Aes128T<AesImplementation::kBitPlanes>;
template class Aes128T<AesImplementation::kLookupTable>;
template class CmacT<AesImplementation::kBitPlanes>;
template class CmacT<AesImplementation::kLookupTable>;

}  // namespace ilvs::crypto
