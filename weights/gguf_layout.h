#pragma once
// Private to weights/: the constants and rules of the model file format (weights/FORMAT.md) that
// the reader and the writer share, so the two cannot drift apart.
#include <cstdint>
#include <string>
#include <vector>

#include "weights/model_file.h"

#if !defined(__BYTE_ORDER__) || __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "The model file is little-endian and is read in place; big-endian hosts are not supported"
#endif

namespace dvr::gguf {

constexpr uint32_t kMagic = 0x46554747;  // "GGUF" read as a little-endian uint32
constexpr uint32_t kVersion = 3;
constexpr uint32_t kAlignment = 64;
// 2: the metadata checksum (dvr.metadata.crc32). Version 1 files had none and are refused.
constexpr uint32_t kFormatVersion = 2;
constexpr const char* kArchitecture = "diffvla_pp";

constexpr uint32_t kMaxGgufDims = 4;        // GGML_MAX_DIMS
constexpr size_t kMaxTensorNameBytes = 63;  // ggml keeps names in char[64]
constexpr size_t kMaxRank = 8;              // logical shapes (dvr.tensor.rank)
constexpr size_t kMaxKeyBytes = 255;
constexpr size_t kMaxLayoutBytes = 63;
// Bounds on what a header may declare, far above any real model (a full DiffVLA++ file has a few
// thousand tensors and a few hundred keys), so hostile counts are refused outright.
constexpr uint64_t kMaxTensors = uint64_t{1} << 20;
constexpr uint64_t kMaxMetadataEntries = uint64_t{1} << 20;
constexpr uint64_t kMaxArrayElements = uint64_t{1} << 24;

// ggml type ids the format uses in the tensor directory.
constexpr uint32_t kGgmlF32 = 0;
constexpr uint32_t kGgmlF16 = 1;
constexpr uint32_t kGgmlI8 = 24;
constexpr uint32_t kGgmlI32 = 26;

constexpr const char* kKeyArchitecture = "general.architecture";
constexpr const char* kKeyAlignment = "general.alignment";
constexpr const char* kKeyFormatVersion = "dvr.format_version";
constexpr const char* kKeyTensorDtype = "dvr.tensor.dtype";
constexpr const char* kKeyTensorLayout = "dvr.tensor.layout";
constexpr const char* kKeyTensorRank = "dvr.tensor.rank";
constexpr const char* kKeyTensorShape = "dvr.tensor.shape";
constexpr const char* kKeyTensorCrc32 = "dvr.tensor.crc32";
// The last metadata entry: CRC-32 of the header bytes outside this entry (FORMAT.md).
constexpr const char* kKeyMetadataCrc32 = "dvr.metadata.crc32";
constexpr const char* kRowMajor = "row_major";

inline uint64_t align_up(uint64_t x, uint64_t a) { return (x + a - 1) / a * a; }

// Bytes of one ggml element for the ids above; 0 for any other id.
inline uint64_t ggml_type_size(uint32_t type) {
  switch (type) {
    case kGgmlF32:
    case kGgmlI32:
      return 4;
    case kGgmlF16:
      return 2;
    case kGgmlI8:
      return 1;
    default:
      return 0;
  }
}

inline bool is_known_dtype(uint32_t v) {
  return v == static_cast<uint32_t>(DType::f32) || v == static_cast<uint32_t>(DType::f16) ||
         v == static_cast<uint32_t>(DType::i8) || v == static_cast<uint32_t>(DType::i32) ||
         v == static_cast<uint32_t>(DType::u8);
}

// How a tensor is declared to GGUF tools: row-major tensors of a plain ggml type with 1 to 4
// non-zero dimensions keep their type and their dimensions (innermost first, a scalar as [1]);
// anything else (packed or quantised layouts, u8 blobs, rank > 4, empty tensors) is a 1-D I8
// tensor of its byte size, so no GGUF tool misreads it. ggml divides by every dimension but the
// first, hence no zero dimensions.
struct GgufDecl {
  uint32_t type = kGgmlI8;
  std::vector<uint64_t> dims;
};

inline GgufDecl gguf_decl(DType dtype, const std::string& layout, const std::vector<int64_t>& shape,
                          uint64_t nbytes) {
  GgufDecl d;
  bool plain = dtype != DType::u8 && layout == kRowMajor && shape.size() <= kMaxGgufDims;
  for (int64_t dim : shape) plain = plain && dim > 0;
  if (plain) {
    d.type = static_cast<uint32_t>(dtype);
    for (size_t k = shape.size(); k-- > 0;) d.dims.push_back(static_cast<uint64_t>(shape[k]));
    if (d.dims.empty()) d.dims.push_back(1);
  } else {
    d.type = kGgmlI8;
    d.dims.push_back(nbytes);
  }
  return d;
}

// Product of a logical shape; false when a dimension is negative or the product overflows int64.
inline bool shape_elements(const std::vector<int64_t>& shape, int64_t* out) {
  int64_t n = 1;
  for (int64_t d : shape) {
    if (d < 0 || __builtin_mul_overflow(n, d, &n)) return false;
  }
  *out = n;
  return true;
}

}  // namespace dvr::gguf
