// The link key on Linux: read from a key file, never printed; the boot seed from the kernel's
// random number generator (getrandom), so that it never repeats under one key.
//
// Key file: the 16-byte AES-128 key as 32 hexadecimal digits, optionally followed by one newline;
// nothing else. Make one with
//   od -An -tx1 -N16 /dev/urandom | tr -d ' \n' > link.key && chmod 600 link.key
// and give the same file to both ends (ilvs-firmware --key, ilvs-sim --key).
#pragma once

#include <string>

#include "ilvs/can_node.hpp"

namespace ilvs::port {

// The key in `path` and a fresh boot seed. False with `error` saying what is wrong with the file
// (never what it holds).
bool readLinkKey(const std::string& path, LinkKey& out, std::string& error);

// A fresh random key and boot seed (an in-process link whose two ends share it, never written).
LinkKey randomLinkKey();

// 64 random bits from the kernel (getrandom).
std::uint64_t randomBootSeed();

}  // namespace ilvs::port
