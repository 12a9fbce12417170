// Purpose: applies a camera's configured settings in one fixed, documented order, checking each step,
// reading every applied value back, and reporting features the device does not implement.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "config.hpp"
#include "device.hpp"

namespace fgc {

// A setting the device refused (or read back differently where the value must be exact).
class SettingError : public DeviceError {
 public:
  using DeviceError::DeviceError;
};

struct AppliedSettings {
  nlohmann::ordered_json values = nlohmann::ordered_json::object();  // read back from the device
  std::vector<std::string> unsupported;                              // "gain_db (no Gain feature)"...
  std::optional<double> exposure_us;                                 // absent when unsupported
  std::optional<double> gain_db;
  nlohmann::ordered_json to_json() const;  // the camera status `settings`
};

// The order, as data (also what docs/camera-service.md lists and the unit test checks).
const std::vector<std::string>& settings_order();

// Runs every step of settings_order() on the device. Throws SettingError naming feature and value, or
// DeviceError when the device stops answering. Does not start acquisition.
AppliedSettings apply_settings(CameraDevice& dev, const CameraConfig& cfg, const std::string& label);

}  // namespace fgc
