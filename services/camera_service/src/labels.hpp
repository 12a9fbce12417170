// Purpose: the naming rule for capture ids (they become file names; camera labels are checked by the config
// schema).
#pragma once

#include <string>

namespace fgc {

// The registry's capture-id rule ([A-Za-z0-9_-]{1,64}): safe as a file-name component (no dot, no slash).
bool is_valid_capture_id(const std::string& id);

}  // namespace fgc
