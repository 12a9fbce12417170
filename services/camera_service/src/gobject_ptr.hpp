// Purpose: RAII owners for GLib/GObject resources (GError, GObject references) used around Aravis calls.
#pragma once

#include <glib-object.h>

#include <string>
#include <utility>

namespace fgc {

// Owns a GError*; pass out() to a GLib call, then test ok()/message().
class GErrorHolder {
 public:
  GErrorHolder() = default;
  GErrorHolder(const GErrorHolder&) = delete;
  GErrorHolder& operator=(const GErrorHolder&) = delete;
  ~GErrorHolder() { clear(); }

  GError** out() {
    clear();
    return &error_;
  }
  bool ok() const { return error_ == nullptr; }
  std::string message() const { return error_ != nullptr && error_->message != nullptr ? error_->message : ""; }
  void clear() {
    if (error_ != nullptr) g_error_free(error_);
    error_ = nullptr;
  }

 private:
  GError* error_ = nullptr;
};

// Owns one reference to a GObject-derived instance.
template <typename T>
class GObjectPtr {
 public:
  GObjectPtr() = default;
  explicit GObjectPtr(T* owned) : ptr_(owned) {}  // adopts the reference (transfer full)
  GObjectPtr(const GObjectPtr&) = delete;
  GObjectPtr& operator=(const GObjectPtr&) = delete;
  GObjectPtr(GObjectPtr&& o) noexcept : ptr_(std::exchange(o.ptr_, nullptr)) {}
  GObjectPtr& operator=(GObjectPtr&& o) noexcept {
    if (this != &o) {
      reset();
      ptr_ = std::exchange(o.ptr_, nullptr);
    }
    return *this;
  }
  ~GObjectPtr() { reset(); }

  T* get() const { return ptr_; }
  explicit operator bool() const { return ptr_ != nullptr; }
  void reset(T* owned = nullptr) {
    if (ptr_ != nullptr) g_object_unref(ptr_);
    ptr_ = owned;
  }

 private:
  T* ptr_ = nullptr;
};

}  // namespace fgc
