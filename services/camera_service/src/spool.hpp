// Purpose: the spool file format (docs/spool-format.md): magic, header length, JSON header, raw pixels;
// written to a hidden temporary name, fsync'd, then renamed into place. Version 2 (FGCSPL02) says in its
// header how the pixels are oriented; the camera-service writes them rotated 90 deg CCW.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <mutex>
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

#include "generated/registry.hpp"

namespace fgc {

// header "orientation" of a version-2 file (registry::kSpoolMagic; kSpoolMagicV1 files are read as
// delivered): the pixels as the camera delivered them, or rotated 90 deg CCW (then `width` rows of
// `height` pixels; width, height and pixel_format stay the camera's)
inline constexpr const char* kOrientationAsDelivered = "as_delivered";
inline constexpr const char* kOrientationRot90Ccw = "rot90ccw";

class SpoolError : public std::runtime_error {
 public:
  SpoolError(const char* code, const std::string& what) : std::runtime_error(what), code_(code) {}
  const char* code() const { return code_; }  // one of registry::error_code, e.g. spool.exists

 private:
  const char* code_;
};

// <dir>/<capture_id>.<label>.frame and its temporary sibling <dir>/.<capture_id>.<label>.frame.tmp
std::string spool_final_path(const std::string& dir, const std::string& capture_id, const std::string& label);
std::string spool_temp_path(const std::string& dir, const std::string& capture_id, const std::string& label);

// Creates dir (and parents) when missing. Throws SpoolError.
void ensure_spool_dir(const std::string& dir);

// At start: ensure_spool_dir, then refuse a directory that is not owned by this process's user, is
// world-writable, or group-writable without the setgid bit of a spool group (another user could plant
// or swap frames the encoder trusts; the group is the encoder-workers', who delete), and remove the
// hidden temporary files a crash left behind. Returns how many were removed. Throws SpoolError.
int prepare_spool_dir(const std::string& dir);

// The spool's byte quota ([camera_service] spool_max_bytes), shared by every camera: a frame is written
// only when the files already there, plus frames being written, plus it stay within the quota.
class SpoolQuota {
 public:
  SpoolQuota(std::string dir, std::uint64_t max_bytes) : dir_(std::move(dir)), max_bytes_(max_bytes) {}
  // Reserves room for a file of `bytes` about to be written; false (and full) when it does not fit.
  bool reserve(std::uint64_t bytes);
  void release(std::uint64_t bytes);  // once the file is written (it counts itself now) or given up
  // Measures again; full clears when the last refused frame would fit now. True when full() changed.
  bool recheck();
  bool full() const;
  std::uint64_t max_bytes() const { return max_bytes_; }

 private:
  std::uint64_t measure() const;  // bytes of the regular files in dir
  std::string dir_;
  std::uint64_t max_bytes_;
  mutable std::mutex mutex_;
  std::uint64_t reserved_ = 0;
  std::uint64_t refused_bytes_ = 0;
  bool full_ = false;
};

// Writes header + pixels (exactly header["payload_bytes"] == size) and renames into place without
// replacing an existing file (a capture id taken before a restart must not overwrite an unencoded
// frame). The header must name its "orientation" (kOrientation*). Returns the final path. Throws
// SpoolError; never leaves a final file that is not whole.
std::string write_spool_file(const std::string& dir, const std::string& capture_id, const std::string& label,
                             const nlohmann::ordered_json& header, const void* pixels, std::size_t size);

// The same, the pixels produced by fill(dst) straight into the file's `size` bytes (a mapping of the
// temporary file, or a buffer written to it where the filesystem cannot map it): the rotation is then
// the one copy of the pixels, not a second one.
using PixelFill = std::function<void(unsigned char* dst)>;
std::string write_spool_file(const std::string& dir, const std::string& capture_id, const std::string& label,
                             const nlohmann::ordered_json& header, std::size_t size, const PixelFill& fill);

// NOLINTNEXTLINE(bugprone-exception-escape): the implicit members of nlohmann::json and std::string
struct SpoolFile {
  nlohmann::json header;
  std::string pixels;
};

// Reads and checks a spool file of either version (magic, header length, payload size). Throws SpoolError.
SpoolFile read_spool_file(const std::string& path);

}  // namespace fgc
