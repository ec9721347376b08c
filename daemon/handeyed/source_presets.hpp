#pragma once
// The source tree's register-map presets (config/presets), where handeyed looks last: run from the
// build tree, before installation. Defined in source_presets.cpp, the one file of handeyed compiled
// with that absolute path (daemon/CMakeLists.txt), so the rest stays cacheable across clones.
namespace handeyed {
const char* source_presets_dir();
}  // namespace handeyed
