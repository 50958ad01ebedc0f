#include "model/default_model.hpp"

#include "model/default_model_tables.hpp"  // generated

namespace ilvs {

ModelView defaultModel() { return generated::default_model::view(); }

}  // namespace ilvs
