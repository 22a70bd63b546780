// DiffVLA++ Runtime: a header-only C++ wrapper over the C API (diffvla.h).
//
// dvr::api::Planner owns a handle (RAII, movable, not copyable). By default a failed call throws
// dvr::api::Error (status and message); define DIFFVLA_NO_EXCEPTIONS before including this header
// (or build with -fno-exceptions) and every call returns the dvr_status instead, the message
// being error(). The two modes live in distinct inline namespaces, so translation units built
// either way may be linked together. A successful run_cycle, read_result or read_topk allocates
// nothing (they are the C calls); a failure that throws builds the exception's message.
// A handle needs exclusive access for every call, const ones included (they record the message
// of a failure in the handle).
#ifndef DIFFVLA_DIFFVLA_HPP
#define DIFFVLA_DIFFVLA_HPP

#include <diffvla/diffvla.h>

#include <cstddef>
#include <cstdint>

#if !defined(DIFFVLA_NO_EXCEPTIONS) && !defined(__cpp_exceptions) && !defined(__EXCEPTIONS)
#define DIFFVLA_NO_EXCEPTIONS
#endif
#ifndef DIFFVLA_NO_EXCEPTIONS
#include <stdexcept>
#include <string>
#endif

namespace dvr::api {
#ifndef DIFFVLA_NO_EXCEPTIONS
inline namespace throwing {
#else
inline namespace status_codes {
#endif

#ifndef DIFFVLA_NO_EXCEPTIONS
class Error : public std::runtime_error {
 public:
  Error(dvr_status status, const char* message)
      : std::runtime_error(std::string(dvr_status_name(status)) + ": " + message),
        status_(status) {}
  dvr_status status() const { return status_; }

 private:
  dvr_status status_;
};
// Throws on failure; returns DVR_OK otherwise.
inline dvr_status check(dvr_status s, const char* message) {
  if (s != DVR_OK) throw Error(s, message);
  return s;
}
#else
inline dvr_status check(dvr_status s, const char*) { return s; }
#endif

inline dvr_options default_options() {
  dvr_options o;
  dvr_options_init(&o);
  return o;
}

inline dvr_image rgb_image(const uint8_t* data, int32_t width, int32_t height,
                           int64_t stride = 0) {
  dvr_image im;
  dvr_image_init(&im);
  im.format = DVR_PIXEL_RGB;
  im.width = width;
  im.height = height;
  im.data = data;
  im.stride = stride;
  return im;
}

inline dvr_image nv12_image(const uint8_t* y, const uint8_t* uv, int32_t width, int32_t height,
                            int64_t y_stride = 0, int64_t uv_stride = 0) {
  dvr_image im;
  dvr_image_init(&im);
  im.format = DVR_PIXEL_NV12;
  im.width = width;
  im.height = height;
  im.data = y;
  im.stride = y_stride;
  im.uv = uv;
  im.uv_stride = uv_stride;
  return im;
}

class Planner {
 public:
  Planner() = default;
  ~Planner() { dvr_close(h_); }
  Planner(Planner&& o) noexcept : h_(o.h_) { o.h_ = nullptr; }
  Planner& operator=(Planner&& o) noexcept {
    if (this != &o) {
      dvr_close(h_);
      h_ = o.h_;
      o.h_ = nullptr;
    }
    return *this;
  }
  Planner(const Planner&) = delete;
  Planner& operator=(const Planner&) = delete;

  // Opens a model file (into an empty Planner; an open one is closed first).
  dvr_status open(const char* path, bool verify = true) {
    close();
    return check(dvr_open_file(path, verify ? 1 : 0, DVR_API_VERSION, &h_), dvr_last_error());
  }
  dvr_status open_memory(const void* bytes, size_t size, bool verify = true) {
    close();
    return check(dvr_open_memory(bytes, size, verify ? 1 : 0, DVR_API_VERSION, &h_),
                 dvr_last_error());
  }
  void close() {
    dvr_close(h_);
    h_ = nullptr;
  }
  bool is_open() const { return h_ != nullptr; }
  dvr_planner* handle() const { return h_; }
  const char* error() const { return h_ ? dvr_planner_error(h_) : dvr_last_error(); }

  dvr_status compile(const dvr_options& options) { return wrap(dvr_compile(h_, &options)); }

  size_t input_count() const { return count(0); }
  size_t output_count() const { return count(1); }
  dvr_status input(size_t i, dvr_tensor_info* info) const { return at(0, i, info); }
  dvr_status output(size_t i, dvr_tensor_info* info) const { return at(1, i, info); }
  dvr_status find_input(const char* name, dvr_tensor_info* info) const {
    dvr_tensor_info_init(info);
    return wrap(dvr_tensor_find(h_, 0, name, info));
  }
  const char* metric_name(size_t i) const {
    const char* name = nullptr;
    return wrap(dvr_metric_name(h_, i, &name)) == DVR_OK ? name : nullptr;
  }

  dvr_status bind_image(const char* name, const dvr_image& image) {
    return wrap(dvr_bind_image(h_, name, &image));
  }
  dvr_status unbind_image(const char* name) { return wrap(dvr_bind_image(h_, name, nullptr)); }
  dvr_status bind_input(const char* name, const void* data, size_t bytes) {
    return wrap(dvr_bind_input(h_, name, data, bytes));
  }
  dvr_status set_input(const char* name, const void* data, size_t bytes) {
    return wrap(dvr_set_input(h_, name, data, bytes));
  }

  dvr_status run_cycle(double time_ms, const dvr_pose* pose = nullptr) {
    return wrap(dvr_run_cycle(h_, time_ms, pose));
  }
  // Fills `r` (its struct_size is set here).
  dvr_status read_result(dvr_result* r) const {
    if (r) r->struct_size = sizeof *r;
    return wrap(dvr_read_result(h_, r));
  }
  // Fills up to `capacity` candidates; *count is how many.
  dvr_status read_topk(dvr_candidate* out, size_t capacity, size_t* count) const {
    if (out)
      for (size_t i = 0; i < capacity; ++i) out[i].struct_size = sizeof(dvr_candidate);
    return wrap(dvr_read_topk(h_, out, capacity, count));
  }
  dvr_status wait_vla_idle() { return wrap(dvr_wait_vla_idle(h_)); }

 private:
  dvr_status wrap(dvr_status s) const { return check(s, error()); }
  size_t count(int is_output) const {
    size_t n = 0;
    wrap(dvr_tensor_count(h_, is_output, &n));
    return n;
  }
  dvr_status at(int is_output, size_t i, dvr_tensor_info* info) const {
    dvr_tensor_info_init(info);
    return wrap(dvr_tensor_at(h_, is_output, i, info));
  }

  dvr_planner* h_ = nullptr;
};

}  // inline namespace
}  // namespace dvr::api

#endif  // DIFFVLA_DIFFVLA_HPP
