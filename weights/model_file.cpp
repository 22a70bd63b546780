// Reader of the model file (weights/FORMAT.md). The file is mapped read-only and parsed with
// bounded reads: every count and length is checked against the bytes that remain before anything
// is allocated for it, so a truncated or hostile file ends in a dvr::Error naming the problem.
#include "weights/model_file.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cinttypes>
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

  void need(uint64_t n, const char* field) const {
    if (n > remaining()) {
      fail("truncated: " + std::string(field) + (what_.empty() ? "" : " of " + what_) + " needs " +
           std::to_string(n) + " bytes at offset " + std::to_string(pos_) + ", the file has " +
           std::to_string(size_) + " bytes");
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
    const uint64_t len = read<uint64_t>(field);
    need(len, field);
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
      c.fail("truncated: metadata key '" + key + "' declares " + std::to_string(count) +
             " array elements but only " + std::to_string(c.remaining()) + " bytes remain");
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

std::unique_ptr<ModelFile> ModelFile::open_checked(const std::string& path,
                                                   const OpenOptions& opt) {
  Mapping m;
  m.fd_ = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (m.fd_ < 0) fail_file(path, std::string("cannot open: ") + std::strerror(errno));
  struct stat st;
  if (fstat(m.fd_, &st) != 0) fail_file(path, std::string("cannot stat: ") + std::strerror(errno));
  if (!S_ISREG(st.st_mode)) fail_file(path, "not a regular file");
  m.size_ = static_cast<uint64_t>(st.st_size);
  if (m.size_ > 0) {
    m.addr_ = mmap(nullptr, m.size_, PROT_READ, MAP_PRIVATE, m.fd_, 0);
    if (m.addr_ == MAP_FAILED) {
      m.addr_ = nullptr;
      fail_file(path, std::string("cannot map: ") + std::strerror(errno));
    }
  }
  const unsigned char* base = static_cast<const unsigned char*>(m.addr_);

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
    fail_file(path, "truncated: the header declares " + std::to_string(n_kv) +
                        " metadata entries, more than the file's " + std::to_string(m.size_) +
                        " bytes can hold");
  }
  if (n_tensors > c.remaining() / kMinTensorInfoBytes) {
    fail_file(path, "truncated: the header declares " + std::to_string(n_tensors) +
                        " tensors, more than the file's " + std::to_string(m.size_) +
                        " bytes can hold");
  }

  // Metadata.
  for (uint64_t k = 0; k < n_kv; ++k) {
    c.set_context("metadata entry #" + std::to_string(k));
    std::string key = c.read_string("key");
    if (key.empty()) fail_file(path, "metadata entry #" + std::to_string(k) + " has an empty key");
    c.set_context("metadata key '" + key + "'");
    const uint32_t type = c.read<uint32_t>("value type");
    MetaValue v = read_value(c, type, key);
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
  const uint64_t data_start = gguf::align_up(header_end, gguf::kAlignment);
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
  const MetaValue* fv = mf->find_meta(gguf::kKeyFormatVersion);
  if (fv == nullptr || fv->kind != Kind::u32) {
    fail_file(path, std::string("metadata key '") + gguf::kKeyFormatVersion + "' is " +
                        (fv ? "not a u32" : "missing"));
  }
  if (fv->u != gguf::kFormatVersion) {
    fail_file(path, "format version " + std::to_string(fv->u) +
                        " is not supported (this build reads " +
                        std::to_string(gguf::kFormatVersion) + ")");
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
    std::vector<uint32_t> computed(static_cast<size_t>(n));
#if defined(_OPENMP)
    const int threads = opt.threads > 0 ? opt.threads : omp_get_max_threads();
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads)
#endif
    for (int64_t k = 0; k < n; ++k) {
      const TensorInfo& ti = mf->tensors_[static_cast<size_t>(order[static_cast<size_t>(k)])];
      computed[static_cast<size_t>(order[static_cast<size_t>(k)])] =
          crc32(ti.data, static_cast<size_t>(ti.nbytes));
    }
    for (size_t t = 0; t < mf->tensors_.size(); ++t) {
      const TensorInfo& ti = mf->tensors_[t];
      if (computed[t] != ti.crc32) {
        fail_file(path, "tensor '" + ti.name + "' checksum mismatch (stored " + hex32(ti.crc32) +
                            ", computed " + hex32(computed[t]) + ")");
      }
    }
  }

  // The mapping now belongs to the ModelFile; the descriptor is no longer needed.
  mf->map_ = m.addr_;
  m.addr_ = nullptr;
  return mf;
}

ModelFile::~ModelFile() {
  if (map_ != nullptr) munmap(map_, size_);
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

uint64_t ModelFile::tensor_bytes() const {
  uint64_t n = 0;
  for (const TensorInfo& t : tensors_) n += t.nbytes;
  return n;
}

}  // namespace dvr
