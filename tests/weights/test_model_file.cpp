// The model file (weights/FORMAT.md): round trips, the GGUF directory as GGUF tools read it, and
// rejection of truncated, malformed and hostile files with a message naming the problem. The
// files are parsed here by an independent walker that follows only the GGUF specification, so
// the layout checks do not trust the code under test.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <stdlib.h>
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "weights/crc32_impl.h"
#include "weights/model_file.h"

namespace dvr {
namespace {

using Bytes = std::vector<unsigned char>;

// ---------------------------------------------------------------------------------------------
// Independent helpers.

uint32_t bitwise_crc32(const unsigned char* p, size_t n, uint32_t seed = 0) {
  uint32_t c = ~seed;
  for (size_t i = 0; i < n; ++i) {
    c ^= p[i];
    for (int b = 0; b < 8; ++b) c = (c & 1u) ? (c >> 1) ^ 0xEDB88320u : c >> 1;
  }
  return ~c;
}

Bytes read_bytes(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return Bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}

// The message of the dvr::Error `fn` throws, or "no error".
std::string msg(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const Error& e) {
    return std::string(e.what());
  }
  return std::string("no error");
}

void write_bytes(const std::string& path, const Bytes& b, size_t n) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f.write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(n));
}
void write_bytes(const std::string& path, const Bytes& b) { write_bytes(path, b, b.size()); }

template <class T>
T get(const Bytes& b, uint64_t pos) {
  T v;
  std::memcpy(&v, b.data() + pos, sizeof v);
  return v;
}
template <class T>
void put(Bytes& b, uint64_t pos, T v) {
  std::memcpy(b.data() + pos, &v, sizeof v);
}

uint64_t align64(uint64_t x) { return (x + 63) / 64 * 64; }

// Positions of every field of a GGUF v3 file.
struct KvAt {
  std::string key;
  uint64_t key_at = 0, type_at = 0, value_at = 0, end = 0;
  uint32_t type = 0;
  uint32_t elem = 0;  // arrays
  uint64_t count_at = 0, elems_at = 0, count = 0;
};
struct TensorAt {
  std::string name;
  uint64_t name_at = 0, ndims_at = 0, dims_at = 0, type_at = 0, offset_at = 0;
  std::vector<uint64_t> dims;
  uint32_t type = 0;
  uint64_t offset = 0;
};
struct Walk {
  uint64_t n_tensors = 0, n_kv = 0, header_end = 0;
  std::vector<KvAt> kvs;
  std::vector<TensorAt> tensors;
  const KvAt& kv(const std::string& key) const {
    for (const KvAt& k : kvs) {
      if (k.key == key) return k;
    }
    throw std::runtime_error("test walker: no key " + key);
  }
  const TensorAt& tensor(const std::string& name) const {
    for (const TensorAt& t : tensors) {
      if (t.name == name) return t;
    }
    throw std::runtime_error("test walker: no tensor " + name);
  }
};

uint64_t gguf_scalar_size(uint32_t type) {
  static const uint64_t sizes[] = {1, 1, 2, 2, 4, 4, 4, 1, 0, 0, 8, 8, 8};
  return sizes[type];
}

Walk walk(const Bytes& f) {
  Walk w;
  uint64_t p = 8;
  auto str = [&](uint64_t at) {
    const uint64_t n = get<uint64_t>(f, at);
    return std::string(reinterpret_cast<const char*>(f.data() + at + 8), n);
  };
  w.n_tensors = get<uint64_t>(f, p);
  w.n_kv = get<uint64_t>(f, p + 8);
  p += 16;
  for (uint64_t k = 0; k < w.n_kv; ++k) {
    KvAt kv;
    kv.key_at = p;
    kv.key = str(p);
    p += 8 + kv.key.size();
    kv.type_at = p;
    kv.type = get<uint32_t>(f, p);
    p += 4;
    kv.value_at = p;
    if (kv.type == 8) {
      p += 8 + get<uint64_t>(f, p);
    } else if (kv.type == 9) {
      kv.elem = get<uint32_t>(f, p);
      kv.count_at = p + 4;
      kv.count = get<uint64_t>(f, p + 4);
      p += 12;
      kv.elems_at = p;
      for (uint64_t e = 0; e < kv.count; ++e) {
        p += kv.elem == 8 ? 8 + get<uint64_t>(f, p) : gguf_scalar_size(kv.elem);
      }
    } else {
      p += gguf_scalar_size(kv.type);
    }
    kv.end = p;
    w.kvs.push_back(kv);
  }
  for (uint64_t t = 0; t < w.n_tensors; ++t) {
    TensorAt ti;
    ti.name_at = p;
    ti.name = str(p);
    p += 8 + ti.name.size();
    ti.ndims_at = p;
    const uint32_t nd = get<uint32_t>(f, p);
    p += 4;
    ti.dims_at = p;
    for (uint32_t d = 0; d < nd; ++d, p += 8) ti.dims.push_back(get<uint64_t>(f, p));
    ti.type_at = p;
    ti.type = get<uint32_t>(f, p);
    ti.offset_at = p + 4;
    ti.offset = get<uint64_t>(f, p + 4);
    p += 12;
    w.tensors.push_back(ti);
  }
  w.header_end = p;
  return w;
}

// Replaces header bytes [at, at + remove) with `insert` and re-pads the header to 64 bytes, keeping
// the data section as it is: for edits that change the header's length.
Bytes splice_header(const Bytes& f, uint64_t at, uint64_t remove, const Bytes& insert) {
  const Walk w = walk(f);
  const uint64_t data_start = align64(w.header_end);
  Bytes out(f.begin(), f.begin() + static_cast<std::ptrdiff_t>(at));
  out.insert(out.end(), insert.begin(), insert.end());
  out.insert(out.end(), f.begin() + static_cast<std::ptrdiff_t>(at + remove),
             f.begin() + static_cast<std::ptrdiff_t>(w.header_end));
  out.resize(align64(out.size()), 0);
  out.insert(out.end(), f.begin() + static_cast<std::ptrdiff_t>(data_start), f.end());
  return out;
}

// The metadata checksum as FORMAT.md defines it, computed here from the walk: the CRC-32 of the
// bytes before the dvr.metadata.crc32 entry and after it up to the data section.
uint32_t metadata_crc(const Bytes& f) {
  const Walk w = walk(f);
  const KvAt& seal = w.kv("dvr.metadata.crc32");
  const uint64_t data_start = align64(w.header_end);
  return bitwise_crc32(f.data() + seal.end, data_start - seal.end,
                       bitwise_crc32(f.data(), seal.key_at));
}

// Stores the metadata checksum of an edited header, so that a test of a check behind the checksum
// reaches that check instead of being stopped by the checksum.
Bytes resealed(Bytes f) {
  put<uint32_t>(f, walk(f).kv("dvr.metadata.crc32").value_at, metadata_crc(f));
  return f;
}

// ---------------------------------------------------------------------------------------------
// The reference content. tests/weights/model_file_cross.py builds the same content with the
// Python writer; keep the two in step.

std::vector<float> values_f32(size_t n) {
  std::vector<float> v(n);
  for (size_t i = 0; i < n; ++i)
    v[i] = static_cast<float>(static_cast<int>(i * 37 % 101) - 50) * 0.25f;
  return v;
}
std::vector<uint16_t> bits_f16(size_t n) {
  std::vector<uint16_t> v(n);
  for (size_t i = 0; i < n; ++i) v[i] = static_cast<uint16_t>((i * 7919 + 13) & 0x3bff);
  return v;
}
std::vector<int8_t> values_i8(size_t n) {
  std::vector<int8_t> v(n);
  for (size_t i = 0; i < n; ++i) v[i] = static_cast<int8_t>(static_cast<int>(i * 53 % 256) - 128);
  return v;
}
std::vector<int32_t> values_i32(size_t n) {
  std::vector<int32_t> v(n);
  for (size_t i = 0; i < n; ++i) v[i] = static_cast<int32_t>(i) * 100003 - 500000;
  return v;
}
Bytes values_u8(size_t n, unsigned mul, unsigned add, unsigned mod) {
  Bytes v(n);
  for (size_t i = 0; i < n; ++i) v[i] = static_cast<unsigned char>((i * mul + add) % mod);
  return v;
}
std::vector<float> values_packed(size_t n) {
  std::vector<float> v(n);
  for (size_t i = 0; i < n; ++i) v[i] = static_cast<float>(i) * 0.5f;
  return v;
}
std::vector<float> values_rank5(size_t n) {
  std::vector<float> v(n);
  for (size_t i = 0; i < n; ++i) v[i] = static_cast<float>(i) - 6.0f;
  return v;
}

struct RefTensor {
  std::string name;
  DType dtype;
  std::vector<int64_t> shape;
  std::string layout;
  Bytes bytes;
};

template <class T>
Bytes as_bytes(const std::vector<T>& v) {
  Bytes b(v.size() * sizeof(T));
  if (!b.empty()) std::memcpy(b.data(), v.data(), b.size());
  return b;
}

std::vector<RefTensor> reference_tensors() {
  return {
      {"t.f32", DType::f32, {3, 5}, "row_major", as_bytes(values_f32(15))},
      {"t.f16", DType::f16, {2, 3, 4}, "row_major", as_bytes(bits_f16(24))},
      {"t.i8", DType::i8, {17}, "row_major", as_bytes(values_i8(17))},
      {"t.i32", DType::i32, {2, 2, 2, 2}, "row_major", as_bytes(values_i32(16))},
      {"t.u8", DType::u8, {4, 9}, "row_major", values_u8(36, 31, 7, 256)},
      {"t.empty", DType::f32, {0, 4}, "row_major", {}},
      {"t.scalar", DType::f32, {}, "row_major", as_bytes(std::vector<float>{42.0f})},
      {"t.rank5", DType::f32, {1, 2, 1, 2, 3}, "row_major", as_bytes(values_rank5(12))},
      {"t.packed", DType::f32, {3, 5}, "gemm_f32_panel16", as_bytes(values_packed(48))},
      {"t.q8", DType::u8, {4, 32}, "q8_0_x4", values_u8(136, 13, 0, 251)},
  };
}

void build_reference(ModelWriter& w) {
  w.set_string("general.name", "cross-test model");
  w.set_u32("diffvla_pp.test.u32", 4000000000u);
  w.set_i64("diffvla_pp.test.i64", -1234567890123);
  w.set_f32("diffvla_pp.test.f32", 0.15625f);
  w.set_f64("diffvla_pp.test.f64", 1e-5);
  w.set_bool("diffvla_pp.test.flag", true);
  w.set_i64_array("diffvla_pp.test.i64s", {-1, 0, 1, int64_t{1} << 40});
  w.set_f32_array("diffvla_pp.test.f32s", {0.5f, -1.25f, 3.0f});
  w.set_string_array("diffvla_pp.test.names", {"CAM_F0", "CAM_L0", ""});
  w.set_i64_array("diffvla_pp.test.empty", {});
  w.set_u32("diffvla_pp.test.u32", 7);  // replaces the value, keeps the place
  for (const RefTensor& t : reference_tensors()) {
    w.add_tensor(t.name, t.dtype, t.shape, t.bytes.data(), t.bytes.size(), t.layout);
  }
}

void check_reference(const ModelFile& mf) {
  EXPECT_EQ(mf.gguf_version(), 3u);
  EXPECT_EQ(mf.get_string("general.architecture"), "diffvla_pp");
  EXPECT_EQ(mf.get_int("general.alignment"), 64);
  EXPECT_EQ(mf.get_int("dvr.format_version"), 2);
  EXPECT_EQ(mf.get_string("general.name"), "cross-test model");
  EXPECT_EQ(mf.get_int("diffvla_pp.test.u32"), 7);
  EXPECT_EQ(mf.find_meta("diffvla_pp.test.u32")->kind, MetaValue::Kind::u32);
  EXPECT_EQ(mf.get_int("diffvla_pp.test.i64"), -1234567890123);
  EXPECT_EQ(mf.find_meta("diffvla_pp.test.i64")->kind, MetaValue::Kind::i64);
  EXPECT_EQ(mf.get_float("diffvla_pp.test.f32"), 0.15625);
  EXPECT_EQ(mf.find_meta("diffvla_pp.test.f32")->kind, MetaValue::Kind::f32);
  EXPECT_EQ(mf.get_float("diffvla_pp.test.f64"), 1e-5);
  EXPECT_EQ(mf.find_meta("diffvla_pp.test.f64")->kind, MetaValue::Kind::f64);
  EXPECT_TRUE(mf.get_bool("diffvla_pp.test.flag"));
  EXPECT_EQ(mf.get_int_array("diffvla_pp.test.i64s"),
            (std::vector<int64_t>{-1, 0, 1, int64_t{1} << 40}));
  EXPECT_EQ(mf.get_float_array("diffvla_pp.test.f32s"), (std::vector<double>{0.5, -1.25, 3.0}));
  EXPECT_EQ(mf.get_string_array("diffvla_pp.test.names"),
            (std::vector<std::string>{"CAM_F0", "CAM_L0", ""}));
  EXPECT_TRUE(mf.get_int_array("diffvla_pp.test.empty").empty());

  const std::vector<RefTensor> ref = reference_tensors();
  ASSERT_EQ(mf.tensors().size(), ref.size());
  uint64_t total = 0;
  for (size_t k = 0; k < ref.size(); ++k) {
    const TensorInfo& t = mf.tensors()[k];
    SCOPED_TRACE(ref[k].name);
    EXPECT_EQ(t.name, ref[k].name);
    EXPECT_EQ(t.dtype, ref[k].dtype);
    EXPECT_EQ(t.shape, ref[k].shape);
    EXPECT_EQ(t.layout, ref[k].layout);
    ASSERT_EQ(t.nbytes, ref[k].bytes.size());
    EXPECT_EQ(t.crc32, bitwise_crc32(ref[k].bytes.data(), ref[k].bytes.size()));
    EXPECT_EQ(t.offset % 64, 0u);
    EXPECT_EQ(reinterpret_cast<uintptr_t>(t.data) % 64, 0u);
    if (t.nbytes > 0) {
      EXPECT_EQ(std::memcmp(t.data, ref[k].bytes.data(), t.nbytes), 0);
    }
    total += t.nbytes;
  }
  EXPECT_EQ(mf.tensor_bytes(), total);
}

// ---------------------------------------------------------------------------------------------

class ModelFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string tmpl = ::testing::TempDir() + "dvr_model_file_XXXXXX";
    ASSERT_NE(mkdtemp(tmpl.data()), nullptr);
    dir_ = tmpl;
    valid_path_ = dir_ + "/valid.dvr";
    ModelWriter w;
    build_reference(w);
    w.write(valid_path_);
    valid_ = read_bytes(valid_path_);
    walk_ = walk(valid_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  // Writes `f` and returns the message open() throws; fails the test when it opens.
  std::string open_error(const Bytes& f, const OpenOptions& opt = {}) {
    const std::string path = dir_ + "/bad.dvr";
    write_bytes(path, f);
    try {
      ModelFile::open(path, opt);
    } catch (const Error& e) {
      const std::string msg = e.what();
      EXPECT_EQ(msg.rfind(path + ": ", 0), 0u) << "message does not name the file: " << msg;
      return msg;
    }
    ADD_FAILURE() << "a malformed file opened";
    return "";
  }

  std::string dir_, valid_path_;
  Bytes valid_;
  Walk walk_;
};

#define EXPECT_MSG(msg, part) EXPECT_NE((msg).find(part), std::string::npos) << (msg)

TEST(Crc32, MatchesTheStandardCheckValue) {
  // The CRC-32 (zlib, ISO-HDLC) check value of "123456789" from the CRC catalogue.
  EXPECT_EQ(crc32("123456789", 9), 0xCBF43926u);
  EXPECT_EQ(crc32(nullptr, 0), 0u);
}

// Every implementation this machine runs (the hardware path crc32() picks and the portable one).
std::vector<std::pair<const char*, uint32_t (*)(const void*, size_t, uint32_t)>> crc32_variants() {
  std::vector<std::pair<const char*, uint32_t (*)(const void*, size_t, uint32_t)>> v = {
      {"crc32", [](const void* d, size_t n, uint32_t c) { return crc32(d, n, c); }},
      {"slicing16", crc32_impl::slicing16}};
#if defined(__x86_64__)
  if (crc32_impl::pclmul_available()) v.emplace_back("pclmul", crc32_impl::pclmul);
#elif defined(__aarch64__)
  if (crc32_impl::armv8_crc_available()) v.emplace_back("armv8_crc", crc32_impl::armv8_crc);
#endif
  return v;
}

TEST(Crc32, EveryImplementationMatchesBitwiseReferenceAtEveryLengthAndAlignment) {
  std::mt19937 rng(7);
  Bytes buf(1200);
  for (auto& b : buf) b = static_cast<unsigned char>(rng());
  for (const auto& [name, fn] : crc32_variants()) {
    for (size_t start = 0; start < 16; ++start) {
      for (size_t n = 0; n + start <= buf.size(); n += (n < 200 ? 1 : 37)) {
        const uint32_t seed = static_cast<uint32_t>(n * 2654435761u);
        ASSERT_EQ(fn(buf.data() + start, n, seed), bitwise_crc32(buf.data() + start, n, seed))
            << name << " start " << start << " n " << n;
      }
    }
  }
}

TEST(Crc32, ContinuesAcrossSplits) {
  Bytes buf = values_u8(1000, 97, 5, 256);
  const uint32_t whole = bitwise_crc32(buf.data(), buf.size());
  for (size_t cut : {0, 1, 15, 16, 17, 500, 999, 1000}) {
    EXPECT_EQ(crc32(buf.data() + cut, buf.size() - cut, crc32(buf.data(), cut)), whole) << cut;
  }
}

TEST_F(ModelFileTest, RoundTripKeepsEveryMetadataKindAndDtype) {
  auto mf = ModelFile::open(valid_path_);
  check_reference(*mf);
  EXPECT_EQ(mf->file_size(), valid_.size());
  EXPECT_EQ(mf->path(), valid_path_);
}

TEST_F(ModelFileTest, ExpectTensorNamesTheMismatch) {
  auto mf = ModelFile::open(valid_path_);
  EXPECT_EQ(mf->expect_tensor("t.f32", DType::f32, {3, 5}).nbytes, 60u);
  EXPECT_EQ(mf->expect_tensor("t.q8", DType::u8, {4, 32}, "q8_0_x4").nbytes, 136u);
  const std::string d = msg([&] { mf->expect_tensor("t.f32", DType::f16, {3, 5}); });
  EXPECT_MSG(d, "tensor 't.f32' has dtype f32, expected f16");
  const std::string s = msg([&] { mf->expect_tensor("t.f32", DType::f32, {5, 3}); });
  EXPECT_MSG(s, "tensor 't.f32' has shape [3, 5], expected [5, 3]");
  const std::string l = msg([&] { mf->expect_tensor("t.packed", DType::f32, {3, 5}); });
  EXPECT_MSG(l, "tensor 't.packed' has layout 'gemm_f32_panel16', expected 'row_major'");
  const std::string m = msg([&] { mf->expect_tensor("t.nope", DType::f32, {1}); });
  EXPECT_MSG(m, "tensor 't.nope' is missing");
  EXPECT_EQ(mf->find_tensor("t.nope"), nullptr);
}

TEST_F(ModelFileTest, GettersNameMissingKeysAndWrongKinds) {
  auto mf = ModelFile::open(valid_path_);
  EXPECT_MSG(msg([&] { mf->get_int("diffvla_pp.nope"); }),
             "metadata key 'diffvla_pp.nope' is missing");
  EXPECT_MSG(msg([&] { mf->get_int("general.name"); }),
             "metadata key 'general.name' has kind string, expected an integer");
  EXPECT_MSG(msg([&] { mf->get_float("diffvla_pp.test.u32"); }),
             "has kind u32, expected f32 or f64");
  EXPECT_MSG(msg([&] { mf->get_string("diffvla_pp.test.i64s"); }),
             "has kind array of i64, expected string");
  EXPECT_MSG(msg([&] { mf->get_float_array("diffvla_pp.test.i64s"); }),
             "expected an f32 or f64 array");
  EXPECT_MSG(msg([&] { mf->get_bool("diffvla_pp.test.u32"); }), "expected bool");
  EXPECT_EQ(mf->get_int("diffvla_pp.nope", -3), -3);
  EXPECT_EQ(mf->get_float("diffvla_pp.nope", 2.5), 2.5);
  EXPECT_EQ(mf->get_int("diffvla_pp.test.u32", -3), 7);
  EXPECT_EQ(mf->get_int("diffvla_pp.test.flag"), 1);
}

TEST_F(ModelFileTest, U64AboveInt64RangeIsReportedNotWrapped) {
  // Turn the i64 metadata value into a u64 holding 2^63 + 5.
  Bytes f = valid_;
  const KvAt& kv = walk_.kv("diffvla_pp.test.i64");
  put<uint32_t>(f, kv.type_at, 10);
  put<uint64_t>(f, kv.value_at, (uint64_t{1} << 63) + 5);
  write_bytes(dir_ + "/u64.dvr", resealed(f));
  auto mf = ModelFile::open(dir_ + "/u64.dvr");
  EXPECT_EQ(mf->find_meta("diffvla_pp.test.i64")->u, (uint64_t{1} << 63) + 5);
  try {
    mf->get_int("diffvla_pp.test.i64");
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_MSG(std::string(e.what()), "does not fit in int64");
  }
}

TEST_F(ModelFileTest, DirectoryIsWhatGgufToolsExpect) {
  // Read with nothing but the GGUF specification and ggml's loader rules.
  const Bytes& f = valid_;
  EXPECT_EQ(std::memcmp(f.data(), "GGUF", 4), 0);
  EXPECT_EQ(get<uint32_t>(f, 4), 3u);
  const KvAt& align = walk_.kv("general.alignment");
  EXPECT_EQ(align.type, 4u);  // u32, as GGUF readers require
  EXPECT_EQ(get<uint32_t>(f, align.value_at), 64u);
  const KvAt& arch = walk_.kv("general.architecture");
  EXPECT_EQ(arch.type, 8u);
  EXPECT_EQ(std::string(reinterpret_cast<const char*>(f.data() + arch.value_at + 8),
                        get<uint64_t>(f, arch.value_at)),
            "diffvla_pp");
  const uint64_t data_start = align64(walk_.header_end);
  for (uint64_t p = walk_.header_end; p < data_start; ++p) EXPECT_EQ(f[p], 0) << p;

  // ggml: offsets are the running sum of the 64-byte padded sizes, in directory order.
  const std::vector<RefTensor> ref = reference_tensors();
  ASSERT_EQ(walk_.tensors.size(), ref.size());
  uint64_t expect_offset = 0;
  for (size_t k = 0; k < ref.size(); ++k) {
    const TensorAt& t = walk_.tensors[k];
    SCOPED_TRACE(t.name);
    EXPECT_EQ(t.offset, expect_offset);
    bool plain =
        ref[k].layout == "row_major" && ref[k].dtype != DType::u8 && ref[k].shape.size() <= 4;
    for (int64_t d : ref[k].shape) plain = plain && d > 0;
    std::vector<uint64_t> dims;
    uint32_t type = 24;
    if (plain) {
      type = static_cast<uint32_t>(ref[k].dtype);
      for (auto it = ref[k].shape.rbegin(); it != ref[k].shape.rend(); ++it) dims.push_back(*it);
      if (dims.empty()) dims.push_back(1);
    } else {
      dims.push_back(ref[k].bytes.size());
    }
    EXPECT_EQ(t.type, type);
    EXPECT_EQ(t.dims, dims);
    uint64_t elems = 1;
    for (size_t d = 0; d < t.dims.size(); ++d) {
      if (d > 0) {
        EXPECT_GT(t.dims[d], 0u) << "ggml divides by every dimension but the first";
      }
      elems *= t.dims[d];
    }
    const uint64_t type_size = t.type == 0 || t.type == 26 ? 4 : t.type == 1 ? 2 : 1;
    ASSERT_EQ(elems * type_size, ref[k].bytes.size());
    if (!ref[k].bytes.empty()) {
      EXPECT_EQ(
          std::memcmp(f.data() + data_start + t.offset, ref[k].bytes.data(), ref[k].bytes.size()),
          0);
    }
    expect_offset = align64(t.offset + ref[k].bytes.size());
  }
  EXPECT_EQ(f.size(), data_start + expect_offset);
}

TEST_F(ModelFileTest, WriterIsDeterministicAndReplacesAtomically) {
  ModelWriter w;
  build_reference(w);
  const std::string path = dir_ + "/again.dvr";
  write_bytes(path, Bytes{'o', 'l', 'd'});
  w.write(path);
  EXPECT_EQ(read_bytes(path), valid_);
  size_t entries = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir_)) {
    (void)e;
    ++entries;
  }
  EXPECT_EQ(entries, 2u) << "a temporary file was left behind";
  try {
    w.write(dir_ + "/no/such/dir/x.dvr");
    ADD_FAILURE() << "writing into a missing directory succeeded";
  } catch (const Error& e) {
    EXPECT_MSG(std::string(e.what()), "x.dvr");
  }
}

TEST(ModelWriter, RefusesWhatTheFormatCannotStore) {
  ModelWriter w;
  const float f[4] = {};
  EXPECT_MSG(msg([&] { w.add_tensor("a", DType::f32, {2, 3}, f, 16); }), "needs 6 x 4");
  EXPECT_MSG(msg([&] { w.add_tensor("a", DType::f32, {2}, f, 6, "panel"); }),
             "not a whole number of f32 elements");
  w.add_tensor("a", DType::f32, {4}, f, 16);
  EXPECT_MSG(msg([&] { w.add_tensor("a", DType::f32, {4}, f, 16); }), "tensor 'a' is already");
  EXPECT_MSG(msg([&] { w.add_tensor(std::string(64, 'n'), DType::f32, {4}, f, 16); }), "1 to 63");
  EXPECT_MSG(msg([&] { w.add_tensor("b", DType::f32, {4}, f, 16, "bad layout"); }), "layout");
  EXPECT_MSG(msg([&] { w.add_tensor("b", DType::f32, {-1}, f, 0); }), "negative");
  EXPECT_MSG(msg([&] { w.set_u32("general.alignment", 32); }), "written by the format");
  EXPECT_MSG(msg([&] { w.set_string("dvr.tensor.layout", "x"); }), "written by the format");
  EXPECT_MSG(msg([&] { w.set_u32("has space", 1); }), "printable ASCII");
}

TEST(ModelFile, OpenNamesAMissingFile) {
  try {
    ModelFile::open("/nonexistent/model.dvr");
    ADD_FAILURE() << "opened";
  } catch (const Error& e) {
    EXPECT_MSG(std::string(e.what()), "/nonexistent/model.dvr: cannot open");
  }
}

TEST_F(ModelFileTest, RejectsTruncationAtEveryByte) {
  // Cut the file one byte shorter each time, from size - 1 down to empty. A cut inside a string
  // leaves a length the file cannot hold, which the reader cannot tell from a corrupt length.
  const std::string path = dir_ + "/cut.dvr";
  write_bytes(path, valid_);
  for (size_t n = valid_.size(); n-- > 0;) {
    ASSERT_EQ(truncate(path.c_str(), static_cast<off_t>(n)), 0);
    try {
      ModelFile::open(path);
      ADD_FAILURE() << "a file cut to " << n << " of " << valid_.size() << " bytes opened";
    } catch (const Error& e) {
      const std::string m = e.what();
      ASSERT_TRUE(m.rfind(path + ": truncated", 0) == 0 ||
                  m.rfind(path + ": corrupt or truncated", 0) == 0)
          << "cut at " << n << ": " << m;
    }
  }
}

TEST_F(ModelFileTest, RejectsBadMagic) {
  Bytes f = valid_;
  f[0] = 'X';
  EXPECT_MSG(open_error(f), "not a GGUF file (magic 'XGUF', expected 'GGUF')");
}

TEST_F(ModelFileTest, RejectsUnknownGgufVersion) {
  Bytes f = valid_;
  put<uint32_t>(f, 4, 2);
  EXPECT_MSG(open_error(f), "unsupported GGUF version 2");
}

TEST_F(ModelFileTest, RejectsUnknownValueTypes) {
  Bytes f = valid_;
  put<uint32_t>(f, walk_.kv("diffvla_pp.test.u32").type_at, 13);
  EXPECT_MSG(open_error(f), "unknown metadata value type 13 for key 'diffvla_pp.test.u32'");
  f = valid_;
  put<uint32_t>(f, walk_.kv("diffvla_pp.test.i64s").value_at, 99);
  EXPECT_MSG(open_error(f),
             "unknown metadata array element type 99 for key 'diffvla_pp.test.i64s'");
  f = valid_;
  put<uint32_t>(f, walk_.kv("diffvla_pp.test.i64s").value_at, 9);
  EXPECT_MSG(open_error(f), "'diffvla_pp.test.i64s' is an array of arrays");
}

TEST_F(ModelFileTest, RejectsInvalidBoolean) {
  Bytes f = valid_;
  f[walk_.kv("diffvla_pp.test.flag").value_at] = 2;
  EXPECT_MSG(open_error(f), "invalid boolean value 2 in metadata key 'diffvla_pp.test.flag'");
}

TEST_F(ModelFileTest, RejectsStringLengthsPastTheEndAsCorruptOrTruncated) {
  // A length the rest of the file cannot hold: the message gives the field, its value, its
  // offset and the file's size.
  const std::string size = std::to_string(valid_.size());
  Bytes f = valid_;
  const uint64_t name_at = walk_.kv("general.name").value_at;
  put<uint64_t>(f, name_at, valid_.size());
  EXPECT_MSG(open_error(f), "corrupt or truncated: string value of metadata key 'general.name' "
                            "declares " + size + " bytes (length at offset " +
                                std::to_string(name_at) + "), more than the " +
                                std::to_string(valid_.size() - name_at - 8) +
                                " bytes left of the file's " + size);
  f = valid_;
  const uint64_t t_at = walk_.tensor("t.i8").name_at;
  put<uint64_t>(f, t_at, 1u << 20);
  EXPECT_MSG(open_error(f), "corrupt or truncated: name of tensor info #2 declares 1048576 bytes "
                            "(length at offset " + std::to_string(t_at) + ")");
  EXPECT_MSG(open_error(f), "of the file's " + size);
}

TEST_F(ModelFileTest, RejectsHostileCountsWithoutAllocating) {
  const uint64_t huge = uint64_t{1} << 60;
  Bytes f = valid_;
  put<uint64_t>(f, 8, huge);
  EXPECT_MSG(open_error(f), "declares 1152921504606846976 tensors");
  f = valid_;
  put<uint64_t>(f, 16, huge);
  EXPECT_MSG(open_error(f), "declares 1152921504606846976 metadata entries");
  f = valid_;
  put<uint64_t>(f, walk_.kv("diffvla_pp.test.names").count_at, huge);
  EXPECT_MSG(open_error(f), "'diffvla_pp.test.names' declares 1152921504606846976 array elements");
  f = valid_;
  put<uint64_t>(f, walk_.kv("diffvla_pp.test.i64s").count_at, ~uint64_t{0});
  EXPECT_MSG(open_error(f), "array elements");
  // Within the format's limits but more than the file holds.
  f = valid_;
  put<uint64_t>(f, 8, 1000);
  EXPECT_MSG(open_error(f), "corrupt or truncated: the header declares 1000 tensors (count at "
                            "offset 8), more than the file's " +
                                std::to_string(valid_.size()) + " bytes can hold");
  f = valid_;
  const uint64_t count_at = walk_.kv("diffvla_pp.test.names").count_at;
  put<uint64_t>(f, count_at, 1000000);
  EXPECT_MSG(open_error(f), "corrupt or truncated: metadata key 'diffvla_pp.test.names' declares "
                            "1000000 array elements (count at offset " +
                                std::to_string(count_at) + ", at least 8 bytes each)");
  f = valid_;
  put<uint64_t>(f, walk_.kvs[0].key_at, huge);
  EXPECT_MSG(open_error(f), "corrupt or truncated: key of metadata entry #0 declares " +
                                std::to_string(huge) + " bytes (length at offset 24)");
}

TEST_F(ModelFileTest, RejectsDuplicateKeysAndTensorNames) {
  Bytes f = valid_;
  const KvAt& a = walk_.kv("diffvla_pp.test.u32");
  const KvAt& b = walk_.kv("diffvla_pp.test.i64");
  ASSERT_EQ(a.key.size(), b.key.size());
  std::memcpy(f.data() + b.key_at + 8, a.key.data(), a.key.size());
  EXPECT_MSG(open_error(f), "duplicate metadata key 'diffvla_pp.test.u32'");
  f = valid_;
  const TensorAt& t0 = walk_.tensor("t.f32");
  const TensorAt& t1 = walk_.tensor("t.f16");
  ASSERT_EQ(t0.name.size(), t1.name.size());
  std::memcpy(f.data() + t1.name_at + 8, t0.name.data(), t0.name.size());
  EXPECT_MSG(open_error(f), "duplicate tensor name 't.f32'");
}

TEST_F(ModelFileTest, RejectsDimensionCountsOutsideGgufLimits) {
  Bytes f = valid_;
  put<uint32_t>(f, walk_.tensor("t.f32").ndims_at, 0);
  EXPECT_MSG(open_error(f), "tensor 't.f32' has n_dims 0 (GGUF allows 1 to 4)");
  f = valid_;
  put<uint32_t>(f, walk_.tensor("t.f32").ndims_at, 5);
  EXPECT_MSG(open_error(f), "tensor 't.f32' has n_dims 5");
}

TEST_F(ModelFileTest, RejectsOverflowingDimensions) {
  Bytes f = valid_;
  const TensorAt& t = walk_.tensor("t.f32");
  put<uint64_t>(f, t.dims_at, uint64_t{1} << 40);
  put<uint64_t>(f, t.dims_at + 8, uint64_t{1} << 40);
  EXPECT_MSG(open_error(f), "tensor 't.f32' dimensions overflow");
  f = valid_;
  put<uint64_t>(f, t.dims_at, ~uint64_t{0});
  EXPECT_MSG(open_error(f), "tensor 't.f32' dimensions overflow");
}

TEST_F(ModelFileTest, RejectsUnknownGgmlType) {
  Bytes f = valid_;
  put<uint32_t>(f, walk_.tensor("t.i32").type_at, 2);  // Q4_0: not used by this format
  EXPECT_MSG(open_error(f), "tensor 't.i32' has unsupported ggml type 2");
}

TEST_F(ModelFileTest, RequiresAlignment64) {
  Bytes f = valid_;
  put<uint32_t>(f, walk_.kv("general.alignment").value_at, 32);
  EXPECT_MSG(open_error(resealed(f)),
             "metadata key 'general.alignment' is 32 (this format requires 64)");
  f = valid_;
  f[walk_.kv("general.alignment").key_at + 8 + 16] = 'X';  // general.alignmenX
  EXPECT_MSG(open_error(resealed(f)), "metadata key 'general.alignment' is missing");
  f = valid_;
  put<uint32_t>(f, walk_.kv("general.alignment").type_at, 5);  // i32
  EXPECT_MSG(open_error(resealed(f)), "'general.alignment' has kind i32, expected u32");
}

TEST_F(ModelFileTest, RejectsMisalignedOverlappingAndMisplacedTensors) {
  Bytes f = valid_;
  const TensorAt& t = walk_.tensor("t.i8");
  put<uint64_t>(f, t.offset_at, t.offset + 8);
  EXPECT_MSG(open_error(resealed(f)),
             "tensor 't.i8' offset " + std::to_string(t.offset + 8) + " is not a multiple of 64");
  f = valid_;
  put<uint64_t>(f, t.offset_at, walk_.tensor("t.f16").offset);
  EXPECT_MSG(open_error(resealed(f)), "tensor 't.i8' at offset " +
                                          std::to_string(walk_.tensor("t.f16").offset) +
                                          " overlaps tensor 't.f16'");
  f = valid_;
  put<uint64_t>(f, t.offset_at, t.offset + 64);
  EXPECT_MSG(open_error(resealed(f)), "tensor 't.i8' offset " + std::to_string(t.offset + 64) +
                                          ", expected " + std::to_string(t.offset));
}

TEST_F(ModelFileTest, RejectsTensorRunningPastTheEnd) {
  Bytes f = valid_;
  const TensorAt& last = walk_.tensors.back();
  ASSERT_EQ(last.name, "t.q8");
  put<uint64_t>(f, last.dims_at, last.dims[0] + 4096);
  EXPECT_MSG(open_error(resealed(f)), "truncated: tensor 't.q8' (4232 bytes at file offset");
}

TEST_F(ModelFileTest, RejectsTrailingBytes) {
  Bytes f = valid_;
  f.resize(f.size() + 64, 0);
  EXPECT_MSG(open_error(f), "64 unexpected bytes after the data section");
}

TEST_F(ModelFileTest, RejectsWrongArchitectureAndFormatVersion) {
  Bytes f = valid_;
  f[walk_.kv("general.architecture").value_at + 8] = 'x';
  EXPECT_MSG(open_error(resealed(f)), "architecture is 'xiffvla_pp', expected 'diffvla_pp'");
  f = valid_;
  put<uint32_t>(f, walk_.kv("dvr.format_version").value_at, 3);
  EXPECT_MSG(open_error(resealed(f)), "format version 3 is not supported (this build reads 2)");
}

TEST_F(ModelFileTest, RejectsMissingOrInconsistentProjectArrays) {
  Bytes f = valid_;
  f[walk_.kv("dvr.tensor.rank").key_at + 8 + 14] = 'X';  // dvr.tensor.ranX
  EXPECT_MSG(open_error(resealed(f)), "metadata key 'dvr.tensor.rank' is missing");

  // One CRC fewer than there are tensors: drop the array's last element.
  const KvAt& crc = walk_.kv("dvr.tensor.crc32");
  const uint64_t fewer = crc.count - 1;
  f = splice_header(valid_, crc.end - 4, 4, {});
  put<uint64_t>(f, crc.count_at, fewer);
  EXPECT_MSG(open_error(resealed(f)),
             "metadata key 'dvr.tensor.crc32' has 9 entries, the file has 10 tensors");

  // The layout array replaced by an array of u32 of the right length.
  const KvAt& layout = walk_.kv("dvr.tensor.layout");
  Bytes u32_array(12 + 4 * layout.count, 0);
  put<uint32_t>(u32_array, 0, 4);
  put<uint64_t>(u32_array, 4, layout.count);
  f = splice_header(valid_, layout.value_at, layout.end - layout.value_at, u32_array);
  EXPECT_MSG(open_error(resealed(f)),
             "'dvr.tensor.layout' has kind array of u32, expected array of string");

  f = valid_;
  const KvAt& rank = walk_.kv("dvr.tensor.rank");
  put<uint32_t>(f, rank.elems_at, 3);  // t.f32 claims rank 3: the shape array is one short
  EXPECT_MSG(open_error(resealed(f)),
             "'dvr.tensor.shape' has 23 entries, the ranks in 'dvr.tensor.rank' add up to 24");

  f = valid_;
  put<uint32_t>(f, walk_.kv("dvr.tensor.dtype").elems_at, 7);
  EXPECT_MSG(open_error(resealed(f)), "tensor 't.f32' has unknown dtype 7");
}

TEST_F(ModelFileTest, RejectsLogicalShapeInconsistentWithBytes) {
  Bytes f = valid_;
  put<int64_t>(f, walk_.kv("dvr.tensor.shape").elems_at, 4);  // t.f32 becomes [4, 5]
  EXPECT_MSG(open_error(resealed(f)),
             "tensor 't.f32' logical shape [4, 5] of f32 needs 20 x 4 bytes, the tensor has 60");
  f = valid_;
  put<uint32_t>(f, walk_.kv("dvr.tensor.dtype").elems_at, 26);  // same size, other ggml type
  EXPECT_MSG(open_error(resealed(f)),
             "tensor 't.f32' GGUF declaration (ggml type 0, 2 dims) disagrees");
}

TEST_F(ModelFileTest, ChecksumMismatchNamesTheTensor) {
  Bytes f = valid_;
  const TensorAt& t = walk_.tensor("t.i32");
  const uint64_t at = align64(walk_.header_end) + t.offset + 5;
  const RefTensor ref = reference_tensors()[3];
  ASSERT_EQ(ref.name, "t.i32");
  Bytes changed = ref.bytes;
  changed[5] ^= 0x10;
  f[at] ^= 0x10;
  char expect[128];
  std::snprintf(expect, sizeof expect,
                "tensor 't.i32' checksum mismatch (stored 0x%08x, computed 0x%08x)",
                bitwise_crc32(ref.bytes.data(), ref.bytes.size()),
                bitwise_crc32(changed.data(), changed.size()));
  EXPECT_MSG(open_error(f), expect);

  // The same file opens when checksums are not verified; tensor_problem() names the tensor.
  write_bytes(dir_ + "/flipped.dvr", f);
  OpenOptions no_verify;
  no_verify.verify_checksums = false;
  auto mf = ModelFile::open(dir_ + "/flipped.dvr", no_verify);
  EXPECT_EQ(mf->tensor_problem(mf->tensor("t.i32")), expect);
  EXPECT_EQ(mf->tensor_problem(mf->tensor("t.i8")), "");
}

TEST_F(ModelFileTest, RandomByteFlipsNeverCrash) {
#if defined(DVR_TEST_EMULATED)
  const int iterations = 300;
#else
  const int iterations = 3000;
#endif
  std::mt19937_64 rng(20240611);
  const std::string path = dir_ + "/fuzz.dvr";
  write_bytes(path, valid_);
  const int fd = ::open(path.c_str(), O_WRONLY);
  ASSERT_GE(fd, 0);
  int opened = 0;
  for (int it = 0; it < iterations; ++it) {
    // 1 to 3 flipped bits, mostly in the header where the structure is; undone after each try.
    std::vector<uint64_t> at;
    const int flips = 1 + static_cast<int>(rng() % 3);
    for (int k = 0; k < flips; ++k) {
      const uint64_t span = rng() % 5 == 0 ? valid_.size() : walk_.header_end;
      at.push_back(rng() % span);
      const unsigned char b = valid_[at.back()] ^ static_cast<unsigned char>(1u << (rng() % 8));
      ASSERT_EQ(pwrite(fd, &b, 1, static_cast<off_t>(at.back())), 1);
    }
    OpenOptions opt;
    opt.verify_checksums = it % 2 == 0;
    try {
      auto mf = ModelFile::open(path, opt);
      ++opened;
      // What opened must be readable in full.
      uint32_t sum = 0;
      for (const TensorInfo& t : mf->tensors()) sum += crc32(t.data, t.nbytes);
      (void)sum;
    } catch (const Error&) {
    } catch (const std::exception& e) {
      ADD_FAILURE() << "iteration " << it << ": not a dvr::Error: " << e.what();
    }
    for (uint64_t a : at) ASSERT_EQ(pwrite(fd, &valid_[a], 1, static_cast<off_t>(a)), 1);
  }
  ::close(fd);
  EXPECT_LT(opened, iterations);
}

// ---------------------------------------------------------------------------------------------
// The metadata checksum (FORMAT.md "Checksums").

std::string metadata_mismatch(uint32_t stored, uint32_t computed) {
  char buf[192];
  std::snprintf(buf, sizeof buf,
                "metadata checksum mismatch (stored 0x%08x, computed 0x%08x): the "
                "hyper-parameters or the tensor directory were changed after the file was written",
                stored, computed);
  return buf;
}

TEST_F(ModelFileTest, MetadataChecksumIsTheLastEntryAndCoversTheWholeHeader) {
  const KvAt& seal = walk_.kvs.back();
  EXPECT_EQ(seal.key, "dvr.metadata.crc32");
  EXPECT_EQ(seal.type, 4u);  // u32
  const uint32_t stored = get<uint32_t>(valid_, seal.value_at);
  EXPECT_EQ(stored, metadata_crc(valid_));
  auto mf = ModelFile::open(valid_path_);
  EXPECT_EQ(mf->metadata_crc32(), stored);
  EXPECT_EQ(mf->get_int("dvr.metadata.crc32"), static_cast<int64_t>(stored));
}

TEST_F(ModelFileTest, MetadataChecksumRefusesAOneByteEditOfEachPartOfTheHeader) {
  const uint32_t stored = get<uint32_t>(valid_, walk_.kv("dvr.metadata.crc32").value_at);
  const uint64_t data_start = align64(walk_.header_end);
  struct Edit {
    const char* what;
    uint64_t at;
  };
  const std::vector<Edit> edits = {
      {"a hyper-parameter value", walk_.kv("diffvla_pp.test.f32").value_at + 1},
      {"an f32 array element", walk_.kv("diffvla_pp.test.f32s").elems_at + 4},
      {"a key name", walk_.kv("diffvla_pp.test.names").key_at + 8 + 3},
      {"a string value", walk_.kv("general.name").value_at + 8},
      {"a tensor dimension", walk_.tensor("t.f32").dims_at},
      {"a tensor offset", walk_.tensor("t.i8").offset_at + 1},
      {"a dvr.tensor.crc32 entry", walk_.kv("dvr.tensor.crc32").elems_at + 4 * 3},
      {"a dvr.tensor.shape entry", walk_.kv("dvr.tensor.shape").elems_at},
      {"the padding before the data section", data_start - 1},
  };
  ASSERT_LT(walk_.header_end, data_start) << "the reference header needs padding for this test";
  for (const Edit& e : edits) {
    SCOPED_TRACE(e.what);
    Bytes f = valid_;
    f[e.at] ^= 0x01;
    const std::string expect = metadata_mismatch(stored, metadata_crc(f));
    EXPECT_MSG(open_error(f), expect);
    // Checked whether or not the tensors are verified.
    OpenOptions no_verify;
    no_verify.verify_checksums = false;
    EXPECT_MSG(open_error(f, no_verify), expect);
  }
  // The stored checksum itself.
  Bytes f = valid_;
  const uint64_t value_at = walk_.kv("dvr.metadata.crc32").value_at;
  f[value_at] ^= 0x80;
  EXPECT_MSG(open_error(f), metadata_mismatch(stored ^ 0x80u, stored));
}

TEST_F(ModelFileTest, AFormatVersion1FileIsToldToBeReexported) {
  // A version-1 file as that version's writers made it: no checksum entry.
  const KvAt& seal = walk_.kv("dvr.metadata.crc32");
  Bytes f = splice_header(valid_, seal.key_at, seal.end - seal.key_at, {});
  put<uint64_t>(f, 16, walk_.n_kv - 1);
  put<uint32_t>(f, walk_.kv("dvr.format_version").value_at, 1);
  const std::string expect =
      "format version 1 predates the metadata checksum (format version 2): re-export it with "
      "this release's dvr_model tools";
  EXPECT_MSG(open_error(f), expect);
  // The version is read before the checksum, so the message is the same with the entry present.
  f = valid_;
  put<uint32_t>(f, walk_.kv("dvr.format_version").value_at, 1);
  EXPECT_MSG(open_error(f), expect);
}

TEST_F(ModelFileTest, ChecksumEntryMissingMisplacedOrOfTheWrongKindIsRefused) {
  const KvAt& seal = walk_.kv("dvr.metadata.crc32");
  const Bytes entry(valid_.begin() + static_cast<std::ptrdiff_t>(seal.key_at),
                    valid_.begin() + static_cast<std::ptrdiff_t>(seal.end));
  // Missing.
  Bytes f = splice_header(valid_, seal.key_at, seal.end - seal.key_at, {});
  put<uint64_t>(f, 16, walk_.n_kv - 1);
  EXPECT_MSG(open_error(f), "metadata key 'dvr.metadata.crc32' is missing (format version 2 ends "
                            "the metadata with it)");
  // Not last: moved to the front of the metadata, sealed for its new place.
  f = splice_header(valid_, seal.key_at, seal.end - seal.key_at, {});
  put<uint64_t>(f, 16, walk_.n_kv - 1);
  f = splice_header(f, 24, 0, entry);
  put<uint64_t>(f, 16, walk_.n_kv);
  f = resealed(f);
  EXPECT_MSG(open_error(f), "metadata key 'dvr.metadata.crc32' is entry #0 of " +
                                std::to_string(walk_.n_kv) +
                                "; the format requires it to be the last");
  // An i32 instead of a u32, same bytes otherwise.
  f = valid_;
  put<uint32_t>(f, seal.type_at, 5);
  EXPECT_MSG(open_error(f), "metadata key 'dvr.metadata.crc32' has kind i32, expected u32");
  // A file cut inside the padding before the data section.
  const uint64_t data_start = align64(walk_.header_end);
  f = valid_;
  f.resize(data_start - 1);
  EXPECT_MSG(open_error(f), "truncated: the padding after the tensor infos needs " +
                                std::to_string(data_start - walk_.header_end) +
                                " bytes at offset " + std::to_string(walk_.header_end));
}

TEST(ModelWriter, RefusesToLetCallersSetTheChecksumKey) {
  ModelWriter w;
  try {
    w.set_u32("dvr.metadata.crc32", 0);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_MSG(std::string(e.what()), "written by the format");
  }
}

// ---------------------------------------------------------------------------------------------
// Finite values.

TEST_F(ModelFileTest, NonFiniteFloatMetadataIsRefusedNamingTheKeyAndElement) {
  const float inf = std::numeric_limits<float>::infinity();
  const float nan = std::numeric_limits<float>::quiet_NaN();
  ModelWriter w;
  w.set_f32("k.f32_inf", inf);
  // What a double of -1e39 becomes in an f32: out of range, so infinite.
  w.set_f32("k.f32_overflow", -inf);
  w.set_f32_array("k.f32s_nan", {1.0f, 2.0f, nan, 4.0f});
  w.set_f64("k.f64_large", 1e39);  // finite as the f64 it is stored as
  w.set_f64("k.f64_inf", std::numeric_limits<double>::infinity());
  w.set_f32_array("k.f32s_ok", {1.0f, -3.5f});
  const std::string path = dir_ + "/nonfinite.dvr";
  w.write(path);
  auto mf = ModelFile::open(path);  // the getters check, not open
  EXPECT_MSG(msg([&] { mf->get_float("k.f32_inf"); }),
             path + ": metadata key 'k.f32_inf' is inf, not a finite f32 value");
  EXPECT_MSG(msg([&] { mf->get_float("k.f32_inf", 1.0); }), "'k.f32_inf' is inf");
  EXPECT_MSG(msg([&] { mf->get_float("k.f32_overflow"); }), "'k.f32_overflow' is -inf");
  EXPECT_MSG(msg([&] { mf->get_float_array("k.f32s_nan"); }),
             "metadata key 'k.f32s_nan' element 2 is nan, not a finite f32 value");
  EXPECT_EQ(mf->get_float("k.f64_large"), 1e39);
  EXPECT_MSG(msg([&] { mf->get_float("k.f64_inf"); }), "'k.f64_inf' is inf, not a finite f64");
  EXPECT_EQ(mf->get_float_array("k.f32s_ok"), (std::vector<double>{1.0, -3.5}));
  EXPECT_EQ(mf->get_float("k.missing", 2.5), 2.5);
}

// A file whose only tensors are `f32` (f32 values) and `f16` (f16 bits), plus bit patterns of
// inf in an i32 and a u8 tensor, which are not floats and are left alone.
std::string write_float_tensors(const std::string& path, const std::vector<float>& f32,
                                const std::vector<uint16_t>& f16) {
  ModelWriter w;
  w.add_tensor("x.f32", DType::f32, {static_cast<int64_t>(f32.size())}, f32.data(),
               f32.size() * 4);
  w.add_tensor("x.f16", DType::f16, {static_cast<int64_t>(f16.size())}, f16.data(),
               f16.size() * 2);
  const std::vector<int32_t> i32(8, 0x7f800000);
  w.add_tensor("x.i32", DType::i32, {8}, i32.data(), 32);
  const Bytes q(34, 0xff);
  w.add_tensor("x.q8", DType::u8, {1, 32}, q.data(), q.size(), "q8_0_x4");
  w.write(path);
  return path;
}

TEST_F(ModelFileTest, NonFiniteWeightsAreRefusedWhenVerifyingAndAcceptedWithout) {
  OpenOptions no_verify;
  no_verify.verify_checksums = false;
  const std::vector<float> ok32 = values_f32(200);
  const std::vector<uint16_t> ok16 = bits_f16(300);
  EXPECT_NO_THROW(ModelFile::open(write_float_tensors(dir_ + "/ok.dvr", ok32, ok16)));

  struct Case {
    std::string name, expect;
    std::vector<float> f32;
    std::vector<uint16_t> f16;
  };
  std::vector<Case> cases;
  std::vector<float> v = ok32;
  v[17] = std::numeric_limits<float>::infinity();
  cases.push_back({"f32 inf", "tensor 'x.f32' element 17 is inf: the weights are not finite", v,
                   ok16});
  v = ok32;
  v[199] = -std::numeric_limits<float>::infinity();
  v[150] = std::numeric_limits<float>::quiet_NaN();  // the first one is reported
  cases.push_back({"f32 nan", "tensor 'x.f32' element 150 is nan", v, ok16});
  // Past the first 64-element block and the first 256 KiB step of the pass.
  v = values_f32(100000);
  v[70001] = -std::numeric_limits<float>::infinity();
  cases.push_back({"f32 far", "tensor 'x.f32' element 70001 is -inf", v, ok16});
  std::vector<uint16_t> h = ok16;
  h[5] = 0x7c00;  // +inf
  cases.push_back({"f16 inf", "tensor 'x.f16' element 5 is inf: the weights are not finite",
                   ok32, h});
  h = ok16;
  h[299] = 0xfe00;  // a NaN with the sign bit set
  cases.push_back({"f16 nan", "tensor 'x.f16' element 299 is nan", ok32, h});
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    const std::string path = write_float_tensors(dir_ + "/bad_weights.dvr", c.f32, c.f16);
    try {
      ModelFile::open(path);
      ADD_FAILURE() << "opened";
    } catch (const Error& e) {
      EXPECT_MSG(std::string(e.what()), path + ": " + c.expect);
    }
    // Without verification it opens, and tensor_problem() says the same about each tensor.
    auto mf = ModelFile::open(path, no_verify);
    const bool f32_bad = c.expect.find("'x.f32'") != std::string::npos;
    EXPECT_MSG(mf->tensor_problem(mf->tensor(f32_bad ? "x.f32" : "x.f16")), c.expect);
    EXPECT_EQ(mf->tensor_problem(mf->tensor(f32_bad ? "x.f16" : "x.f32")), "");
    EXPECT_EQ(mf->tensor_problem(mf->tensor("x.i32")), "");
    EXPECT_EQ(mf->tensor_problem(mf->tensor("x.q8")), "");
  }
}

// Run by tests/weights/model_file_cross.py: reads the file the Python writer made and writes the
// same content with the C++ writer for the script to compare.
TEST(ModelFileCross, ReadsThePythonFileAndWritesTheSameBytes) {
  const char* dir = std::getenv("DVR_CROSS_DIR");
  if (dir == nullptr) GTEST_SKIP() << "run by tests/weights/model_file_cross.py";
  const std::string py = std::string(dir) + "/python.dvr";
  const std::string cpp = std::string(dir) + "/cpp.dvr";
  auto mf = ModelFile::open(py);
  check_reference(*mf);
  ModelWriter w;
  build_reference(w);
  w.write(cpp);
  const Bytes a = read_bytes(py), b = read_bytes(cpp);
  ASSERT_EQ(a.size(), b.size());
  for (size_t k = 0; k < a.size(); ++k) ASSERT_EQ(a[k], b[k]) << "first difference at byte " << k;
}

}  // namespace
}  // namespace dvr
