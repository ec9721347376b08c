#include "source_presets.hpp"

namespace handeyed {
const char* source_presets_dir() { return HANDEYE_SOURCE_PRESETS_DIR; }
}  // namespace handeyed
