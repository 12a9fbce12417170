#include "spool.hpp"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <system_error>
#include <vector>

#include "events.hpp"

namespace fgc {
namespace {

// std::strerror is not thread safe (one worker thread a camera writes here); the error category is.
std::string errno_text() { return std::generic_category().message(errno); }

// RAII file descriptor.
class Fd {
 public:
  explicit Fd(int fd) : fd_(fd) {}
  Fd(const Fd&) = delete;
  Fd& operator=(const Fd&) = delete;
  ~Fd() { close(); }
  int get() const { return fd_; }
  int close() {
    int rc = 0;
    if (fd_ >= 0) rc = ::close(fd_);
    fd_ = -1;
    return rc;
  }

 private:
  int fd_;
};

void write_all(int fd, const void* data, std::size_t size, const std::string& path) {
  const auto* p = static_cast<const unsigned char*>(data);
  while (size > 0) {
    const ssize_t n = ::write(fd, p, size);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw SpoolError(error_code::kSpoolWriteFailed, "write " + path + ": " + errno_text());
    }
    p += n;
    size -= static_cast<std::size_t>(n);
  }
}

void fsync_dir(const std::string& dir) {
  Fd fd(::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC));
  if (fd.get() >= 0) ::fsync(fd.get());  // best effort: tmpfs and some filesystems refuse directory fsync
}

// rename without replacing an existing target; falls back to link+unlink where renameat2 is refused.
void rename_noreplace(const std::string& from, const std::string& to) {
#ifdef RENAME_NOREPLACE
  if (::renameat2(AT_FDCWD, from.c_str(), AT_FDCWD, to.c_str(), RENAME_NOREPLACE) == 0) return;
  if (errno == EEXIST) throw SpoolError(error_code::kSpoolExists, "spool file already exists: " + to);
  if (errno != EINVAL && errno != ENOSYS)
    throw SpoolError(error_code::kSpoolWriteFailed, "rename " + from + " -> " + to + ": " + errno_text());
#endif
  if (::link(from.c_str(), to.c_str()) != 0) {
    if (errno == EEXIST) throw SpoolError(error_code::kSpoolExists, "spool file already exists: " + to);
    throw SpoolError(error_code::kSpoolWriteFailed, "link " + from + " -> " + to + ": " + errno_text());
  }
  ::unlink(from.c_str());
}

}  // namespace

std::string spool_final_path(const std::string& dir, const std::string& capture_id, const std::string& label) {
  return (std::filesystem::path(dir) / (capture_id + "." + label + ".frame")).string();
}

std::string spool_temp_path(const std::string& dir, const std::string& capture_id, const std::string& label) {
  return (std::filesystem::path(dir) / ("." + capture_id + "." + label + ".frame.tmp")).string();
}

void ensure_spool_dir(const std::string& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw SpoolError(error_code::kSpoolDirFailed, "cannot create spool dir " + dir + ": " + ec.message());
  if (!std::filesystem::is_directory(dir, ec))
    throw SpoolError(error_code::kSpoolDirFailed, "spool dir is not a directory: " + dir);
}

int prepare_spool_dir(const std::string& dir) {
  ensure_spool_dir(dir);
  struct stat st {};
  if (::stat(dir.c_str(), &st) != 0)
    throw SpoolError(error_code::kSpoolDirFailed, "cannot stat spool dir " + dir + ": " + errno_text());
  if (st.st_uid != ::geteuid())
    throw SpoolError(error_code::kSpoolDirFailed, "spool dir " + dir + " is owned by uid " + std::to_string(st.st_uid) +
                                                      ", not by this service's user (uid " +
                                                      std::to_string(::geteuid()) + ")");
  // group-writable only as a setgid directory of a group shared with the encoder-workers (they delete
  // the frames they encoded; the systemd units run each as its own user, docs/security.md)
  const bool shared_group = (st.st_mode & S_ISGID) != 0;
  if ((st.st_mode & S_IWOTH) != 0 || ((st.st_mode & S_IWGRP) != 0 && !shared_group)) {
    char mode[8];
    std::snprintf(mode, sizeof mode, "%04o", static_cast<unsigned>(st.st_mode & 07777));
    throw SpoolError(error_code::kSpoolDirFailed,
                     "spool dir " + dir + " has mode " + mode +
                         ": it must not be group- or world-writable (chmod go-w), but for a setgid group "
                         "of the encoder-workers (chmod 2770)");
  }
  int removed = 0;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    const bool temp = name.size() > 11 && name[0] == '.' && name.compare(name.size() - 10, 10, ".frame.tmp") == 0;
    if (temp && e.is_regular_file(ec) && std::filesystem::remove(e.path(), ec)) ++removed;
  }
  return removed;
}

std::uint64_t SpoolQuota::measure() const {
  std::uint64_t total = 0;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(dir_, ec)) {
    std::error_code fe;
    if (!e.is_regular_file(fe)) continue;
    const auto n = e.file_size(fe);
    if (!fe) total += n;  // a file the encoder deleted meanwhile counts nothing
  }
  return total;
}

bool SpoolQuota::reserve(std::uint64_t bytes) {
  const std::uint64_t used = measure();
  std::lock_guard<std::mutex> lock(mutex_);
  if (used + reserved_ + bytes > max_bytes_) {
    full_ = true;
    refused_bytes_ = bytes;
    return false;
  }
  reserved_ += bytes;
  full_ = false;
  return true;
}

void SpoolQuota::release(std::uint64_t bytes) {
  std::lock_guard<std::mutex> lock(mutex_);
  reserved_ -= std::min(reserved_, bytes);
}

bool SpoolQuota::recheck() {
  const std::uint64_t used = measure();
  std::lock_guard<std::mutex> lock(mutex_);
  if (!full_) return false;
  if (used + reserved_ + refused_bytes_ > max_bytes_) return false;
  full_ = false;
  return true;
}

bool SpoolQuota::full() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return full_;
}

std::string write_spool_file(const std::string& dir, const std::string& capture_id, const std::string& label,
                             const nlohmann::ordered_json& header, const void* pixels, std::size_t size) {
  return write_spool_file(dir, capture_id, label, header, size,
                          [&](unsigned char* dst) { std::memcpy(dst, pixels, size); });
}

namespace {

// Fills the temporary file's pixel bytes after `offset` bytes already written: through a shared mapping
// of the allocated file (the fill writes each page once), else (no fallocate or no shared writable
// mapping on this filesystem) into a buffer that is then written.
void fill_pixels(int fd, std::size_t offset, std::size_t size, const PixelFill& fill, const std::string& path) {
  if (size == 0) return;
  // the blocks first: a full tmpfs answers ENOSPC here, where a store into the mapping would be a SIGBUS
  const int rc = ::posix_fallocate(fd, static_cast<off_t>(offset), static_cast<off_t>(size));
  if (rc != 0 && rc != EOPNOTSUPP && rc != EINVAL)
    throw SpoolError(error_code::kSpoolWriteFailed, "allocate " + path + ": " + std::generic_category().message(rc));
  void* map =
      rc != 0 ? MAP_FAILED : ::mmap(nullptr, offset + size, PROT_READ | PROT_WRITE, MAP_SHARED | MAP_POPULATE, fd, 0);
  if (map != MAP_FAILED) {
    try {
      fill(static_cast<unsigned char*>(map) + offset);
    } catch (...) {
      ::munmap(map, offset + size);
      throw;
    }
    if (::munmap(map, offset + size) != 0)
      throw SpoolError(error_code::kSpoolWriteFailed, "munmap " + path + ": " + errno_text());
    return;
  }
  std::vector<unsigned char> buf(size);  // a filesystem without shared writable mappings
  fill(buf.data());
  if (::lseek(fd, static_cast<off_t>(offset), SEEK_SET) < 0)
    throw SpoolError(error_code::kSpoolWriteFailed, "lseek " + path + ": " + errno_text());
  write_all(fd, buf.data(), size, path);
}

}  // namespace

std::string write_spool_file(const std::string& dir, const std::string& capture_id, const std::string& label,
                             const nlohmann::ordered_json& header, std::size_t size, const PixelFill& fill) {
  if (!header.contains("payload_bytes") || header["payload_bytes"].get<std::uint64_t>() != size)
    throw SpoolError(error_code::kSpoolBadHeader, "header payload_bytes does not match the pixel data size");
  const auto orientation = header.find("orientation");
  if (orientation == header.end() || !orientation->is_string() ||
      (*orientation != kOrientationAsDelivered && *orientation != kOrientationRot90Ccw))
    throw SpoolError(error_code::kSpoolBadHeader, "header orientation must be as_delivered or rot90ccw");
  std::string final_path = spool_final_path(dir, capture_id, label);
  const std::string temp_path = spool_temp_path(dir, capture_id, label);
  std::error_code ec;
  if (std::filesystem::exists(final_path, ec))
    throw SpoolError(error_code::kSpoolExists, "spool file already exists: " + final_path);

  const std::string text = header.dump();
  const std::uint32_t n = static_cast<std::uint32_t>(text.size());
  const unsigned char len_le[4] = {static_cast<unsigned char>(n & 0xff), static_cast<unsigned char>((n >> 8) & 0xff),
                                   static_cast<unsigned char>((n >> 16) & 0xff),
                                   static_cast<unsigned char>((n >> 24) & 0xff)};
  {
    Fd fd(::open(temp_path.c_str(), O_RDWR | O_CREAT | O_TRUNC | O_CLOEXEC, 0644));
    if (fd.get() < 0) throw SpoolError(error_code::kSpoolWriteFailed, "open " + temp_path + ": " + errno_text());
    try {
      write_all(fd.get(), registry::kSpoolMagic, sizeof registry::kSpoolMagic, temp_path);
      write_all(fd.get(), len_le, sizeof len_le, temp_path);
      write_all(fd.get(), text.data(), text.size(), temp_path);
      fill_pixels(fd.get(), sizeof registry::kSpoolMagic + sizeof len_le + text.size(), size, fill, temp_path);
      if (::fsync(fd.get()) != 0)
        throw SpoolError(error_code::kSpoolWriteFailed, "fsync " + temp_path + ": " + errno_text());
      if (fd.close() != 0) throw SpoolError(error_code::kSpoolWriteFailed, "close " + temp_path + ": " + errno_text());
    } catch (...) {
      ::unlink(temp_path.c_str());
      throw;
    }
  }
  try {
    rename_noreplace(temp_path, final_path);
  } catch (...) {
    ::unlink(temp_path.c_str());
    throw;
  }
  fsync_dir(dir);
  return final_path;
}

SpoolFile read_spool_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw SpoolError(error_code::kSpoolReadFailed, "cannot open " + path);
  std::string all((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  constexpr std::size_t kPrefix = registry::kSpoolPrefixBytes;
  constexpr std::size_t kMagic = sizeof registry::kSpoolMagic;
  static_assert(kPrefix == kMagic + 4, "the header length is a u32 right after the magic");
  static_assert(sizeof registry::kSpoolMagicV1 == kMagic, "both versions' magics are as long");
  if (all.size() < kPrefix || (std::memcmp(all.data(), registry::kSpoolMagic, kMagic) != 0 &&
                               std::memcmp(all.data(), registry::kSpoolMagicV1, kMagic) != 0))
    throw SpoolError(error_code::kSpoolBadMagic, path + ": not a " + std::string(registry::kSpoolMagic, kMagic) +
                                                     " or " + std::string(registry::kSpoolMagicV1, kMagic) + " file");
  const auto* b = reinterpret_cast<const unsigned char*>(all.data());
  const std::uint32_t n =
      b[kMagic] | (b[kMagic + 1] << 8) | (b[kMagic + 2] << 16) | (static_cast<std::uint32_t>(b[kMagic + 3]) << 24);
  if (all.size() < kPrefix + n) throw SpoolError(error_code::kSpoolTruncated, path + ": header truncated");
  SpoolFile f;
  f.header = nlohmann::json::parse(all.substr(kPrefix, n));
  f.pixels = all.substr(kPrefix + n);
  if (f.pixels.size() != f.header.at("payload_bytes").get<std::uint64_t>())
    throw SpoolError(error_code::kSpoolTruncated, path + ": pixel data size differs from payload_bytes");
  return f;
}

}  // namespace fgc
