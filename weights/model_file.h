#pragma once
// The model file: a GGUF-compatible container (see weights/FORMAT.md). ModelFile maps a file
// read-only and gives zero-copy views of its 64-byte-aligned tensors; ModelWriter writes one.
// Every problem with a file is reported as dvr::Error with a message naming it; nothing crashes.
#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "kernels/core/error.h"

namespace dvr {

// Element storage of a tensor. Values are the GGUF/ggml type ids where one exists.
enum class DType : uint32_t {
  f32 = 0,
  f16 = 1,
  i8 = 24,
  i32 = 26,
  u8 = 1000,  // project-specific: raw bytes (block-quantised layouts, images, tables)
};

const char* dtype_name(DType t);
// Bytes per element; 1 for u8 (raw byte blobs).
size_t dtype_size(DType t);

// A metadata value: a GGUF scalar, string or array of one element type.
struct MetaValue {
  enum class Kind : uint32_t {
    u8 = 0,
    i8 = 1,
    u16 = 2,
    i16 = 3,
    u32 = 4,
    i32 = 5,
    f32 = 6,
    boolean = 7,
    string = 8,
    array = 9,
    u64 = 10,
    i64 = 11,
    f64 = 12
  };
  Kind kind = Kind::u64;
  Kind elem = Kind::u64;             // element kind when kind == array
  int64_t i = 0;                     // any integer or boolean scalar
  uint64_t u = 0;                    // u64 scalars above INT64_MAX keep their value here too
  double f = 0;                      // f32 / f64 scalars
  std::string s;                     // strings
  std::vector<int64_t> ints;         // integer / boolean arrays (u64 elements bit-cast)
  std::vector<double> floats;        // f32 / f64 arrays
  std::vector<std::string> strings;  // string arrays
};

// "u8", "i64", "string", "array", ...
const char* meta_kind_name(MetaValue::Kind k);

struct TensorInfo {
  std::string name;
  DType dtype = DType::f32;
  std::vector<int64_t> shape;  // logical shape, outermost first (e.g. {out, in} for a Linear)
  std::string layout;          // how the bytes are arranged; "row_major" or a kernel packing name
  uint64_t offset = 0;         // from the start of the data section, multiple of 64
  uint64_t nbytes = 0;
  uint32_t crc32 = 0;          // CRC-32 (zlib polynomial) of the tensor's bytes
  const void* data = nullptr;  // points into the mapping (64-byte aligned)
};

struct OpenOptions {
  // Check every tensor's CRC-32 at open, and that every f32 and f16 tensor holds only finite
  // values. The metadata checksum is checked either way: it is cheap.
  bool verify_checksums = true;
  int threads = 0;  // threads verifying checksums; 0: the OpenMP default
};

class ModelFile {
 public:
  // Maps and validates `path`. Throws dvr::Error naming the problem (truncation, bad magic,
  // unknown version, metadata checksum mismatch, misaligned or overlapping tensors, tensor
  // checksum mismatch, non-finite weights, ...).
  static std::unique_ptr<ModelFile> open(const std::string& path, const OpenOptions& opt = {});
  // The same over a file image in the caller's memory, read in place: `bytes` must be 64-byte
  // aligned and stay valid and unchanged for the life of the ModelFile (and of every plan over
  // it). `name` stands for the path in messages.
  static std::unique_ptr<ModelFile> open_memory(const void* bytes, uint64_t size,
                                                const std::string& name,
                                                const OpenOptions& opt = {});
  ~ModelFile();
  ModelFile(const ModelFile&) = delete;
  ModelFile& operator=(const ModelFile&) = delete;

  const std::string& path() const { return path_; }
  uint64_t file_size() const { return size_; }
  uint32_t gguf_version() const { return version_; }
  // The verified CRC-32 of the metadata block (the value of dvr.metadata.crc32): identifies the
  // hyper-parameters and the tensor directory, tensor CRCs included.
  uint32_t metadata_crc32() const { return metadata_crc32_; }

  const std::map<std::string, MetaValue>& metadata() const { return meta_; }
  const MetaValue* find_meta(const std::string& key) const;
  // Typed getters: throw dvr::Error "metadata key 'k' is missing" / "... has kind X, expected Y".
  // get_int accepts every integer kind and bool; get_float f32 and f64. The float getters also
  // refuse NaN and infinities (checked in the stored precision), naming the key and the element.
  int64_t get_int(const std::string& key) const;
  bool get_bool(const std::string& key) const;
  double get_float(const std::string& key) const;
  const std::string& get_string(const std::string& key) const;
  std::vector<int64_t> get_int_array(const std::string& key) const;
  std::vector<double> get_float_array(const std::string& key) const;
  const std::vector<std::string>& get_string_array(const std::string& key) const;
  // Getters with a default for optional keys.
  int64_t get_int(const std::string& key, int64_t def) const;
  double get_float(const std::string& key, double def) const;

  const std::vector<TensorInfo>& tensors() const { return tensors_; }
  const TensorInfo* find_tensor(const std::string& name) const;
  // Throws dvr::Error "tensor 'name' is missing" when absent.
  const TensorInfo& tensor(const std::string& name) const;
  // Checks `name` exists with this dtype, shape and layout; throws naming the mismatch.
  const TensorInfo& expect_tensor(const std::string& name, DType dtype,
                                  const std::vector<int64_t>& shape,
                                  const std::string& layout = "row_major") const;
  // Bytes of weights mapped.
  uint64_t tensor_bytes() const;
  // Residency of the mapped file. prefault() asks the kernel to read it ahead (MADV_WILLNEED) and
  // reads one byte of every page, so that no run page-faults on the weights. lock() keeps every
  // page in RAM (mlock) until the file is unmapped; it throws dvr::Error with the RLIMIT_MEMLOCK
  // limit and how to raise it when the kernel refuses. Both may be called more than once.
  void prefault() const;
  void lock() const;
  // What open()'s verification would find wrong with one tensor of this file: "" when its
  // CRC-32 matches and (f32 and f16 tensors) every value is finite, else the problem in open()'s
  // words without the path, e.g. "tensor 'x' element 17 is inf: the weights are not finite". For
  // tools that list every bad tensor of a file opened without verification.
  std::string tensor_problem(const TensorInfo& t) const;

 private:
  ModelFile() = default;
  static std::unique_ptr<ModelFile> open_checked(const std::string& path, const OpenOptions& opt,
                                                 const void* memory = nullptr,
                                                 uint64_t memory_size = 0);
  std::string path_;
  bool owns_map_ = true;  // map_ is this file's mapping (false: the caller's memory)
  void* map_ = nullptr;
  uint64_t size_ = 0;
  uint32_t version_ = 0;
  uint32_t metadata_crc32_ = 0;
  std::map<std::string, MetaValue> meta_;
  std::vector<TensorInfo> tensors_;
  std::map<std::string, size_t> index_;
};

// Why mlock of `bytes` failed with errno `err`: the error, the RLIMIT_MEMLOCK limit and how to
// raise it.
std::string memory_lock_refusal(uint64_t bytes, int err);

// Writes the format byte for byte as the Python writer (weights/python/dvr_model/gguf.py) does:
// the same calls in the same order give identical files.
class ModelWriter {
 public:
  // Setting a key again replaces its value and keeps its place. Keys the format itself writes
  // (general.architecture, general.alignment, dvr.*) are refused, as are keys that are empty,
  // longer than 255 bytes or not printable ASCII.
  void set_u32(const std::string& key, uint32_t v);
  void set_i64(const std::string& key, int64_t v);
  void set_f32(const std::string& key, float v);
  void set_f64(const std::string& key, double v);
  void set_bool(const std::string& key, bool v);
  void set_string(const std::string& key, const std::string& v);
  void set_i64_array(const std::string& key, const std::vector<int64_t>& v);
  void set_f32_array(const std::string& key, const std::vector<float>& v);
  void set_string_array(const std::string& key, const std::vector<std::string>& v);
  // Copies the bytes. A row_major tensor has exactly prod(shape) * dtype_size bytes; any other
  // layout (packed panels, quantised blocks) has the byte size the layout gives, a whole number
  // of elements, and `shape` is logical. Throws dvr::Error on a size mismatch, a name already
  // used, or a name (1..63 bytes) or layout (1..63 bytes of [A-Za-z0-9_.-]) the format cannot
  // store.
  void add_tensor(const std::string& name, DType dtype, const std::vector<int64_t>& shape,
                  const void* data, size_t nbytes, const std::string& layout = "row_major");
  // The same, taking the bytes over instead of copying them.
  void add_tensor(const std::string& name, DType dtype, const std::vector<int64_t>& shape,
                  std::vector<unsigned char>&& bytes, const std::string& layout = "row_major");
  // Writes the file atomically (a temporary file in the same directory, then rename); `path` is
  // never left half written. Throws dvr::Error on I/O failure.
  void write(const std::string& path) const;

 private:
  struct PendingTensor {
    std::string name;
    DType dtype;
    std::vector<int64_t> shape;
    std::string layout;
    std::vector<unsigned char> bytes;
    uint32_t crc32 = 0;
  };
  void set_meta(const std::string& key, MetaValue v);
  std::vector<std::pair<std::string, MetaValue>> meta_;
  std::map<std::string, size_t> meta_index_;
  std::vector<PendingTensor> tensors_;
  std::map<std::string, size_t> tensor_index_;
};

// CRC-32 (reflected, polynomial 0xEDB88320, as zlib's crc32), continuing from `crc`.
uint32_t crc32(const void* data, size_t n, uint32_t crc = 0);

}  // namespace dvr
