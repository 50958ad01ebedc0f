#include "port/linux/link_key.hpp"

#include <sys/random.h>
#include <sys/stat.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <iterator>
#include <stdexcept>

namespace ilvs::port {
namespace {

void randomBytes(void* out, std::size_t length) {
  auto* bytes = static_cast<std::uint8_t*>(out);
  while (length > 0) {
    const ssize_t got = getrandom(bytes, length, 0);
    if (got < 0) {
      if (errno == EINTR) continue;
      throw std::runtime_error(std::string("getrandom: ") + std::strerror(errno));
    }
    bytes += got;
    length -= static_cast<std::size_t>(got);
  }
}

int hexDigit(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

}  // namespace

std::uint64_t randomBootSeed() {
  std::uint64_t seed = 0;
  randomBytes(&seed, sizeof seed);
  return seed;
}

LinkKey randomLinkKey() {
  LinkKey key;
  randomBytes(key.key.data(), key.key.size());
  key.boot_seed = randomBootSeed();
  return key;
}

bool readLinkKey(const std::string& path, LinkKey& out, std::string& error) {
  std::ifstream file(path, std::ios::binary);
  if (!file) {
    error = "key file " + path + ": cannot open (" + std::strerror(errno) + ")";
    return false;
  }
  std::string text((std::istreambuf_iterator<char>(file)), std::istreambuf_iterator<char>());
  if (!text.empty() && text.back() == '\n') text.pop_back();
  bool digits = text.size() == 2 * out.key.size();
  for (std::size_t i = 0; digits && i < text.size(); ++i) digits = hexDigit(text[i]) >= 0;
  if (!digits) {
    error = "key file " + path + ": expected 32 hexadecimal digits (a 16-byte AES-128 key) and at most a newline, found " +
            std::to_string(text.size()) + " characters" + (text.size() == 32 ? " that are not all hexadecimal" : "");
    return false;
  }
  for (std::size_t i = 0; i < out.key.size(); ++i) {
    out.key[i] = static_cast<std::uint8_t>(hexDigit(text[2 * i]) * 16 + hexDigit(text[2 * i + 1]));
  }
  std::fill(text.begin(), text.end(), '\0');
  out.boot_seed = randomBootSeed();
  return true;
}

}  // namespace ilvs::port
