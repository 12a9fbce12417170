// Purpose: the naming rules for camera labels and capture ids (they become topic segments and file names).
#pragma once

#include <string>

namespace fgc {

// The registry's label rule ([A-Za-z0-9_-]{1,32}) and not its reserved word "cmd" (fgc/<rig>/camera/cmd/trigger).
bool is_valid_label(const std::string& label, std::string* why = nullptr);

// The registry's capture-id rule ([A-Za-z0-9_-]{1,64}): safe as a file-name component (no dot, no slash).
bool is_valid_capture_id(const std::string& id);

}  // namespace fgc
