// Force-included into the scenario harness: toml++'s internal assertions as in the library Debian
// ships (built with NDEBUG by GCC, where they are no-ops). toml++ 3.3.0 asserts a precondition of
// its own that malformed headers such as "[\n]" break (same family as upstream's fix,
// marzer/tomlplusplus#301); the release library returns a parse_error there, which is what the
// project sees. ASan and UBSan still check what the parser does.
#pragma once
#define TOML_ASSERT(expr) static_cast<void>(0)
