#include "settings.hpp"

#include <cmath>
#include <functional>
#include <sstream>

#include "log.hpp"

namespace fgc {
namespace {

constexpr const char* kLog = "settings";

struct Step {
  std::string name;
  std::function<void(CameraDevice&, const CameraConfig&, AppliedSettings&, const std::string&)> run;
};

std::string num(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

void note_unsupported(AppliedSettings& out, const std::string& label, const std::string& what) {
  out.unsupported.push_back(what);
  log::warning(kLog, label + ": unsupported by the device, not applied: " + what);
}

void set_enum(CameraDevice& d, AppliedSettings& out, const std::string& label, const std::string& feature,
              const std::string& key, const std::string& value) {
  if (!d.has_feature(feature)) throw SettingError(feature + "=" + value + " rejected: the device has no " + feature);
  d.set_string(feature, value);
  const std::string back = d.get_string(feature);
  if (back != value) throw SettingError(feature + "=" + value + " rejected: read back " + back);
  out.values[key] = back;
  log::info(kLog, label + ": " + feature + " = " + back);
}

// Integers that define the geometry must be exact: a camera rounding them to its increment would
// silently change what consumers of the spool expect.
void set_exact_int(CameraDevice& d, AppliedSettings& out, const std::string& label, const std::string& feature,
                   const std::string& key, std::int64_t value, bool required) {
  if (!d.has_feature(feature)) {
    if (required) throw SettingError(feature + "=" + std::to_string(value) + " rejected: the device has no " + feature);
    if (value != 0)
      throw SettingError(feature + "=" + std::to_string(value) + " rejected: the device has no " + feature);
    note_unsupported(out, label, key + " (no " + feature + " feature)");
    return;
  }
  d.set_integer(feature, value);
  const std::int64_t back = d.get_integer(feature);
  if (back != value)
    throw SettingError(feature + "=" + std::to_string(value) + " rejected: read back " + std::to_string(back));
  out.values[key] = back;
  log::info(kLog, label + ": " + feature + " = " + std::to_string(back));
}

const std::vector<Step>& steps() {
  static const std::vector<Step> kSteps = {
      {"acquisition_stop",
       [](CameraDevice& d, const CameraConfig&, AppliedSettings&, const std::string& label) {
         // A previous controller may have left the camera streaming; most cameras lock the ROI then.
         if (d.has_feature("AcquisitionStop")) {
           try {
             d.execute("AcquisitionStop");
           } catch (const DeviceError& e) {
             log::debug(kLog, label + ": AcquisitionStop before configuring: " + e.what());
           }
         }
       }},
      {"trigger_mode_off",
       [](CameraDevice& d, const CameraConfig&, AppliedSettings& out, const std::string& label) {
         if (d.has_feature("TriggerSelector")) d.set_string("TriggerSelector", "FrameStart");
         set_enum(d, out, label, "TriggerMode", "trigger_mode", "Off");
       }},
      {"pixel_format",
       [](CameraDevice& d, const CameraConfig& c, AppliedSettings& out, const std::string& label) {
         set_enum(d, out, label, "PixelFormat", "pixel_format", c.pixel_format);
       }},
      {"offsets_reset",
       [](CameraDevice& d, const CameraConfig&, AppliedSettings&, const std::string&) {
         // So that a wider ROI fits whatever offsets the camera kept from its last user.
         if (d.has_feature("OffsetX")) d.set_integer("OffsetX", 0);
         if (d.has_feature("OffsetY")) d.set_integer("OffsetY", 0);
       }},
      {"width_height",
       [](CameraDevice& d, const CameraConfig& c, AppliedSettings& out, const std::string& label) {
         set_exact_int(d, out, label, "Width", "width", c.width, true);
         set_exact_int(d, out, label, "Height", "height", c.height, true);
       }},
      {"offsets",
       [](CameraDevice& d, const CameraConfig& c, AppliedSettings& out, const std::string& label) {
         set_exact_int(d, out, label, "OffsetX", "offset_x", c.offset_x, false);
         set_exact_int(d, out, label, "OffsetY", "offset_y", c.offset_y, false);
       }},
      {"exposure",
       [](CameraDevice& d, const CameraConfig& c, AppliedSettings& out, const std::string& label) {
         // SFNC name first, then the older GigE Vision name (the Aravis fake camera has only the latter).
         for (const char* f : {"ExposureTime", "ExposureTimeAbs"}) {
           if (!d.has_feature(f)) continue;
           d.set_float(f, c.exposure_us);
           const double back = d.get_float(f);
           if (std::fabs(back - c.exposure_us) > std::max(1.0, 0.01 * c.exposure_us))
             log::warning(kLog,
                          label + ": " + f + " = " + num(c.exposure_us) + " requested, device reads " + num(back));
           out.values["exposure_us"] = back;
           out.values["exposure_feature"] = f;
           out.exposure_us = back;
           log::info(kLog, label + ": " + f + " = " + num(back) + " us");
           return;
         }
         note_unsupported(out, label, "exposure_us (no ExposureTime/ExposureTimeAbs feature)");
       }},
      {"gain",
       [](CameraDevice& d, const CameraConfig& c, AppliedSettings& out, const std::string& label) {
         // Only `Gain` is in dB by the SFNC; GainRaw is in device units, so it is never written from a dB value.
         if (d.has_feature("Gain")) {
           d.set_float("Gain", c.gain_db);
           const double back = d.get_float("Gain");
           if (std::fabs(back - c.gain_db) > 0.1)
             log::warning(kLog, label + ": Gain = " + num(c.gain_db) + " dB requested, device reads " + num(back));
           out.values["gain_db"] = back;
           out.gain_db = back;
           log::info(kLog, label + ": Gain = " + num(back) + " dB");
           return;
         }
         std::string what = "gain_db (no Gain feature in dB";
         if (d.has_feature("GainRaw")) {
           what += "; GainRaw left at " + std::to_string(d.get_integer("GainRaw")) + " device units";
           out.values["gain_raw"] = d.get_integer("GainRaw");
         }
         note_unsupported(out, label, what + ")");
       }},
      {"packet_size",
       [](CameraDevice& d, const CameraConfig& c, AppliedSettings& out, const std::string& label) {
         d.disable_packet_size_negotiation();
         if (!d.has_feature("GevSCPSPacketSize")) {
           note_unsupported(out, label, "packet_size (no GevSCPSPacketSize feature)");
           return;
         }
         d.set_integer("GevSCPSPacketSize", c.packet_size);
         const std::int64_t back = d.get_integer("GevSCPSPacketSize");
         if (back > c.packet_size)
           throw SettingError("GevSCPSPacketSize=" + std::to_string(c.packet_size) + " rejected: read back " +
                              std::to_string(back) + ", above the configured size");
         out.values["packet_size"] = back;
         log::info(kLog, label + ": GevSCPSPacketSize = " + std::to_string(back));
       }},
      {"inter_packet_delay",
       [](CameraDevice& d, const CameraConfig& c, AppliedSettings& out, const std::string& label) {
         if (!d.has_feature("GevSCPD")) {
           note_unsupported(out, label, "inter_packet_delay (no GevSCPD feature)");
           return;
         }
         d.set_integer("GevSCPD", c.inter_packet_delay);
         const std::int64_t back = d.get_integer("GevSCPD");
         if (back != c.inter_packet_delay)
           log::warning(kLog, label + ": GevSCPD = " + std::to_string(c.inter_packet_delay) +
                                  " requested, device reads " + std::to_string(back));
         out.values["inter_packet_delay"] = back;
         log::info(kLog, label + ": GevSCPD = " + std::to_string(back));
       }},
      {"trigger_software",
       [](CameraDevice& d, const CameraConfig&, AppliedSettings& out, const std::string& label) {
         set_enum(d, out, label, "TriggerSelector", "trigger_selector", "FrameStart");
         set_enum(d, out, label, "TriggerMode", "trigger_mode", "On");
         set_enum(d, out, label, "TriggerSource", "trigger_source", "Software");
       }},
      {"acquisition_mode",
       [](CameraDevice& d, const CameraConfig&, AppliedSettings& out, const std::string& label) {
         set_enum(d, out, label, "AcquisitionMode", "acquisition_mode", "Continuous");
       }},
  };
  return kSteps;
}

}  // namespace

const std::vector<std::string>& settings_order() {
  static const std::vector<std::string> kOrder = [] {
    std::vector<std::string> v;
    for (const auto& s : steps()) v.push_back(s.name);
    return v;
  }();
  return kOrder;
}

nlohmann::ordered_json AppliedSettings::to_json() const {
  nlohmann::ordered_json j = values;
  j["unsupported"] = unsupported;
  return j;
}

AppliedSettings apply_settings(CameraDevice& dev, const CameraConfig& cfg, const std::string& label) {
  AppliedSettings out;
  for (const auto& step : steps()) {
    log::debug(kLog, label + ": step " + step.name);
    step.run(dev, cfg, out, label);
  }
  return out;
}

}  // namespace fgc
