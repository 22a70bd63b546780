// libFuzzer target: the input is a model file. It is opened as the runtime opens one (checksums
// verified), then once more without the checksum pass, so that inputs whose only fault is a tensor
// CRC still reach everything after it; every metadata value goes through every typed getter and
// every tensor through the lookups, with its first and last byte read so that AddressSanitizer
// checks each view lies inside the mapping. dvr::Error is the expected outcome of bad input;
// anything else (a crash, another exception, a leak) is a finding.
//
// The reader maps the file, and AddressSanitizer cannot see a read past the end of a mapping that
// stays inside its last page. So this target replaces mmap and munmap: a mapping of the fuzz
// input is a heap copy of exactly the file's size instead, and a read one byte past the file is
// a heap-buffer-overflow report. Every other mapping goes to the kernel unchanged.
#include <sys/mman.h>
#include <sys/stat.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <cerrno>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <memory>
#include <string>

#include "weights/model_file.h"

namespace {

struct stat g_input_stat;  // the memfd holding the input; valid once g_input_fd >= 0
int g_input_fd = -1;
void* g_copy = nullptr;  // the one live copy (the reader maps one file at a time)
size_t g_copy_size = 0;

bool is_input(int fd) {
  struct stat st;
  return g_input_fd >= 0 && fstat(fd, &st) == 0 && st.st_ino == g_input_stat.st_ino &&
         st.st_dev == g_input_stat.st_dev;
}

// One in-memory file for the whole run: no disk traffic, and the reader still maps a real file.
struct MemFile {
  int fd = -1;
  std::string path;
  MemFile() {
    fd = memfd_create("fuzz_model_file", MFD_CLOEXEC);
    if (fd < 0) std::abort();
    path = "/proc/self/fd/" + std::to_string(fd);
    if (fstat(fd, &g_input_stat) != 0) std::abort();
    g_input_fd = fd;
  }
  void set(const uint8_t* data, size_t size) const {
    if (ftruncate(fd, 0) != 0) std::abort();
    size_t done = 0;
    while (done < size) {
      const ssize_t n = pwrite(fd, data + done, size - done, static_cast<off_t>(done));
      if (n <= 0) std::abort();
      done += static_cast<size_t>(n);
    }
  }
};

template <class F>
void expect_error_or_value(F&& f) {
  try {
    f();
  } catch (const dvr::Error&) {
  }
}

void exercise(const dvr::ModelFile& m) {
  volatile uint64_t sink = m.file_size() + m.gguf_version() + m.tensor_bytes();
  for (const auto& kv : m.metadata()) {
    const std::string& key = kv.first;  // C++17 lambdas cannot capture a structured binding
    const dvr::MetaValue& value = kv.second;
    sink = sink + static_cast<uint64_t>(m.find_meta(key) == &value);
    sink = sink + dvr::meta_kind_name(value.kind)[0] + dvr::meta_kind_name(value.elem)[0];
    expect_error_or_value([&] { sink = sink + static_cast<uint64_t>(m.get_int(key)); });
    expect_error_or_value([&] { sink = sink + m.get_bool(key); });
    expect_error_or_value([&] { sink = sink + static_cast<uint64_t>(m.get_float(key) != 0); });
    expect_error_or_value([&] { sink = sink + m.get_string(key).size(); });
    expect_error_or_value([&] { sink = sink + m.get_int_array(key).size(); });
    expect_error_or_value([&] { sink = sink + m.get_float_array(key).size(); });
    expect_error_or_value([&] { sink = sink + m.get_string_array(key).size(); });
    expect_error_or_value([&] { sink = sink + static_cast<uint64_t>(m.get_int(key, 7)); });
    expect_error_or_value([&] { sink = sink + static_cast<uint64_t>(m.get_float(key, 0.5) != 0); });
  }
  expect_error_or_value([&] { sink = sink + static_cast<uint64_t>(m.get_int("fuzz.absent")); });
  sink = sink + static_cast<uint64_t>(m.get_int("fuzz.absent", 3));
  for (const dvr::TensorInfo& t : m.tensors()) {
    sink = sink + static_cast<uint64_t>(m.find_tensor(t.name) == &t);
    sink = sink + dvr::dtype_name(t.dtype)[0] + dvr::dtype_size(t.dtype);
    expect_error_or_value([&] { sink = sink + m.tensor(t.name).nbytes; });
    expect_error_or_value([&] { sink = sink + m.expect_tensor(t.name, t.dtype, t.shape, t.layout).offset; });
    expect_error_or_value([&] { sink = sink + m.expect_tensor(t.name, dvr::DType::u8, {1}).offset; });
    if (t.nbytes > 0 && t.data != nullptr) {
      const auto* bytes = static_cast<const volatile uint8_t*>(t.data);
      sink = sink + bytes[0] + bytes[t.nbytes - 1];
    }
  }
  expect_error_or_value([&] { sink = sink + m.tensor("fuzz.absent").nbytes; });
}

}  // namespace

extern "C" {
void* mmap(void* addr, size_t len, int prot, int flags, int fd, off_t off) {
  if (fd < 0 || (flags & MAP_ANONYMOUS) || !is_input(fd)) {
    return reinterpret_cast<void*>(syscall(SYS_mmap, addr, len, prot, flags, fd, off));
  }
  if (len == 0 || off != 0 || g_copy != nullptr) {
    errno = EINVAL;
    return MAP_FAILED;
  }
  // Page-aligned like a mapping; the sanitizer still poisons everything after `len` bytes.
  if (posix_memalign(&g_copy, 4096, len) != 0) {
    g_copy = nullptr;
    errno = ENOMEM;
    return MAP_FAILED;
  }
  size_t done = 0;
  while (done < len) {
    const ssize_t n = pread(fd, static_cast<char*>(g_copy) + done, len - done, static_cast<off_t>(done));
    if (n <= 0) break;  // past the end of the file: a real mapping would fault there too
    done += static_cast<size_t>(n);
  }
  g_copy_size = len;
  return g_copy;
}

int munmap(void* addr, size_t len) {
  if (addr != nullptr && addr == g_copy) {
    if (len != g_copy_size) std::abort();  // the reader unmaps what it mapped
    std::free(g_copy);
    g_copy = nullptr;
    return 0;
  }
  return static_cast<int>(syscall(SYS_munmap, addr, len));
}
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const MemFile file;
  file.set(data, size);
  // A copy left over means the reader did not unmap the last file: a leak of the mapping.
  if (g_copy != nullptr) std::abort();
  for (const bool verify : {true, false}) {
    dvr::OpenOptions opt;
    opt.verify_checksums = verify;
    opt.threads = 1;
    try {
      const std::unique_ptr<dvr::ModelFile> m = dvr::ModelFile::open(file.path, opt);
      exercise(*m);
    } catch (const dvr::Error&) {
    }
  }
  return 0;
}
