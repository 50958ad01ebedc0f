#include "ilvs/protocol/aes_cmac.hpp"

#include <cstring>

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

// Column c of a block as a little-endian word (bytes 4c..4c+3, row r in byte r), whatever the host's
// byte order; one word access where the target has that order (memcpy: no aliasing question, and
// the Cortex-M7 and x86-64 read unaligned words).
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
inline std::uint32_t loadColumn(const std::uint8_t* b) {
  std::uint32_t v;
  std::memcpy(&v, b, sizeof v);
  return v;
}
inline void storeColumn(std::uint8_t* b, std::uint32_t v) { std::memcpy(b, &v, sizeof v); }
constexpr std::size_t kSboxByteOffset = 1;  // S(x) is bits 8–15 of kColumnTable[x]: byte 1 in memory
#else
inline std::uint32_t loadColumn(const std::uint8_t* b) {
  return std::uint32_t{b[0]} | (std::uint32_t{b[1]} << 8) | (std::uint32_t{b[2]} << 16) | (std::uint32_t{b[3]} << 24);
}
inline void storeColumn(std::uint8_t* b, std::uint32_t v) {
  for (int r = 0; r < 4; ++r) b[r] = static_cast<std::uint8_t>(v >> (8 * r));
}
constexpr std::size_t kSboxByteOffset = 2;  // big endian: bits 8–15 are byte 2 in memory
#endif

void loadBlock(const std::uint8_t* bytes, std::uint32_t (&w)[4]) {
  for (int c = 0; c < 4; ++c) w[c] = loadColumn(bytes + 4 * c);
}
void storeBlock(const std::uint32_t (&w)[4], std::uint8_t* bytes) {
  for (int c = 0; c < 4; ++c) storeColumn(bytes + 4 * c, w[c]);
}

// One column of a middle round: row r from column c + r (ShiftRows), through S and MixColumns at
// once (kColumnTable, rotated into row r), and the round key.
inline __attribute__((always_inline)) std::uint32_t tableColumn(const std::uint32_t* t, std::uint32_t a,
                                                                std::uint32_t b, std::uint32_t c, std::uint32_t d,
                                                                std::uint32_t key) {
  return t[a & 0xFFu] ^ rotl(t[(b >> 8) & 0xFFu], 8) ^ rotl(t[(c >> 16) & 0xFFu], 16) ^ rotl(t[d >> 24], 24) ^ key;
}

// One column of the last round (no MixColumns): the S-box bytes of the same table, read as bytes.
inline __attribute__((always_inline)) std::uint32_t tableLastColumn(const std::uint8_t* sbox, std::uint32_t a,
                                                                    std::uint32_t b, std::uint32_t c, std::uint32_t d,
                                                                    std::uint32_t key) {
  return (std::uint32_t{sbox[4 * (a & 0xFFu)]} | (std::uint32_t{sbox[4 * ((b >> 8) & 0xFFu)]} << 8) |
          (std::uint32_t{sbox[4 * ((c >> 16) & 0xFFu)]} << 16) | (std::uint32_t{sbox[4 * (d >> 24)]} << 24)) ^
         key;
}

// GCC: without the scheduling before register allocation, which hoists the next round's index
// extractions and spills on a core with 13 registers (measured on the Cortex-M7: 576 instructions
// a block with it, of which 34 spills, 543 without).
#if defined(__GNUC__) && !defined(__clang__)
#define ILVS_AES_NO_PRE_RA_SCHEDULING __attribute__((optimize("no-schedule-insns")))
#else
#define ILVS_AES_NO_PRE_RA_SCHEDULING
#endif

// Word c holds column c, row r in byte r; the state stays in four registers through all ten
// rounds (unrolled: no loop, no moves between the rounds' registers). Every table index is a state
// byte: constant time only where the table is read without a data cache (see aes_cmac.hpp).
__attribute__((noinline)) ILVS_AES_NO_PRE_RA_SCHEDULING void tableEncrypt(const std::uint32_t* round_keys,
                                                                          std::uint32_t (&state)[4]) {
  const std::uint32_t* t = kColumnTable.data();
  std::uint32_t w0 = state[0] ^ round_keys[0], w1 = state[1] ^ round_keys[1];
  std::uint32_t w2 = state[2] ^ round_keys[2], w3 = state[3] ^ round_keys[3];
#pragma GCC unroll 9
  for (int round = 1; round < 10; ++round) {
    const std::uint32_t* k = round_keys + 4 * round;
    const std::uint32_t n0 = tableColumn(t, w0, w1, w2, w3, k[0]);
    const std::uint32_t n1 = tableColumn(t, w1, w2, w3, w0, k[1]);
    const std::uint32_t n2 = tableColumn(t, w2, w3, w0, w1, k[2]);
    const std::uint32_t n3 = tableColumn(t, w3, w0, w1, w2, k[3]);
    w0 = n0, w1 = n1, w2 = n2, w3 = n3;
  }
  const std::uint8_t* sbox = reinterpret_cast<const std::uint8_t*>(t) + kSboxByteOffset;
  const std::uint32_t* k = round_keys + 40;
  state[0] = tableLastColumn(sbox, w0, w1, w2, w3, k[0]);
  state[1] = tableLastColumn(sbox, w1, w2, w3, w0, k[1]);
  state[2] = tableLastColumn(sbox, w2, w3, w0, w1, k[2]);
  state[3] = tableLastColumn(sbox, w3, w0, w1, w2, k[3]);
}

// FIPS 197 §5.2 in column words: w[i] = w[i−4] ⊕ (i mod 4 = 0 ? SubWord(RotWord(w[i−1])) ⊕ Rcon
// : w[i−1]); RotWord of a little-endian word is a rotation right by 8 bits.
void tableExpandKey(const AesKey& key, std::uint32_t* round_keys) {
  for (int i = 0; i < 4; ++i) round_keys[i] = loadColumn(&key[static_cast<std::size_t>(4 * i)]);
  for (int i = 4; i < 44; i += 4) {
    const std::uint32_t last = round_keys[i - 1];
    const std::uint32_t sub = std::uint32_t{tableSubByte(static_cast<std::uint8_t>(last >> 8))} |
                              (std::uint32_t{tableSubByte(static_cast<std::uint8_t>(last >> 16))} << 8) |
                              (std::uint32_t{tableSubByte(static_cast<std::uint8_t>(last >> 24))} << 16) |
                              (std::uint32_t{tableSubByte(static_cast<std::uint8_t>(last))} << 24);
    round_keys[i] = round_keys[i - 4] ^ sub ^ kRoundConstants[i / 4 - 1];
    round_keys[i + 1] = round_keys[i - 3] ^ round_keys[i];
    round_keys[i + 2] = round_keys[i - 2] ^ round_keys[i + 1];
    round_keys[i + 3] = round_keys[i - 1] ^ round_keys[i + 2];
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
    tableExpandKey(key, round_keys_.data());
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
void Aes128T<kImplementation>::encryptWords(std::uint32_t (&state)[4]) const {
  if constexpr (kImplementation == AesImplementation::kLookupTable) {
    tableEncrypt(round_keys_.data(), state);
  } else {
    AesBlock block;
    storeBlock(state, block.data());
#if defined(__x86_64__)
    if (instructions_) {
      instructionsEncrypt(round_keys_.data(), block, block);
    } else {
      planesEncrypt(round_keys_.data(), block, block);
    }
#else
    planesEncrypt(round_keys_.data(), block, block);
#endif
    loadBlock(block.data(), state);
  }
}

template <AesImplementation kImplementation>
void Aes128T<kImplementation>::encrypt(const AesBlock& in, AesBlock& out) const {
  if constexpr (kImplementation == AesImplementation::kLookupTable) {
    std::uint32_t state[4];
    loadBlock(in.data(), state);
    tableEncrypt(round_keys_.data(), state);
    storeBlock(state, out.data());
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
  const AesBlock k1 = doubled(l);
  const AesBlock k2 = doubled(k1);
  loadBlock(k1.data(), k1_);
  loadBlock(k2.data(), k2_);
}

namespace {

// Word j (bytes 4j..4j+3, little-endian) of CMAC's padded last block (RFC 4493 §2.4: the `rest`
// bytes left of the message, 0 ≤ rest < 16, then 0x80, then zeros), reading no byte past the
// message. The branches depend on the length alone, never on the bytes.
inline std::uint32_t paddedWord(const std::uint8_t* last, std::size_t rest, std::size_t j) {
  const std::size_t at = 4 * j;
  if (at + 4 <= rest) return loadColumn(last + at);
  if (at > rest) return 0;
  std::uint32_t w = 0;
  const std::size_t n = rest - at;  // 0..3 message bytes in this word, then the 0x80
  for (std::size_t k = 0; k < n; ++k) w |= std::uint32_t{last[at + k]} << (8 * k);
  return w | (0x80u << (8 * n));
}

}  // namespace

template <AesImplementation kImplementation>
void CmacT<kImplementation>::chain(const std::uint8_t* message, std::size_t length, bool padded,
                                   std::uint32_t (&x)[4]) const {
  // RFC 4493 §2.4: every block but the last chained through E_K; the last one XORed with K1 when
  // it is complete, else padded with 10…0 and XORed with K2 (an empty message is one padded block).
  // The chaining value stays in column words from the first block to the MAC. Every branch here
  // depends on the length alone.
  const std::size_t full = length == 0 ? 0 : (length - 1) / kAesBlockBytes;  // the blocks before the last
  const std::uint8_t* block = message + full * kAesBlockBytes;
  const std::size_t rest = length - full * kAesBlockBytes;  // 1..16, 0 for the empty message
  std::uint32_t last[4];
  if (rest == kAesBlockBytes) {
    for (int c = 0; c < 4; ++c) last[c] = loadColumn(block + 4 * c) ^ k1_[c];
  } else if (padded) {  // zeros after the message: the 0x80 written in place, the block read as words
    const_cast<std::uint8_t*>(block)[rest] = 0x80;
    for (int c = 0; c < 4; ++c) last[c] = loadColumn(block + 4 * c) ^ k2_[c];
  } else {
    for (int c = 0; c < 4; ++c) last[c] = paddedWord(block, rest, static_cast<std::size_t>(c)) ^ k2_[c];
  }
  // x = 0 ⊕ the first block, then E_K and the next block for each further one.
  if (full == 0) {
    for (int c = 0; c < 4; ++c) x[c] = last[c];
  } else {
    for (int c = 0; c < 4; ++c) x[c] = loadColumn(message + 4 * c);
    for (std::size_t n = 1; n < full; ++n) {
      aes_.encryptWords(x);
      for (int c = 0; c < 4; ++c) x[c] ^= loadColumn(message + n * kAesBlockBytes + 4 * c);
    }
    aes_.encryptWords(x);
    for (int c = 0; c < 4; ++c) x[c] ^= last[c];
  }
  aes_.encryptWords(x);
}

// The first `tag_bytes` of the MAC against `tag`: every byte read whatever differs (no early exit).
template <AesImplementation kImplementation>
bool CmacT<kImplementation>::tagMatches(const std::uint32_t (&x)[4], const std::uint8_t* tag,
                                        std::size_t tag_bytes) const {
  std::uint32_t difference = 0;
  for (std::size_t i = 0; i < tag_bytes; ++i) difference |= ((x[i / 4] >> (8 * (i % 4))) & 0xFFu) ^ tag[i];
  return difference == 0;
}

template <AesImplementation kImplementation>
void CmacT<kImplementation>::compute(const std::uint8_t* message, std::size_t length, AesBlock& mac) const {
  std::uint32_t x[4];
  chain(message, length, false, x);
  storeBlock(x, mac.data());
}

template <AesImplementation kImplementation>
void CmacT<kImplementation>::computeZeroPadded(std::uint8_t* buffer, std::size_t length, AesBlock& mac) const {
  std::uint32_t x[4];
  chain(buffer, length, true, x);
  storeBlock(x, mac.data());
}

template <AesImplementation kImplementation>
bool CmacT<kImplementation>::verify(const std::uint8_t* message, std::size_t length, const std::uint8_t* tag,
                                    std::size_t tag_bytes) const {
  if (tag_bytes == 0 || tag_bytes > kAesBlockBytes) return false;
  std::uint32_t x[4];
  chain(message, length, false, x);
  return tagMatches(x, tag, tag_bytes);
}

template <AesImplementation kImplementation>
bool CmacT<kImplementation>::verifyZeroPadded(std::uint8_t* buffer, std::size_t length, const std::uint8_t* tag,
                                              std::size_t tag_bytes) const {
  if (tag_bytes == 0 || tag_bytes > kAesBlockBytes) return false;
  std::uint32_t x[4];
  chain(buffer, length, true, x);
  return tagMatches(x, tag, tag_bytes);
}

template class Aes128T<AesImplementation::kBitPlanes>;
template class Aes128T<AesImplementation::kLookupTable>;
template class CmacT<AesImplementation::kBitPlanes>;
template class CmacT<AesImplementation::kLookupTable>;

}  // namespace ilvs::crypto
