// Reader of the model file (weights/FORMAT.md). The file is mapped read-only and parsed with
// bounded reads: every count and length is checked against the bytes that remain before anything
// is allocated for it, so a truncated or hostile file ends in a dvr::Error naming the problem.
#include "weights/model_file.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <new>
#include <numeric>
#include <set>

#include "weights/gguf_layout.h"

#if defined(_OPENMP)
#include <omp.h>
#endif

namespace dvr {

namespace {

std::string mib(uint64_t bytes) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "%.1f MiB", static_cast<double>(bytes) / (1024.0 * 1024.0));
  return buf;
}

}  // namespace

std::string memory_lock_refusal(uint64_t bytes, int err) {
  std::string why = "cannot lock " + mib(bytes) + " in memory: " + std::strerror(err);
  rlimit lim{};
  if (getrlimit(RLIMIT_MEMLOCK, &lim) == 0) {
    why += lim.rlim_cur == RLIM_INFINITY ? std::string("; RLIMIT_MEMLOCK is unlimited")
                                         : "; RLIMIT_MEMLOCK is " + mib(static_cast<uint64_t>(lim.rlim_cur));
  }
  return why + " (raise it with `ulimit -l`, LimitMEMLOCK= in a systemd unit, or grant CAP_IPC_LOCK)";
}

const char* dtype_name(DType t) {
  switch (t) {
    case DType::f32:
      return "f32";
    case DType::f16:
      return "f16";
    case DType::i8:
      return "i8";
    case DType::i32:
      return "i32";
    case DType::u8:
      return "u8";
  }
  return "unknown";
}

size_t dtype_size(DType t) {
  switch (t) {
    case DType::f32:
    case DType::i32:
      return 4;
    case DType::f16:
      return 2;
    case DType::i8:
    case DType::u8:
      return 1;
  }
  return 0;
}

const char* meta_kind_name(MetaValue::Kind k) {
  using K = MetaValue::Kind;
  switch (k) {
    case K::u8:
      return "u8";
    case K::i8:
      return "i8";
    case K::u16:
      return "u16";
    case K::i16:
      return "i16";
    case K::u32:
      return "u32";
    case K::i32:
      return "i32";
    case K::f32:
      return "f32";
    case K::boolean:
      return "bool";
    case K::string:
      return "string";
    case K::array:
      return "array";
    case K::u64:
      return "u64";
    case K::i64:
      return "i64";
    case K::f64:
      return "f64";
  }
  return "unknown";
}

namespace {

using Kind = MetaValue::Kind;

std::string hex32(uint32_t v) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "0x%08" PRIx32, v);
  return buf;
}

std::string shape_str(const std::vector<int64_t>& shape) {
  std::string s = "[";
  for (size_t k = 0; k < shape.size(); ++k) {
    if (k) s += ", ";
    s += std::to_string(shape[k]);
  }
  return s + "]";
}

bool is_integer_kind(Kind k) {
  return k == Kind::u8 || k == Kind::i8 || k == Kind::u16 || k == Kind::i16 || k == Kind::u32 ||
         k == Kind::i32 || k == Kind::u64 || k == Kind::i64 || k == Kind::boolean;
}

bool is_float_kind(Kind k) { return k == Kind::f32 || k == Kind::f64; }

std::string kind_desc(const MetaValue& v) {
  if (v.kind == Kind::array) return std::string("array of ") + meta_kind_name(v.elem);
  return meta_kind_name(v.kind);
}

// Bytes a scalar of this kind takes in the file; 0 for strings and arrays (variable) and for
// unknown kinds.
uint64_t scalar_bytes(uint32_t kind) {
  switch (static_cast<Kind>(kind)) {
    case Kind::u8:
    case Kind::i8:
    case Kind::boolean:
      return 1;
    case Kind::u16:
    case Kind::i16:
      return 2;
    case Kind::u32:
    case Kind::i32:
    case Kind::f32:
      return 4;
    case Kind::u64:
    case Kind::i64:
    case Kind::f64:
      return 8;
    default:
      return 0;
  }
}

bool is_known_kind(uint32_t kind) { return kind <= static_cast<uint32_t>(Kind::f64); }

// Bounded little-endian reads over the mapped file. `what_` names the item being parsed so a
// truncation message says where it happened.
class Cursor {
 public:
  Cursor(const unsigned char* base, uint64_t size, const std::string& path)
      : base_(base), size_(size), path_(path) {}

  uint64_t pos() const { return pos_; }
  uint64_t remaining() const { return size_ - pos_; }
  void set_context(std::string what) { what_ = std::move(what); }
  const std::string& context() const { return what_; }

  [[noreturn]] void fail(const std::string& msg) const { throw Error(path_ + ": " + msg); }

  std::string field_desc(const char* field) const {
    return std::string(field) + (what_.empty() ? "" : " of " + what_);
  }

  // A fixed-size field the file ends inside: the file was cut.
  void need(uint64_t n, const char* field) const {
    if (n > remaining()) {
      fail("truncated: " + field_desc(field) + " needs " + std::to_string(n) + " bytes at offset " +
           std::to_string(pos_) + ", the file has " + std::to_string(size_) + " bytes");
    }
  }

  // Bytes a length field (at `field_at`) declares. More than remain means either a corrupt length
  // or a cut file, which cannot be told apart here.
  void need_declared(uint64_t n, const char* field, uint64_t field_at) const {
    if (n > remaining()) {
      fail("corrupt or truncated: " + field_desc(field) + " declares " + std::to_string(n) +
           " bytes (length at offset " + std::to_string(field_at) + "), more than the " +
           std::to_string(remaining()) + " bytes left of the file's " + std::to_string(size_));
    }
  }

  template <class T>
  T read(const char* field) {
    need(sizeof(T), field);
    T v;
    std::memcpy(&v, base_ + pos_, sizeof(T));
    pos_ += sizeof(T);
    return v;
  }

  std::string read_string(const char* field) {
    const uint64_t at = pos_;
    const uint64_t len = read<uint64_t>(field);
    need_declared(len, field, at);
    std::string s(reinterpret_cast<const char*>(base_ + pos_), static_cast<size_t>(len));
    pos_ += len;
    return s;
  }

 private:
  const unsigned char* base_;
  uint64_t size_;
  uint64_t pos_ = 0;
  const std::string& path_;
  std::string what_;
};

int64_t read_int_of_kind(Cursor& c, Kind k, uint64_t* as_unsigned, const char* field) {
  switch (k) {
    case Kind::u8: {
      const uint8_t v = c.read<uint8_t>(field);
      *as_unsigned = v;
      return v;
    }
    case Kind::i8: {
      const int8_t v = c.read<int8_t>(field);
      *as_unsigned = static_cast<uint64_t>(v);
      return v;
    }
    case Kind::u16: {
      const uint16_t v = c.read<uint16_t>(field);
      *as_unsigned = v;
      return v;
    }
    case Kind::i16: {
      const int16_t v = c.read<int16_t>(field);
      *as_unsigned = static_cast<uint64_t>(v);
      return v;
    }
    case Kind::u32: {
      const uint32_t v = c.read<uint32_t>(field);
      *as_unsigned = v;
      return v;
    }
    case Kind::i32: {
      const int32_t v = c.read<int32_t>(field);
      *as_unsigned = static_cast<uint64_t>(v);
      return v;
    }
    case Kind::u64: {
      const uint64_t v = c.read<uint64_t>(field);
      *as_unsigned = v;
      return static_cast<int64_t>(v);  // the reader keeps the unsigned value alongside
    }
    case Kind::i64: {
      const int64_t v = c.read<int64_t>(field);
      *as_unsigned = static_cast<uint64_t>(v);
      return v;
    }
    case Kind::boolean: {
      const uint8_t v = c.read<uint8_t>(field);
      if (v > 1) c.fail("invalid boolean value " + std::to_string(v) + " in " + c.context());
      *as_unsigned = v;
      return v;
    }
    default:
      c.fail("internal: not an integer kind");
  }
}

double read_float_of_kind(Cursor& c, Kind k, const char* field) {
  if (k == Kind::f32) return c.read<float>(field);
  return c.read<double>(field);
}

MetaValue read_value(Cursor& c, uint32_t type, const std::string& key) {
  if (!is_known_kind(type)) {
    c.fail("unknown metadata value type " + std::to_string(type) + " for key '" + key + "'");
  }
  MetaValue v;
  v.kind = static_cast<Kind>(type);
  if (v.kind == Kind::string) {
    v.s = c.read_string("string value");
  } else if (is_float_kind(v.kind)) {
    v.f = read_float_of_kind(c, v.kind, "value");
  } else if (v.kind != Kind::array) {
    v.i = read_int_of_kind(c, v.kind, &v.u, "value");
  } else {
    const uint32_t elem = c.read<uint32_t>("array element type");
    if (elem == static_cast<uint32_t>(Kind::array)) {
      c.fail("metadata key '" + key + "' is an array of arrays, which this format does not use");
    }
    if (!is_known_kind(elem)) {
      c.fail("unknown metadata array element type " + std::to_string(elem) + " for key '" + key +
             "'");
    }
    v.elem = static_cast<Kind>(elem);
    const uint64_t count_at = c.pos();
    const uint64_t count = c.read<uint64_t>("array length");
    // Every element takes at least this many bytes (a string at least its 8-byte length), so a
    // count the remaining bytes cannot hold is rejected before anything is allocated.
    const uint64_t min_elem = v.elem == Kind::string ? 8 : scalar_bytes(elem);
    if (count > gguf::kMaxArrayElements) {
      c.fail("metadata key '" + key + "' declares " + std::to_string(count) +
             " array elements (this format allows at most " +
             std::to_string(gguf::kMaxArrayElements) + ")");
    }
    if (count > c.remaining() / min_elem) {
      c.fail("corrupt or truncated: metadata key '" + key + "' declares " + std::to_string(count) +
             " array elements (count at offset " + std::to_string(count_at) + ", at least " +
             std::to_string(min_elem) + " bytes each), more than the " +
             std::to_string(c.remaining()) + " bytes left of the file's " +
             std::to_string(c.pos() + c.remaining()));
    }
    if (v.elem == Kind::string) {
      v.strings.reserve(count);
      for (uint64_t k = 0; k < count; ++k) v.strings.push_back(c.read_string("array string"));
    } else if (is_float_kind(v.elem)) {
      v.floats.reserve(count);
      for (uint64_t k = 0; k < count; ++k)
        v.floats.push_back(read_float_of_kind(c, v.elem, "array element"));
    } else {
      v.ints.reserve(count);
      uint64_t ignored = 0;
      for (uint64_t k = 0; k < count; ++k) {
        v.ints.push_back(read_int_of_kind(c, v.elem, &ignored, "array element"));
      }
    }
  }
  return v;
}

struct RawTensor {
  std::string name;
  std::vector<uint64_t> dims;
  uint32_t type = 0;
  uint64_t offset = 0;
  uint64_t nbytes = 0;
};

[[noreturn]] void fail_file(const std::string& path, const std::string& msg) {
  throw Error(path + ": " + msg);
}

// The finiteness scan works in blocks of a fixed element count, which the compiler vectorises;
// only a block with a hit is searched element by element.
constexpr uint64_t kScanBlock = 64;

// Index of the first element whose exponent bits (`exp_mask`) are all ones, i.e. an infinity or
// a NaN, among the `n` elements of type Bits at `p`; -1 if there is none.
template <class Bits>
int64_t first_non_finite(const unsigned char* p, uint64_t n, Bits exp_mask) {
  uint64_t i = 0;
  for (; i + kScanBlock <= n; i += kScanBlock) {
    Bits hits = 0;
    for (uint64_t k = 0; k < kScanBlock; ++k) {
      Bits x;
      std::memcpy(&x, p + (i + k) * sizeof(Bits), sizeof(Bits));
      hits |= static_cast<Bits>((x & exp_mask) == exp_mask);
    }
    if (hits != 0) break;
  }
  for (; i < n; ++i) {
    Bits x;
    std::memcpy(&x, p + i * sizeof(Bits), sizeof(Bits));
    if ((x & exp_mask) == exp_mask) return static_cast<int64_t>(i);
  }
  return -1;
}

struct TensorCheck {
  uint32_t crc = 0;
  int64_t non_finite = -1;  // flat index of the first inf or NaN of an f32 / f16 tensor
};

// Bytes per step of the verification pass: the finiteness scan reads what the CRC just brought
// into cache.
constexpr uint64_t kVerifyChunk = uint64_t{256} << 10;

TensorCheck verify_tensor(const TensorInfo& ti) {
  TensorCheck r;
  const unsigned char* p = static_cast<const unsigned char*>(ti.data);
  const uint64_t esize =
      ti.dtype == DType::f32 ? 4 : ti.dtype == DType::f16 ? 2 : 0;  // only floats are scanned
  for (uint64_t off = 0; off < ti.nbytes; off += kVerifyChunk) {
    const uint64_t len = std::min(kVerifyChunk, ti.nbytes - off);
    r.crc = crc32(p + off, static_cast<size_t>(len), r.crc);
    if (esize == 0 || r.non_finite >= 0) continue;
    const int64_t bad = esize == 4 ? first_non_finite<uint32_t>(p + off, len / 4, 0x7f800000u)
                                   : first_non_finite<uint16_t>(p + off, len / 2, 0x7c00u);
    if (bad >= 0) r.non_finite = static_cast<int64_t>(off / esize) + bad;
  }
  return r;
}

// "inf", "-inf" or "nan" for the element of an f32 / f16 tensor the scan found.
std::string non_finite_name(const TensorInfo& ti, int64_t index) {
  const unsigned char* p = static_cast<const unsigned char*>(ti.data);
  bool nan = false, negative = false;
  if (ti.dtype == DType::f32) {
    uint32_t x;
    std::memcpy(&x, p + static_cast<uint64_t>(index) * 4, 4);
    nan = (x & 0x007fffffu) != 0;
    negative = (x >> 31) != 0;
  } else {
    uint16_t x;
    std::memcpy(&x, p + static_cast<uint64_t>(index) * 2, 2);
    nan = (x & 0x03ffu) != 0;
    negative = (x >> 15) != 0;
  }
  return nan ? "nan" : negative ? "-inf" : "inf";
}

// The verification's verdict on one tensor, "" when it passes. A changed byte is reported as a
// checksum mismatch; a matching checksum over non-finite values means the weights were written
// that way.
std::string tensor_check_problem(const TensorInfo& ti, const TensorCheck& r) {
  if (r.crc != ti.crc32) {
    return "tensor '" + ti.name + "' checksum mismatch (stored " + hex32(ti.crc32) +
           ", computed " + hex32(r.crc) + ")";
  }
  if (r.non_finite >= 0) {
    return "tensor '" + ti.name + "' element " + std::to_string(r.non_finite) + " is " +
           non_finite_name(ti, r.non_finite) + ": the weights are not finite";
  }
  return "";
}

class Mapping {
 public:
  ~Mapping() {
    if (addr_ != nullptr) munmap(addr_, size_);
    if (fd_ >= 0) close(fd_);
  }
  int fd_ = -1;
  void* addr_ = nullptr;
  uint64_t size_ = 0;
};

}  // namespace

std::unique_ptr<ModelFile> ModelFile::open(const std::string& path, const OpenOptions& opt) {
  // The limits above keep what a file can make the reader allocate to a small multiple of the
  // file's own size; running out of memory anyway is still reported as the file's problem.
  try {
    return open_checked(path, opt);
  } catch (const std::bad_alloc&) {
    throw Error(path + ": out of memory while reading the file's metadata");
  }
}

std::unique_ptr<ModelFile> ModelFile::open_memory(const void* bytes, uint64_t size,
                                                  const std::string& name, const OpenOptions& opt) {
  if (bytes == nullptr) fail_file(name, "no file image (null pointer)");
  if (reinterpret_cast<uintptr_t>(bytes) % 64 != 0)
    fail_file(name, "the file image must be 64-byte aligned (its tensors are read in place)");
  try {
    return open_checked(name, opt, bytes, size);
  } catch (const std::bad_alloc&) {
    throw Error(name + ": out of memory while reading the file's metadata");
  }
}

std::unique_ptr<ModelFile> ModelFile::open_checked(const std::string& path, const OpenOptions& opt,
                                                   const void* memory, uint64_t memory_size) {
  Mapping m;
  const unsigned char* base = static_cast<const unsigned char*>(memory);
  if (memory != nullptr) {
    m.size_ = memory_size;
  } else {
    m.fd_ = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (m.fd_ < 0) fail_file(path, std::string("cannot open: ") + std::strerror(errno));
    struct stat st;
    if (fstat(m.fd_, &st) != 0)
      fail_file(path, std::string("cannot stat: ") + std::strerror(errno));
    if (!S_ISREG(st.st_mode)) fail_file(path, "not a regular file");
    m.size_ = static_cast<uint64_t>(st.st_size);
    if (m.size_ > 0) {
      m.addr_ = mmap(nullptr, m.size_, PROT_READ, MAP_PRIVATE, m.fd_, 0);
      if (m.addr_ == MAP_FAILED) {
        m.addr_ = nullptr;
        fail_file(path, std::string("cannot map: ") + std::strerror(errno));
      }
    }
    base = static_cast<const unsigned char*>(m.addr_);
  }

  std::unique_ptr<ModelFile> mf(new ModelFile());
  mf->path_ = path;
  mf->size_ = m.size_;

  // Header.
  Cursor c(base, m.size_, path);
  c.set_context("the header");
  const uint32_t magic = c.read<uint32_t>("magic");
  if (magic != gguf::kMagic) {
    char shown[8];
    std::snprintf(shown, sizeof shown, "%c%c%c%c", base[0], base[1], base[2], base[3]);
    bool printable = true;
    for (int k = 0; k < 4; ++k) printable = printable && base[k] >= 0x20 && base[k] < 0x7f;
    fail_file(path, std::string("not a GGUF file (magic ") +
                        (printable ? "'" + std::string(shown) + "'" : hex32(magic)) +
                        ", expected 'GGUF')");
  }
  mf->version_ = c.read<uint32_t>("version");
  if (mf->version_ != gguf::kVersion) {
    fail_file(path, "unsupported GGUF version " + std::to_string(mf->version_) +
                        " (this reader supports " + std::to_string(gguf::kVersion) + ")");
  }
  const uint64_t n_tensors = c.read<uint64_t>("tensor count");
  const uint64_t n_kv = c.read<uint64_t>("metadata count");
  // Smallest possible entries: a key-value is an 8-byte length, one key byte, a 4-byte type and
  // a 1-byte value; a tensor info a length, one name byte, n_dims, one dim, a type and an offset.
  constexpr uint64_t kMinKvBytes = 8 + 1 + 4 + 1;
  constexpr uint64_t kMinTensorInfoBytes = 8 + 1 + 4 + 8 + 4 + 8;
  if (n_kv > gguf::kMaxMetadataEntries) {
    fail_file(path, "the header declares " + std::to_string(n_kv) +
                        " metadata entries (this format allows at most " +
                        std::to_string(gguf::kMaxMetadataEntries) + ")");
  }
  if (n_tensors > gguf::kMaxTensors) {
    fail_file(path, "the header declares " + std::to_string(n_tensors) +
                        " tensors (this format allows at most " +
                        std::to_string(gguf::kMaxTensors) + ")");
  }
  if (n_kv > c.remaining() / kMinKvBytes) {
    fail_file(path, "corrupt or truncated: the header declares " + std::to_string(n_kv) +
                        " metadata entries (count at offset 16), more than the file's " +
                        std::to_string(m.size_) + " bytes can hold");
  }
  if (n_tensors > c.remaining() / kMinTensorInfoBytes) {
    fail_file(path, "corrupt or truncated: the header declares " + std::to_string(n_tensors) +
                        " tensors (count at offset 8), more than the file's " +
                        std::to_string(m.size_) + " bytes can hold");
  }

  // Metadata. The checksum entry's place is kept: its bytes are the ones its CRC leaves out.
  uint64_t crc_entry = n_kv, crc_entry_begin = 0, crc_entry_end = 0;
  for (uint64_t k = 0; k < n_kv; ++k) {
    const uint64_t entry_begin = c.pos();
    c.set_context("metadata entry #" + std::to_string(k));
    std::string key = c.read_string("key");
    if (key.empty()) fail_file(path, "metadata entry #" + std::to_string(k) + " has an empty key");
    c.set_context("metadata key '" + key + "'");
    const uint32_t type = c.read<uint32_t>("value type");
    MetaValue v = read_value(c, type, key);
    if (key == gguf::kKeyMetadataCrc32) {
      crc_entry = k;
      crc_entry_begin = entry_begin;
      crc_entry_end = c.pos();
    }
    if (!mf->meta_.emplace(key, std::move(v)).second)
      fail_file(path, "duplicate metadata key '" + key + "'");
  }

  // Tensor directory.
  std::vector<RawTensor> raw;
  raw.reserve(n_tensors);
  std::set<std::string> names;
  for (uint64_t t = 0; t < n_tensors; ++t) {
    c.set_context("tensor info #" + std::to_string(t));
    RawTensor r;
    r.name = c.read_string("name");
    if (r.name.empty()) fail_file(path, "tensor info #" + std::to_string(t) + " has an empty name");
    if (r.name.size() > gguf::kMaxTensorNameBytes) {
      fail_file(path, "tensor name '" + r.name + "' is " + std::to_string(r.name.size()) +
                          " bytes long (GGUF allows at most " +
                          std::to_string(gguf::kMaxTensorNameBytes) + ")");
    }
    if (!names.insert(r.name).second) fail_file(path, "duplicate tensor name '" + r.name + "'");
    c.set_context("tensor '" + r.name + "'");
    const uint32_t n_dims = c.read<uint32_t>("n_dims");
    if (n_dims < 1 || n_dims > gguf::kMaxGgufDims) {
      fail_file(path, "tensor '" + r.name + "' has n_dims " + std::to_string(n_dims) +
                          " (GGUF allows 1 to " + std::to_string(gguf::kMaxGgufDims) + ")");
    }
    uint64_t elements = 1;
    for (uint32_t d = 0; d < n_dims; ++d) {
      const uint64_t dim = c.read<uint64_t>("dimension");
      if (dim > static_cast<uint64_t>(INT64_MAX) ||
          __builtin_mul_overflow(elements, dim, &elements) ||
          elements > static_cast<uint64_t>(INT64_MAX)) {
        fail_file(path, "tensor '" + r.name + "' dimensions overflow (dimension " +
                            std::to_string(d) + " is " + std::to_string(dim) + ")");
      }
      r.dims.push_back(dim);
    }
    r.type = c.read<uint32_t>("ggml type");
    const uint64_t type_size = gguf::ggml_type_size(r.type);
    if (type_size == 0) {
      fail_file(path, "tensor '" + r.name + "' has unsupported ggml type " +
                          std::to_string(r.type) +
                          " (this format uses F32 0, F16 1, I8 24, I32 26)");
    }
    if (__builtin_mul_overflow(elements, type_size, &r.nbytes)) {
      fail_file(path, "tensor '" + r.name + "' dimensions overflow");
    }
    r.offset = c.read<uint64_t>("offset");
    raw.push_back(std::move(r));
  }
  const uint64_t header_end = c.pos();
  const uint64_t data_start = gguf::align_up(header_end, gguf::kAlignment);

  // The format version before the metadata checksum: a version-1 file has no checksum, and what
  // its owner needs to hear is that it must be re-exported.
  const MetaValue* fv = mf->find_meta(gguf::kKeyFormatVersion);
  if (fv == nullptr || fv->kind != Kind::u32) {
    fail_file(path, std::string("metadata key '") + gguf::kKeyFormatVersion + "' is " +
                        (fv ? "not a u32" : "missing"));
  }
  if (fv->u == 1) {
    fail_file(path,
              "format version 1 predates the metadata checksum (format version 2): re-export it "
              "with this release's dvr_model tools");
  }
  if (fv->u != gguf::kFormatVersion) {
    fail_file(path, "format version " + std::to_string(fv->u) +
                        " is not supported (this build reads " +
                        std::to_string(gguf::kFormatVersion) + ")");
  }

  // Metadata checksum: every header byte up to the data section except the checksum entry, so
  // no hyper-parameter, tensor-directory field or tensor CRC can change unnoticed. Checked before
  // anything below reads those fields, so an edit is reported as what it is.
  const std::string crc_key = std::string("metadata key '") + gguf::kKeyMetadataCrc32 + "'";
  if (crc_entry == n_kv) {
    fail_file(path, crc_key + " is missing (format version " +
                        std::to_string(gguf::kFormatVersion) + " ends the metadata with it)");
  }
  if (crc_entry != n_kv - 1) {
    fail_file(path, crc_key + " is entry #" + std::to_string(crc_entry) + " of " +
                        std::to_string(n_kv) + "; the format requires it to be the last");
  }
  const MetaValue& crc_value = *mf->find_meta(gguf::kKeyMetadataCrc32);
  if (crc_value.kind != Kind::u32) {
    fail_file(path, crc_key + " has kind " + kind_desc(crc_value) + ", expected u32");
  }
  if (data_start > m.size_) {
    fail_file(path, "truncated: the padding after the tensor infos needs " +
                        std::to_string(data_start - header_end) + " bytes at offset " +
                        std::to_string(header_end) + ", the file has " + std::to_string(m.size_) +
                        " bytes");
  }
  const uint32_t stored_meta_crc = static_cast<uint32_t>(crc_value.u);
  const uint32_t computed_meta_crc =
      crc32(base + crc_entry_end, static_cast<size_t>(data_start - crc_entry_end),
            crc32(base, static_cast<size_t>(crc_entry_begin)));
  if (computed_meta_crc != stored_meta_crc) {
    fail_file(path, "metadata checksum mismatch (stored " + hex32(stored_meta_crc) +
                        ", computed " + hex32(computed_meta_crc) +
                        "): the hyper-parameters or the tensor directory were changed after the "
                        "file was written");
  }
  mf->metadata_crc32_ = stored_meta_crc;

  // Alignment. GGUF's default without the key is 32, so a file relying on the default would be
  // laid out differently by GGUF tools: the key is required.
  const MetaValue* align = mf->find_meta(gguf::kKeyAlignment);
  if (align == nullptr) {
    fail_file(path, std::string("metadata key '") + gguf::kKeyAlignment +
                        "' is missing (this format requires " + std::to_string(gguf::kAlignment) +
                        ")");
  }
  if (align->kind != Kind::u32) {
    fail_file(path, std::string("metadata key '") + gguf::kKeyAlignment + "' has kind " +
                        kind_desc(*align) + ", expected u32");
  }
  if (align->u != gguf::kAlignment) {
    fail_file(path, std::string("metadata key '") + gguf::kKeyAlignment + "' is " +
                        std::to_string(align->u) + " (this format requires " +
                        std::to_string(gguf::kAlignment) + ")");
  }

  // Data section: tensors packed in directory order, each padded to 64 bytes, as ggml requires.
  // The directory passed its checksum, so a file shorter than it says was cut.
  uint64_t expected_offset = 0;
  for (size_t t = 0; t < raw.size(); ++t) {
    const RawTensor& r = raw[t];
    if (r.offset % gguf::kAlignment != 0) {
      fail_file(path, "tensor '" + r.name + "' offset " + std::to_string(r.offset) +
                          " is not a multiple of " + std::to_string(gguf::kAlignment));
    }
    if (r.offset < expected_offset) {
      fail_file(path, "tensor '" + r.name + "' at offset " + std::to_string(r.offset) +
                          " overlaps tensor '" + raw[t - 1].name + "' (which ends at " +
                          std::to_string(raw[t - 1].offset + raw[t - 1].nbytes) + ")");
    }
    if (r.offset > expected_offset) {
      fail_file(path, "tensor '" + r.name + "' offset " + std::to_string(r.offset) + ", expected " +
                          std::to_string(expected_offset) +
                          " (tensors are packed in directory order)");
    }
    const uint64_t room = m.size_ >= data_start ? m.size_ - data_start : 0;
    if (r.nbytes > room || r.offset > room - r.nbytes) {
      fail_file(path, "truncated: tensor '" + r.name + "' (" + std::to_string(r.nbytes) +
                          " bytes at file offset " + std::to_string(data_start + r.offset) +
                          ") runs past the end of the file (" + std::to_string(m.size_) +
                          " bytes)");
    }
    expected_offset = gguf::align_up(r.offset + r.nbytes, gguf::kAlignment);
  }
  const uint64_t expected_size = data_start + expected_offset;
  if (m.size_ < expected_size) {
    fail_file(path, "truncated: the file has " + std::to_string(m.size_) +
                        " bytes, its layout needs " + std::to_string(expected_size));
  }
  if (m.size_ > expected_size) {
    fail_file(path, "the file has " + std::to_string(m.size_ - expected_size) +
                        " unexpected bytes after the data section (" +
                        std::to_string(expected_size) + " bytes)");
  }

  // Project metadata.
  const MetaValue* arch = mf->find_meta(gguf::kKeyArchitecture);
  if (arch == nullptr || arch->kind != Kind::string) {
    fail_file(path, std::string("metadata key '") + gguf::kKeyArchitecture + "' is " +
                        (arch ? "not a string" : "missing") + " (expected '" + gguf::kArchitecture +
                        "')");
  }
  if (arch->s != gguf::kArchitecture) {
    fail_file(path, "architecture is '" + arch->s + "', expected '" + gguf::kArchitecture + "'");
  }
  auto tensor_array = [&](const char* key, Kind elem) -> const MetaValue& {
    const MetaValue* v = mf->find_meta(key);
    if (v == nullptr) fail_file(path, std::string("metadata key '") + key + "' is missing");
    const bool elem_ok = v->kind == Kind::array && v->elem == elem;
    if (!elem_ok) {
      fail_file(path, std::string("metadata key '") + key + "' has kind " + kind_desc(*v) +
                          ", expected array of " + meta_kind_name(elem));
    }
    return *v;
  };
  auto array_len = [](const MetaValue& v) {
    return v.elem == Kind::string ? v.strings.size() : v.ints.size();
  };
  const MetaValue& a_dtype = tensor_array(gguf::kKeyTensorDtype, Kind::u32);
  const MetaValue& a_layout = tensor_array(gguf::kKeyTensorLayout, Kind::string);
  const MetaValue& a_rank = tensor_array(gguf::kKeyTensorRank, Kind::u32);
  const MetaValue& a_shape = tensor_array(gguf::kKeyTensorShape, Kind::i64);
  const MetaValue& a_crc = tensor_array(gguf::kKeyTensorCrc32, Kind::u32);
  for (auto [key, arr] : {std::pair<const char*, const MetaValue*>{gguf::kKeyTensorDtype, &a_dtype},
                          {gguf::kKeyTensorLayout, &a_layout},
                          {gguf::kKeyTensorRank, &a_rank},
                          {gguf::kKeyTensorCrc32, &a_crc}}) {
    if (array_len(*arr) != n_tensors) {
      fail_file(path, std::string("metadata key '") + key + "' has " +
                          std::to_string(array_len(*arr)) + " entries, the file has " +
                          std::to_string(n_tensors) + " tensors");
    }
  }
  uint64_t rank_sum = 0;
  for (int64_t r : a_rank.ints) {
    if (r > static_cast<int64_t>(gguf::kMaxRank)) {
      fail_file(path, std::string("metadata key '") + gguf::kKeyTensorRank + "' has rank " +
                          std::to_string(r) + " (at most " + std::to_string(gguf::kMaxRank) + ")");
    }
    rank_sum += static_cast<uint64_t>(r);
  }
  if (a_shape.ints.size() != rank_sum) {
    fail_file(path, std::string("metadata key '") + gguf::kKeyTensorShape + "' has " +
                        std::to_string(a_shape.ints.size()) + " entries, the ranks in '" +
                        gguf::kKeyTensorRank + "' add up to " + std::to_string(rank_sum));
  }

  mf->tensors_.resize(raw.size());
  size_t shape_pos = 0;
  for (size_t t = 0; t < raw.size(); ++t) {
    const RawTensor& r = raw[t];
    TensorInfo& ti = mf->tensors_[t];
    ti.name = r.name;
    const uint32_t dt = static_cast<uint32_t>(a_dtype.ints[t]);
    if (!gguf::is_known_dtype(dt)) {
      fail_file(path, "tensor '" + r.name + "' has unknown dtype " + std::to_string(dt) + " in '" +
                          gguf::kKeyTensorDtype + "'");
    }
    ti.dtype = static_cast<DType>(dt);
    ti.layout = a_layout.strings[t];
    if (ti.layout.empty()) fail_file(path, "tensor '" + r.name + "' has an empty layout name");
    const size_t rank = static_cast<size_t>(a_rank.ints[t]);
    ti.shape.assign(a_shape.ints.begin() + static_cast<std::ptrdiff_t>(shape_pos),
                    a_shape.ints.begin() + static_cast<std::ptrdiff_t>(shape_pos + rank));
    shape_pos += rank;
    ti.offset = r.offset;
    ti.nbytes = r.nbytes;
    ti.crc32 = static_cast<uint32_t>(a_crc.ints[t]);
    ti.data = base + data_start + r.offset;

    int64_t elements = 0;
    if (!gguf::shape_elements(ti.shape, &elements)) {
      fail_file(path, "tensor '" + r.name + "' has an invalid logical shape " +
                          shape_str(ti.shape) + " (negative or overflowing)");
    }
    const uint64_t esize = dtype_size(ti.dtype);
    if (ti.layout == gguf::kRowMajor) {
      uint64_t expect_bytes = 0;
      if (__builtin_mul_overflow(static_cast<uint64_t>(elements), esize, &expect_bytes) ||
          expect_bytes != ti.nbytes) {
        fail_file(path, "tensor '" + r.name + "' logical shape " + shape_str(ti.shape) + " of " +
                            dtype_name(ti.dtype) + " needs " + std::to_string(elements) + " x " +
                            std::to_string(esize) + " bytes, the tensor has " +
                            std::to_string(ti.nbytes));
      }
    } else if (ti.nbytes % esize != 0) {
      fail_file(path, "tensor '" + r.name + "' has " + std::to_string(ti.nbytes) +
                          " bytes, not a whole number of " + dtype_name(ti.dtype) + " elements");
    }
    const gguf::GgufDecl decl = gguf::gguf_decl(ti.dtype, ti.layout, ti.shape, ti.nbytes);
    if (decl.type != r.type || decl.dims != r.dims) {
      fail_file(path, "tensor '" + r.name + "' GGUF declaration (ggml type " +
                          std::to_string(r.type) + ", " + std::to_string(r.dims.size()) +
                          " dims) disagrees with its dtype " + dtype_name(ti.dtype) + ", layout '" +
                          ti.layout + "' and shape " + shape_str(ti.shape));
    }
    mf->index_.emplace(ti.name, t);
  }

  if (opt.verify_checksums && !mf->tensors_.empty()) {
    // Largest tensors first, one tensor per thread at a time: balances a few big embeddings
    // against many small layers.
    const int64_t n = static_cast<int64_t>(mf->tensors_.size());
    std::vector<int64_t> order(static_cast<size_t>(n));
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(), [&](int64_t a, int64_t b) {
      return mf->tensors_[static_cast<size_t>(a)].nbytes >
             mf->tensors_[static_cast<size_t>(b)].nbytes;
    });
    std::vector<TensorCheck> computed(static_cast<size_t>(n));
#if defined(_OPENMP)
    const int threads = opt.threads > 0 ? opt.threads : omp_get_max_threads();
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads)
#endif
    for (int64_t k = 0; k < n; ++k) {
      const size_t t = static_cast<size_t>(order[static_cast<size_t>(k)]);
      computed[t] = verify_tensor(mf->tensors_[t]);
    }
    for (size_t t = 0; t < mf->tensors_.size(); ++t) {
      const std::string problem = tensor_check_problem(mf->tensors_[t], computed[t]);
      if (!problem.empty()) fail_file(path, problem);
    }
  }

  // The mapping now belongs to the ModelFile; the descriptor is no longer needed.
  if (memory != nullptr) {
    mf->map_ = const_cast<void*>(memory);
    mf->owns_map_ = false;
  } else {
    mf->map_ = m.addr_;
    m.addr_ = nullptr;
  }
  return mf;
}

void ModelFile::prefault() const {
  if (map_ == nullptr || size_ == 0) return;
  madvise(map_, size_, MADV_WILLNEED);  // advice only: a refusal changes nothing
  const long page = sysconf(_SC_PAGESIZE);
  const uint64_t step = page > 0 ? static_cast<uint64_t>(page) : 4096;
  const volatile unsigned char* p = static_cast<const unsigned char*>(map_);
  unsigned char sink = 0;
  for (uint64_t off = 0; off < size_; off += step) sink = static_cast<unsigned char>(sink ^ p[off]);
  sink = static_cast<unsigned char>(sink ^ p[size_ - 1]);
  (void)sink;
}

void ModelFile::lock() const {
  if (map_ == nullptr || size_ == 0) return;
  if (mlock(map_, size_) != 0) throw Error(path_ + ": " + memory_lock_refusal(size_, errno));
}

ModelFile::~ModelFile() {
  if (map_ != nullptr && owns_map_) munmap(map_, size_);
}

const MetaValue* ModelFile::find_meta(const std::string& key) const {
  auto it = meta_.find(key);
  return it == meta_.end() ? nullptr : &it->second;
}

namespace {

[[noreturn]] void meta_fail(const std::string& path, const std::string& key,
                            const std::string& problem) {
  throw Error(path + ": metadata key '" + key + "' " + problem);
}

// An f32 value was widened to double exactly, so it is finite exactly when the stored f32 is;
// f64 values are checked as f64 (the callers check their own ranges). `index` < 0: a scalar.
void check_finite(const std::string& path, const std::string& key, Kind kind, double x,
                  int64_t index) {
  if (std::isfinite(x)) return;
  const std::string what = std::isnan(x) ? "nan" : x > 0 ? "inf" : "-inf";
  meta_fail(path, key,
            (index < 0 ? std::string() : "element " + std::to_string(index) + " ") + "is " + what +
                ", not a finite " + meta_kind_name(kind) + " value");
}

int64_t checked_int(const std::string& path, const std::string& key, const MetaValue& v) {
  if (v.kind == Kind::u64 && v.u > static_cast<uint64_t>(INT64_MAX)) {
    meta_fail(path, key, "value " + std::to_string(v.u) + " does not fit in int64");
  }
  return v.i;
}

}  // namespace

int64_t ModelFile::get_int(const std::string& key) const {
  const MetaValue* v = find_meta(key);
  if (v == nullptr) meta_fail(path_, key, "is missing");
  if (!is_integer_kind(v->kind))
    meta_fail(path_, key, "has kind " + kind_desc(*v) + ", expected an integer");
  return checked_int(path_, key, *v);
}

int64_t ModelFile::get_int(const std::string& key, int64_t def) const {
  return find_meta(key) == nullptr ? def : get_int(key);
}

bool ModelFile::get_bool(const std::string& key) const {
  const MetaValue* v = find_meta(key);
  if (v == nullptr) meta_fail(path_, key, "is missing");
  if (v->kind != Kind::boolean)
    meta_fail(path_, key, "has kind " + kind_desc(*v) + ", expected bool");
  return v->i != 0;
}

double ModelFile::get_float(const std::string& key) const {
  const MetaValue* v = find_meta(key);
  if (v == nullptr) meta_fail(path_, key, "is missing");
  if (!is_float_kind(v->kind))
    meta_fail(path_, key, "has kind " + kind_desc(*v) + ", expected f32 or f64");
  check_finite(path_, key, v->kind, v->f, -1);
  return v->f;
}

double ModelFile::get_float(const std::string& key, double def) const {
  return find_meta(key) == nullptr ? def : get_float(key);
}

const std::string& ModelFile::get_string(const std::string& key) const {
  const MetaValue* v = find_meta(key);
  if (v == nullptr) meta_fail(path_, key, "is missing");
  if (v->kind != Kind::string)
    meta_fail(path_, key, "has kind " + kind_desc(*v) + ", expected string");
  return v->s;
}

std::vector<int64_t> ModelFile::get_int_array(const std::string& key) const {
  const MetaValue* v = find_meta(key);
  if (v == nullptr) meta_fail(path_, key, "is missing");
  if (v->kind != Kind::array || !is_integer_kind(v->elem)) {
    meta_fail(path_, key, "has kind " + kind_desc(*v) + ", expected an integer array");
  }
  if (v->elem == Kind::u64) {
    for (int64_t x : v->ints) {
      if (x < 0) {
        meta_fail(path_, key,
                  "has element " + std::to_string(static_cast<uint64_t>(x)) +
                      " that does not fit in int64");
      }
    }
  }
  return v->ints;
}

std::vector<double> ModelFile::get_float_array(const std::string& key) const {
  const MetaValue* v = find_meta(key);
  if (v == nullptr) meta_fail(path_, key, "is missing");
  if (v->kind != Kind::array || !is_float_kind(v->elem)) {
    meta_fail(path_, key, "has kind " + kind_desc(*v) + ", expected an f32 or f64 array");
  }
  for (size_t k = 0; k < v->floats.size(); ++k) {
    check_finite(path_, key, v->elem, v->floats[k], static_cast<int64_t>(k));
  }
  return v->floats;
}

const std::vector<std::string>& ModelFile::get_string_array(const std::string& key) const {
  const MetaValue* v = find_meta(key);
  if (v == nullptr) meta_fail(path_, key, "is missing");
  if (v->kind != Kind::array || v->elem != Kind::string) {
    meta_fail(path_, key, "has kind " + kind_desc(*v) + ", expected a string array");
  }
  return v->strings;
}

const TensorInfo* ModelFile::find_tensor(const std::string& name) const {
  auto it = index_.find(name);
  return it == index_.end() ? nullptr : &tensors_[it->second];
}

const TensorInfo& ModelFile::tensor(const std::string& name) const {
  const TensorInfo* t = find_tensor(name);
  if (t == nullptr) throw Error(path_ + ": tensor '" + name + "' is missing");
  return *t;
}

const TensorInfo& ModelFile::expect_tensor(const std::string& name, DType dtype,
                                           const std::vector<int64_t>& shape,
                                           const std::string& layout) const {
  const TensorInfo& t = tensor(name);
  const std::string where = path_ + ": tensor '" + name + "' ";
  if (t.dtype != dtype) {
    throw Error(where + "has dtype " + dtype_name(t.dtype) + ", expected " + dtype_name(dtype));
  }
  if (t.shape != shape) {
    throw Error(where + "has shape " + shape_str(t.shape) + ", expected " + shape_str(shape));
  }
  if (t.layout != layout) {
    throw Error(where + "has layout '" + t.layout + "', expected '" + layout + "'");
  }
  return t;
}

std::string ModelFile::tensor_problem(const TensorInfo& t) const {
  return tensor_check_problem(t, verify_tensor(t));
}

uint64_t ModelFile::tensor_bytes() const {
  uint64_t n = 0;
  for (const TensorInfo& t : tensors_) n += t.nbytes;
  return n;
}

}  // namespace dvr
