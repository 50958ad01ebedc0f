#include "ilvs/model.hpp"

namespace ilvs {

const char* toString(ModelCheck check) {
  switch (check) {
    case ModelCheck::kOk: return "ok";
    case ModelCheck::kMissingGeometry: return "no geometry tables";
    case ModelCheck::kWrongFormat: return "table format version differs from the firmware's";
    case ModelCheck::kNonFinite: return "a table value is NaN or infinite";
    case ModelCheck::kBadGeometry: return "fx, fy, Z* or lambda is not positive";
    case ModelCheck::kBadComponentCount: return "too many GMR components";
    case ModelCheck::kBadCholesky: return "an inverse Cholesky factor is not lower triangular with a positive diagonal";
    case ModelCheck::kBadScaling: return "a GMR input scale is not positive";
    case ModelCheck::kBadIlvsPlus: return "ILVS+ filter noises are not positive, or its fade's densities are in the wrong order";
    case ModelCheck::kCrcMismatch: return "CRC-32 of the tables does not match the stored CRC";
  }
  return "unknown";
}

}  // namespace ilvs
