// Purpose: the narrow interface through which camera logic announces frames, errors and status,
// so workers never touch the bus (and tests can record what would be published).
#pragma once

#include <string>

#include <nlohmann/json.hpp>

namespace fgc {

class EventSink {
 public:
  virtual ~EventSink() = default;
  virtual void frame(const std::string& label, const nlohmann::ordered_json& data) = 0;
  virtual void error(const nlohmann::ordered_json& data) = 0;  // fgc.error.v1 data
  virtual void camera_status(const std::string& label, const nlohmann::ordered_json& data) = 0;
};

}  // namespace fgc
