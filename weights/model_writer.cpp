// Writer of the model file (weights/FORMAT.md). The header is built in memory (it is small) and
// sealed with its metadata checksum, then the header and every tensor's bytes are written to a
// temporary file in the destination's directory, which is synced and renamed over the destination.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>

#include "weights/gguf_layout.h"
#include "weights/model_file.h"

namespace dvr {
namespace {

using Kind = MetaValue::Kind;

bool is_printable_ascii(const std::string& s) {
  for (unsigned char ch : s) {
    if (ch < 0x21 || ch > 0x7e) return false;
  }
  return true;
}

bool is_layout_char(unsigned char ch) {
  return (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') || (ch >= '0' && ch <= '9') ||
         ch == '_' || ch == '.' || ch == '-';
}

void check_user_key(const std::string& key) {
  if (key.empty() || key.size() > gguf::kMaxKeyBytes || !is_printable_ascii(key)) {
    throw Error("metadata key '" + key + "' must be 1 to " + std::to_string(gguf::kMaxKeyBytes) +
                " bytes of printable ASCII without spaces");
  }
  if (key == gguf::kKeyArchitecture || key == gguf::kKeyAlignment || key.rfind("dvr.", 0) == 0) {
    throw Error("metadata key '" + key + "' is written by the format itself and cannot be set");
  }
}

class Buffer {
 public:
  template <class T>
  void put(T v) {
    unsigned char b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));
    bytes_.insert(bytes_.end(), b, b + sizeof(T));
  }
  void put_string(const std::string& s) {
    put<uint64_t>(s.size());
    bytes_.insert(bytes_.end(), s.begin(), s.end());
  }
  void put_key(const std::string& key, Kind kind) {
    put_string(key);
    put<uint32_t>(static_cast<uint32_t>(kind));
  }
  void put_value(const MetaValue& v) {
    switch (v.kind) {
      case Kind::u32:
        put<uint32_t>(static_cast<uint32_t>(v.u));
        break;
      case Kind::i64:
        put<int64_t>(v.i);
        break;
      case Kind::f32:
        put<float>(static_cast<float>(v.f));
        break;
      case Kind::f64:
        put<double>(v.f);
        break;
      case Kind::boolean:
        put<uint8_t>(v.i != 0 ? 1 : 0);
        break;
      case Kind::string:
        put_string(v.s);
        break;
      case Kind::array:
        put<uint32_t>(static_cast<uint32_t>(v.elem));
        if (v.elem == Kind::string) {
          put<uint64_t>(v.strings.size());
          for (const std::string& s : v.strings) put_string(s);
        } else if (v.elem == Kind::f32) {
          put<uint64_t>(v.floats.size());
          for (double f : v.floats) put<float>(static_cast<float>(f));
        } else if (v.elem == Kind::i64) {
          put<uint64_t>(v.ints.size());
          for (int64_t x : v.ints) put<int64_t>(x);
        } else {  // u32
          put<uint64_t>(v.ints.size());
          for (int64_t x : v.ints) put<uint32_t>(static_cast<uint32_t>(x));
        }
        break;
      default:
        throw Error("internal: metadata kind the writer does not produce");
    }
  }
  void pad_to(uint64_t alignment) {
    bytes_.resize(static_cast<size_t>(gguf::align_up(bytes_.size(), alignment)), 0);
  }
  size_t size() const { return bytes_.size(); }
  const std::vector<unsigned char>& bytes() const { return bytes_; }
  template <class T>
  void patch(size_t at, T v) {
    std::memcpy(bytes_.data() + at, &v, sizeof(T));
  }

 private:
  std::vector<unsigned char> bytes_;
};

MetaValue scalar(Kind kind) {
  MetaValue v;
  v.kind = kind;
  return v;
}

MetaValue int_array(Kind elem, std::vector<int64_t> values) {
  MetaValue v;
  v.kind = Kind::array;
  v.elem = elem;
  v.ints = std::move(values);
  return v;
}

void write_all(int fd, const void* data, size_t n, const std::string& path) {
  const unsigned char* p = static_cast<const unsigned char*>(data);
  while (n > 0) {
    const ssize_t w = ::write(fd, p, n);
    if (w < 0) {
      if (errno == EINTR) continue;
      throw Error(path + ": write failed: " + std::strerror(errno));
    }
    p += w;
    n -= static_cast<size_t>(w);
  }
}

// The temporary file: removed unless it was renamed into place.
class TempFile {
 public:
  explicit TempFile(const std::string& target) {
    static std::atomic<unsigned> counter{0};
    for (int attempt = 0; attempt < 100 && fd_ < 0; ++attempt) {
      path_ = target + ".tmp." + std::to_string(getpid()) + "." + std::to_string(counter++);
      fd_ = ::open(path_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
      if (fd_ < 0 && errno != EEXIST) break;
    }
    if (fd_ < 0) throw Error(target + ": cannot create a temporary file: " + std::strerror(errno));
  }
  ~TempFile() {
    if (fd_ >= 0) ::close(fd_);
    if (!committed_) ::unlink(path_.c_str());
  }
  int fd() const { return fd_; }
  void commit(const std::string& target) {
    if (::fsync(fd_) != 0) throw Error(target + ": fsync failed: " + std::strerror(errno));
    const int rc = ::close(fd_);
    fd_ = -1;
    if (rc != 0) throw Error(target + ": close failed: " + std::strerror(errno));
    if (::rename(path_.c_str(), target.c_str()) != 0) {
      throw Error(target +
                  ": cannot rename the temporary file into place: " + std::strerror(errno));
    }
    committed_ = true;
  }

 private:
  std::string path_;
  int fd_ = -1;
  bool committed_ = false;
};

}  // namespace

void ModelWriter::set_meta(const std::string& key, MetaValue v) {
  check_user_key(key);
  auto it = meta_index_.find(key);
  if (it != meta_index_.end()) {
    meta_[it->second].second = std::move(v);
    return;
  }
  meta_index_.emplace(key, meta_.size());
  meta_.emplace_back(key, std::move(v));
}

void ModelWriter::set_u32(const std::string& key, uint32_t v) {
  MetaValue m = scalar(Kind::u32);
  m.i = v;
  m.u = v;
  set_meta(key, std::move(m));
}

void ModelWriter::set_i64(const std::string& key, int64_t v) {
  MetaValue m = scalar(Kind::i64);
  m.i = v;
  m.u = static_cast<uint64_t>(v);
  set_meta(key, std::move(m));
}

void ModelWriter::set_f32(const std::string& key, float v) {
  MetaValue m = scalar(Kind::f32);
  m.f = v;
  set_meta(key, std::move(m));
}

void ModelWriter::set_f64(const std::string& key, double v) {
  MetaValue m = scalar(Kind::f64);
  m.f = v;
  set_meta(key, std::move(m));
}

void ModelWriter::set_bool(const std::string& key, bool v) {
  MetaValue m = scalar(Kind::boolean);
  m.i = v ? 1 : 0;
  m.u = m.i;
  set_meta(key, std::move(m));
}

void ModelWriter::set_string(const std::string& key, const std::string& v) {
  MetaValue m = scalar(Kind::string);
  m.s = v;
  set_meta(key, std::move(m));
}

void ModelWriter::set_i64_array(const std::string& key, const std::vector<int64_t>& v) {
  set_meta(key, int_array(Kind::i64, v));
}

void ModelWriter::set_f32_array(const std::string& key, const std::vector<float>& v) {
  MetaValue m = scalar(Kind::array);
  m.elem = Kind::f32;
  m.floats.assign(v.begin(), v.end());
  set_meta(key, std::move(m));
}

void ModelWriter::set_string_array(const std::string& key, const std::vector<std::string>& v) {
  MetaValue m = scalar(Kind::array);
  m.elem = Kind::string;
  m.strings = v;
  set_meta(key, std::move(m));
}

void ModelWriter::add_tensor(const std::string& name, DType dtype,
                             const std::vector<int64_t>& shape, const void* data, size_t nbytes,
                             const std::string& layout) {
  const unsigned char* p = static_cast<const unsigned char*>(data);
  if (nbytes > 0 && p == nullptr) throw Error("tensor '" + name + "': data is null");
  add_tensor(name, dtype, shape, std::vector<unsigned char>(p, p + nbytes), layout);
}

void ModelWriter::add_tensor(const std::string& name, DType dtype,
                             const std::vector<int64_t>& shape, std::vector<unsigned char>&& bytes,
                             const std::string& layout) {
  const std::string where = "tensor '" + name + "' ";
  if (name.empty() || name.size() > gguf::kMaxTensorNameBytes || !is_printable_ascii(name)) {
    throw Error(where + "name must be 1 to " + std::to_string(gguf::kMaxTensorNameBytes) +
                " bytes of printable ASCII without spaces");
  }
  if (tensor_index_.count(name) != 0) throw Error(where + "is already in the file");
  if (!gguf::is_known_dtype(static_cast<uint32_t>(dtype)))
    throw Error(where + "has an unknown dtype");
  bool layout_ok = !layout.empty() && layout.size() <= gguf::kMaxLayoutBytes;
  for (unsigned char ch : layout) layout_ok = layout_ok && is_layout_char(ch);
  if (!layout_ok) {
    throw Error(where + "layout '" + layout + "' must be 1 to " +
                std::to_string(gguf::kMaxLayoutBytes) + " characters of [A-Za-z0-9_.-]");
  }
  if (shape.size() > gguf::kMaxRank) {
    throw Error(where + "has rank " + std::to_string(shape.size()) + " (at most " +
                std::to_string(gguf::kMaxRank) + ")");
  }
  int64_t elements = 0;
  if (!gguf::shape_elements(shape, &elements)) {
    throw Error(where + "has a negative or overflowing shape");
  }
  const uint64_t esize = dtype_size(dtype);
  if (layout == gguf::kRowMajor) {
    uint64_t expect = 0;
    if (__builtin_mul_overflow(static_cast<uint64_t>(elements), esize, &expect) ||
        expect != bytes.size()) {
      throw Error(where + "has " + std::to_string(bytes.size()) + " bytes; a row_major " +
                  dtype_name(dtype) + " tensor of " + std::to_string(elements) +
                  " elements needs " + std::to_string(elements) + " x " + std::to_string(esize));
    }
  } else if (bytes.size() % esize != 0) {
    throw Error(where + "has " + std::to_string(bytes.size()) + " bytes, not a whole number of " +
                dtype_name(dtype) + " elements");
  }
  PendingTensor t;
  t.name = name;
  t.dtype = dtype;
  t.shape = shape;
  t.layout = layout;
  t.crc32 = crc32(bytes.data(), bytes.size());
  t.bytes = std::move(bytes);
  tensor_index_.emplace(name, tensors_.size());
  tensors_.push_back(std::move(t));
}

void ModelWriter::write(const std::string& path) const {
  std::vector<int64_t> dtypes, ranks, shapes, crcs;
  MetaValue layouts = scalar(Kind::array);
  layouts.elem = Kind::string;
  for (const PendingTensor& t : tensors_) {
    dtypes.push_back(static_cast<int64_t>(t.dtype));
    layouts.strings.push_back(t.layout);
    ranks.push_back(static_cast<int64_t>(t.shape.size()));
    shapes.insert(shapes.end(), t.shape.begin(), t.shape.end());
    crcs.push_back(t.crc32);
  }
  MetaValue arch = scalar(Kind::string);
  arch.s = gguf::kArchitecture;
  MetaValue align = scalar(Kind::u32);
  align.u = gguf::kAlignment;
  MetaValue version = scalar(Kind::u32);
  version.u = gguf::kFormatVersion;

  std::vector<std::pair<std::string, MetaValue>> kvs;
  kvs.emplace_back(gguf::kKeyArchitecture, std::move(arch));
  kvs.emplace_back(gguf::kKeyAlignment, std::move(align));
  kvs.emplace_back(gguf::kKeyFormatVersion, std::move(version));
  kvs.insert(kvs.end(), meta_.begin(), meta_.end());
  kvs.emplace_back(gguf::kKeyTensorDtype, int_array(Kind::u32, std::move(dtypes)));
  kvs.emplace_back(gguf::kKeyTensorLayout, std::move(layouts));
  kvs.emplace_back(gguf::kKeyTensorRank, int_array(Kind::u32, std::move(ranks)));
  kvs.emplace_back(gguf::kKeyTensorShape, int_array(Kind::i64, std::move(shapes)));
  kvs.emplace_back(gguf::kKeyTensorCrc32, int_array(Kind::u32, std::move(crcs)));
  kvs.emplace_back(gguf::kKeyMetadataCrc32, scalar(Kind::u32));  // sealed below

  Buffer h;
  h.put<uint32_t>(gguf::kMagic);
  h.put<uint32_t>(gguf::kVersion);
  h.put<uint64_t>(tensors_.size());
  h.put<uint64_t>(kvs.size());
  size_t seal_begin = 0, seal_value = 0;
  for (const auto& [key, value] : kvs) {
    seal_begin = h.size();
    h.put_key(key, value.kind);
    seal_value = h.size();
    h.put_value(value);
  }
  const size_t seal_end = h.size();  // the checksum entry is the last one
  uint64_t offset = 0;
  for (const PendingTensor& t : tensors_) {
    const gguf::GgufDecl decl = gguf::gguf_decl(t.dtype, t.layout, t.shape, t.bytes.size());
    h.put_string(t.name);
    h.put<uint32_t>(static_cast<uint32_t>(decl.dims.size()));
    for (uint64_t d : decl.dims) h.put<uint64_t>(d);
    h.put<uint32_t>(decl.type);
    h.put<uint64_t>(offset);
    offset = gguf::align_up(offset + t.bytes.size(), gguf::kAlignment);
  }
  h.pad_to(gguf::kAlignment);
  const unsigned char* hb = h.bytes().data();
  h.patch<uint32_t>(seal_value, crc32(hb + seal_end, h.size() - seal_end, crc32(hb, seal_begin)));

  TempFile tmp(path);
  write_all(tmp.fd(), h.bytes().data(), h.bytes().size(), path);
  static const unsigned char kZeros[gguf::kAlignment] = {};
  for (const PendingTensor& t : tensors_) {
    write_all(tmp.fd(), t.bytes.data(), t.bytes.size(), path);
    const size_t pad =
        static_cast<size_t>(gguf::align_up(t.bytes.size(), gguf::kAlignment) - t.bytes.size());
    write_all(tmp.fd(), kZeros, pad, path);
  }
  tmp.commit(path);
}

}  // namespace dvr
