// The model compiled into the firmware by default.
//
// default_model.cpp is generated (see docs/firmware.md): do not edit it by hand; its CRC-32
// would no longer match and the controller would refuse to servo (kModelIntegrity).
#pragma once

#include "ilvs/model.hpp"

namespace ilvs {

// View on the compiled-in tables (they live in read-only memory).
ModelView defaultModel();

}  // namespace ilvs
