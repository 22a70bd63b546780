#include "runtime/scene.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <csetjmp>
#include <cstdio>
#include <cstring>

#include "kernels/arbiter/arbiter.h"
#include "kernels/core/error.h"
#include "runtime/codec_errors.h"
#include "runtime/input_limits.h"
#include "runtime/json_value.h"
#include "runtime/session.h"

namespace dvr {

namespace {

const char* file_type_name(mode_t m) {
  if (S_ISDIR(m)) return "a directory";
  if (S_ISCHR(m)) return "a character device";
  if (S_ISBLK(m)) return "a block device";
  if (S_ISFIFO(m)) return "a FIFO";
  if (S_ISSOCK(m)) return "a socket";
  return "not a regular file";
}

// Closes the descriptor on every path out of read_scene_file.
struct Fd {
  int fd = -1;
  ~Fd() {
    if (fd >= 0) ::close(fd);
  }
};

// Whether a directory entry exists at `path` (a dangling or looping link counts: reading it then
// says what is wrong instead of "no image").
bool entry_exists(const std::string& path) {
  struct stat st {};
  if (::lstat(path.c_str(), &st) == 0) return true;
  return errno != ENOENT && errno != ENOTDIR;
}

uint32_t be32(const uint8_t* p) {
  return (uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | uint32_t{p[3]};
}
uint32_t be16(const uint8_t* p) { return (uint32_t{p[0]} << 8) | uint32_t{p[1]}; }

// CRC-32 of PNG chunks (ISO 3309 / ITU-T V.42 polynomial, reflected: 0xEDB88320).
uint32_t crc32(const uint8_t* p, size_t n) {
  static const std::array<uint32_t, 256> table = [] {
    std::array<uint32_t, 256> t{};
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[i] = c;
    }
    return t;
  }();
  uint32_t c = 0xFFFFFFFFu;
  for (size_t i = 0; i < n; ++i) c = table[(c ^ p[i]) & 0xFF] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

const uint8_t kPngSignature[8] = {0x89, 'P', 'N', 'G', 0x0D, 0x0A, 0x1A, 0x0A};

bool looks_png(const std::string& b) { return b.size() >= 8 && std::memcmp(b.data(), kPngSignature, 8) == 0; }
bool looks_jpeg(const std::string& b) {
  return b.size() >= 3 && static_cast<uint8_t>(b[0]) == 0xFF && static_cast<uint8_t>(b[1]) == 0xD8 &&
         static_cast<uint8_t>(b[2]) == 0xFF;
}

struct ImageHeader {
  int64_t width = 0, height = 0;
  int channels = 0;  // PNG: samples per pixel of the colour type
  // PNG: the data of each IDAT chunk (offset, length) in the file: together the zlib stream.
  std::vector<std::pair<size_t, size_t>> idat;
  // PNG: where the critical chunks are (PLTE, the run of IDATs) and whether there are others.
  size_t plte_begin = 0, plte_end = 0, idat_begin = 0, idat_end = 0;
  bool ancillary = false;
};

std::string hex_byte(unsigned b) {
  const char* d = "0123456789ABCDEF";
  return std::string{d[(b >> 4) & 15], d[b & 15]};
}

// The PNG's structure (PNG specification, ISO/IEC 15948): the signature, IHDR first with the
// properties docs/SCENE_FORMAT.md promises (bit depth 8, no interlacing), every chunk's length and
// CRC, PLTE where the colour type needs it, consecutive IDATs, IEND last and nothing after it.
// Checked in full before libpng sees the bytes, so that a malformed file gets our refusal instead
// of a libpng message or a silently partial decode.
ImageHeader check_png(const std::string& bytes, const std::string& path) {
  auto fail = [&](const std::string& msg) { throw Error(path + ": " + msg); };
  if (!looks_png(bytes)) {
    if (looks_jpeg(bytes)) fail("holds JPEG data, but its name says PNG");
    fail("is not a PNG file (no PNG signature)");
  }
  const uint8_t* d = reinterpret_cast<const uint8_t*>(bytes.data());
  const uint64_t size = bytes.size();
  uint64_t pos = 8;
  ImageHeader h;
  int colour = -1;
  bool plte = false, iend = false;
  int idat_state = 0;  // 0: none yet, 1: in the run of IDATs, 2: after it
  for (int index = 0; !iend; ++index) {
    if (pos == size) fail("truncated: it ends without an IEND chunk");
    if (size - pos < 12)
      fail("truncated: the chunk at byte " + std::to_string(pos) + " runs past the end of the file");
    const uint32_t len = be32(d + pos);
    if (len > 0x7FFFFFFFu) fail("the chunk at byte " + std::to_string(pos) + " has an invalid length");
    const uint8_t* type = d + pos + 4;
    for (int i = 0; i < 4; ++i)
      if (!((type[i] >= 'A' && type[i] <= 'Z') || (type[i] >= 'a' && type[i] <= 'z')))
        fail("the chunk at byte " + std::to_string(pos) + " has an invalid type");
    const std::string name(reinterpret_cast<const char*>(type), 4);
    if (size - pos - 12 < len)
      fail("truncated: chunk " + name + " at byte " + std::to_string(pos) + " has " + std::to_string(len) +
           " bytes of data, the file ends before");
    const uint8_t* data = type + 4;
    if (crc32(type, size_t{len} + 4) != be32(data + len))
      fail("chunk " + name + " at byte " + std::to_string(pos) + " fails its CRC check (corrupt file)");
    if (index == 0 && name != "IHDR") fail("the first chunk is " + name + ", not IHDR");
    if (name == "IHDR") {
      if (index != 0) fail("a second IHDR chunk");
      if (len != 13) fail("the IHDR chunk has length " + std::to_string(len) + ", not 13");
      h.width = be32(data);
      h.height = be32(data + 4);
      const int depth = data[8];
      colour = data[9];
      if (h.width == 0 || h.height == 0 || h.width > 0x7FFFFFFF || h.height > 0x7FFFFFFF)
        fail("IHDR gives an invalid size " + std::to_string(h.width) + " x " + std::to_string(h.height));
      if (colour != 0 && colour != 2 && colour != 3 && colour != 4 && colour != 6)
        fail("IHDR has an invalid colour type " + std::to_string(colour));
      if (depth != 8) fail("bit depth " + std::to_string(depth) + ": only 8-bit PNG images are supported");
      if (data[10] != 0 || data[11] != 0) fail("IHDR has an unknown compression or filter method");
      if (data[12] != 0) fail("interlaced PNG (Adam7): only non-interlaced PNG images are supported");
    } else if (name == "PLTE") {
      if (idat_state != 0 || plte) fail("a PLTE chunk after IDAT or a second one");
      if (colour == 0 || colour == 4) fail("a PLTE chunk in a greyscale image");
      if (len == 0 || len > 768 || len % 3 != 0) fail("the PLTE chunk has an invalid length");
      plte = true;
      h.plte_begin = pos;
      h.plte_end = pos + 12 + len;
    } else if (name == "IDAT") {
      if (idat_state == 2) fail("IDAT chunks are not consecutive");
      if (colour == 3 && !plte) fail("a palette image without a PLTE chunk");
      if (idat_state == 0) h.idat_begin = pos;
      h.idat_end = pos + 12 + len;
      idat_state = 1;
      h.idat.emplace_back(pos + 8, len);
    } else if (name == "IEND") {
      if (len != 0) fail("the IEND chunk is not empty");
      if (idat_state == 0) fail("no IDAT chunk (no image data)");
      iend = true;
    } else if ((type[0] & 0x20) == 0) {
      fail("unknown critical chunk " + name);  // the spec: a decoder must not skip these
    } else {
      h.ancillary = true;
    }
    if (idat_state == 1 && name != "IDAT") idat_state = 2;
    pos += 12 + uint64_t{len};
  }
  if (pos != size) fail(std::to_string(size - pos) + " bytes after the IEND chunk");
  h.channels = colour == 2 ? 3 : colour == 4 ? 2 : colour == 6 ? 4 : 1;
  return h;
}

// The image data of a PNG whose chunks check_png accepted: the zlib stream (RFC 1950) of deflate
// blocks (RFC 1951) must inflate to exactly height rows of a filter type 0..4 and width x channels
// bytes, with the right Adler-32 and nothing after it. Decoded here only to be checked (through a
// 32 KiB window, so memory stays constant and the work is bounded by the expected size), so that
// libpng never meets corrupt compressed data: it would print its own errors and, given too much
// data, only warn and decode.
class InflateCheck {
 public:
  InflateCheck(const std::string& file, const std::vector<std::pair<size_t, size_t>>& parts, uint64_t rows,
               uint64_t stride, const std::string& path)
      : file_(reinterpret_cast<const uint8_t*>(file.data())), parts_(parts), expected_(rows * stride),
        stride_(stride), path_(path), window_(kWindow) {}

  void run() {
    const uint32_t cmf = byte(), flg = byte();
    if ((cmf & 15) != 8 || (cmf >> 4) > 7 || (cmf * 256 + flg) % 31 != 0)
      fail("the image data is not a zlib stream (bad header)");
    if (flg & 0x20) fail("the image data's zlib stream asks for a preset dictionary");
    max_distance_ = uint32_t{1} << ((cmf >> 4) + 8);
    for (bool last = false; !last;) {
      last = bits(1) != 0;
      const uint32_t type = bits(2);
      if (type == 0) {
        stored();
      } else if (type == 1) {
        static const Huffman fixed_lit = fixed(true), fixed_dist = fixed(false);
        codes(fixed_lit, fixed_dist);
      } else if (type == 2) {
        Huffman lit, dist;
        dynamic(&lit, &dist);
        codes(lit, dist);
      } else {
        fail("the image data has an invalid deflate block type");
      }
    }
    if (out_ != expected_)
      fail("the image data inflates to " + std::to_string(out_) + " bytes, less than the " +
           std::to_string(expected_) + " of the size in IHDR");
    reduce();
    align();  // the Adler-32 starts at the next byte boundary
    uint32_t adler = 0;
    for (int i = 0; i < 4; ++i) adler = (adler << 8) | bits(8);
    if (adler != ((b_ << 16) | a_)) fail("the image data fails its Adler-32 check (corrupt file)");
    size_t rest = static_cast<size_t>(have_ / 8);
    for (size_t i = part_; i < parts_.size(); ++i) rest += parts_[i].second - (i == part_ ? pos_ : 0);
    if (rest) fail(std::to_string(rest) + " bytes after the end of the image data's zlib stream");
  }

 private:
  static constexpr size_t kWindow = 32768;
  static constexpr uint32_t kAdlerMod = 65521, kAdlerRun = 5552;

  // A canonical Huffman code (RFC 1951 3.2.2): codes of one length are consecutive, the first of
  // each length follows from the counts; `symbols` lists the symbols in code order.
  struct Huffman {
    uint16_t count[16] = {};
    uint16_t first[16] = {};
    uint16_t offset[16] = {};
    uint16_t symbols[288] = {};
    // The codes of up to kFastBits bits by the next kFastBits stream bits: symbol << 4 | length,
    // 0 for longer codes (decoded bit by bit).
    uint16_t fast[1 << 9] = {};
  };
  static constexpr int kFastBits = 9;
  enum class Use { lengths, literals, distances };

  [[noreturn]] void fail(const std::string& msg) const { throw Error(path_ + ": " + msg); }

  // Whether the stream has another byte.
  bool more() {
    while (part_ < parts_.size() && pos_ == parts_[part_].second) {
      ++part_;
      pos_ = 0;
    }
    return part_ < parts_.size();
  }
  // The next byte of the stream, across the IDAT chunks.
  uint32_t byte() {
    while (part_ < parts_.size() && pos_ == parts_[part_].second) {
      ++part_;
      pos_ = 0;
    }
    if (part_ == parts_.size()) fail("truncated image data: the zlib stream ends early");
    return file_[parts_[part_].first + pos_++];
  }
  // `count` (<= 16) bits, least significant first.
  uint32_t bits(int count) {
    while (have_ < count) {
      buf_ |= byte() << have_;
      have_ += 8;
    }
    const uint32_t v = buf_ & ((1u << count) - 1);
    buf_ >>= count;
    have_ -= count;
    return v;
  }
  // Drops the bits left of the current byte (whole bytes read ahead stay in the buffer).
  void align() {
    const int partial = have_ & 7;
    buf_ >>= partial;
    have_ -= partial;
  }

  // The code of `lengths` (0: symbol unused). Refuses what zlib refuses, so that libpng accepts
  // everything this accepts: an over-subscribed code, and an incomplete one unless it is a single
  // code of length 1 (never for the code-length code); no codes at all is allowed (distances).
  Huffman build(const uint8_t* lengths, int n, Use use) const {
    Huffman h;
    for (int i = 0; i < n; ++i) h.count[lengths[i]]++;
    h.count[0] = 0;
    int max_len = 0, left = 1, code = 0;
    for (int len = 1; len <= 15; ++len) {
      left = 2 * left - h.count[len];
      if (left < 0) fail("the image data has an over-subscribed Huffman code");
      if (h.count[len]) max_len = len;
      code = (code + h.count[len - 1]) << 1;
      h.first[len] = static_cast<uint16_t>(code);
      h.offset[len] = static_cast<uint16_t>(len == 1 ? 0 : h.offset[len - 1] + h.count[len - 1]);
    }
    if (max_len > 0 && left > 0 && (use == Use::lengths || max_len != 1))
      fail("the image data has an incomplete Huffman code");
    uint16_t next[16];
    std::memcpy(next, h.offset, sizeof next);
    for (int i = 0; i < n; ++i)
      if (lengths[i]) h.symbols[next[lengths[i]]++] = static_cast<uint16_t>(i);
    fill_fast(&h);
    return h;
  }
  // The stream holds a code's bits first bit lowest, so the table index is the code reversed.
  static void fill_fast(Huffman* h) {
    for (int len = 1; len <= kFastBits; ++len)
      for (uint32_t k = 0; k < h->count[len]; ++k) {
        const uint32_t code = h->first[len] + k;
        uint32_t rev = 0;
        for (int b = 0; b < len; ++b) rev |= ((code >> b) & 1u) << (len - 1 - b);
        const uint16_t entry = static_cast<uint16_t>((h->symbols[h->offset[len] + k] << 4) | len);
        for (uint32_t i = rev; i < (1u << kFastBits); i += 1u << len) h->fast[i] = entry;
      }
  }
  static Huffman fixed(bool literals) {
    uint8_t len[288];
    for (int i = 0; i < 288; ++i) len[i] = literals ? (i < 144 ? 8 : i < 256 ? 9 : i < 280 ? 7 : 8) : 5;
    // Built without the completeness rule: the fixed distance code uses 30 of its 32 codes.
    Huffman h;
    const int n = literals ? 288 : 30;
    for (int i = 0; i < n; ++i) h.count[len[i]]++;
    int code = 0;
    for (int l = 1; l <= 15; ++l) {
      code = (code + h.count[l - 1]) << 1;
      h.first[l] = static_cast<uint16_t>(code);
      h.offset[l] = static_cast<uint16_t>(l == 1 ? 0 : h.offset[l - 1] + h.count[l - 1]);
    }
    uint16_t next[16];
    std::memcpy(next, h.offset, sizeof next);
    for (int i = 0; i < n; ++i) h.symbols[next[len[i]]++] = static_cast<uint16_t>(i);
    fill_fast(&h);
    return h;
  }
  // Reads one symbol: from the table when the code is short and the bits are there, else bit by
  // bit (the code's bits come most significant first).
  int decode(const Huffman& h) {
    while (have_ < kFastBits && more()) {
      buf_ |= byte() << have_;
      have_ += 8;
    }
    const uint32_t e = h.fast[buf_ & ((1u << kFastBits) - 1)];
    if (e != 0 && static_cast<int>(e & 15) <= have_) {
      buf_ >>= e & 15;
      have_ -= static_cast<int>(e & 15);
      return static_cast<int>(e >> 4);
    }
    uint32_t code = 0;
    for (int len = 1; len <= 15; ++len) {
      code = (code << 1) | bits(1);
      const uint32_t i = code - h.first[len];  // wraps (large) below the first code
      if (i < h.count[len]) return h.symbols[h.offset[len] + i];
    }
    fail("the image data has an invalid Huffman code");
  }

  // One byte of output: a literal or a stored byte.
  void put(uint8_t v) {
    if (out_ == expected_) fail("the image data inflates to more than the size in IHDR");
    window_[static_cast<size_t>(out_) & (kWindow - 1)] = v;
    account(1);
  }
  // `length` bytes from `distance` back (they may overlap the bytes being written).
  void copy(uint32_t distance, uint32_t length) {
    if (distance > out_ || distance > max_distance_) fail("the image data refers back before its start");
    if (length > expected_ - out_) fail("the image data inflates to more than the size in IHDR");
    uint8_t* w = window_.data();
    const size_t to = static_cast<size_t>(out_), from = static_cast<size_t>(out_ - distance);
    for (size_t i = 0; i < length; ++i) w[(to + i) & (kWindow - 1)] = w[(from + i) & (kWindow - 1)];
    account(length);
  }
  // Takes the `n` bytes just written to the window into the output: each row's filter type, the
  // Adler-32 sums (reduced every kAdlerRun bytes, the most that cannot overflow 32 bits).
  void account(uint32_t n) {
    uint64_t at = out_;
    while (n > 0) {
      if (row_left_ == 0) {
        const uint32_t filter = window_[static_cast<size_t>(at) & (kWindow - 1)];
        if (filter > 4)
          fail("the image data has an invalid filter type " + std::to_string(filter) + " at row " +
               std::to_string(at / stride_));
        row_left_ = stride_;
      }
      // A run within one row and one Adler-32 reduction period: no checks inside.
      const uint32_t run = static_cast<uint32_t>(
          std::min<uint64_t>({n, row_left_, static_cast<uint64_t>(kAdlerRun - pending_)}));
      // Locals: the sums would otherwise be stored on every byte (uint8_t may alias them).
      const uint8_t* w = window_.data();
      uint32_t a = a_, b = b_;
      for (uint32_t i = 0; i < run; ++i) {
        a += w[static_cast<size_t>(at + i) & (kWindow - 1)];
        b += a;
      }
      a_ = a;
      b_ = b;
      at += run;
      n -= run;
      row_left_ -= run;
      pending_ += run;
      if (pending_ == kAdlerRun) reduce();
    }
    out_ = at;
  }
  void reduce() {
    a_ %= kAdlerMod;
    b_ %= kAdlerMod;
    pending_ = 0;
  }

  void stored() {
    align();  // a stored block's length starts at the next byte boundary
    const uint32_t len = bits(16);
    const uint32_t nlen = bits(16);
    if ((len ^ nlen) != 0xFFFF) fail("the image data has a stored block with a bad length");
    for (uint32_t i = 0; i < len; ++i) put(static_cast<uint8_t>(bits(8)));
  }

  void dynamic(Huffman* lit, Huffman* dist) {
    const int nlit = static_cast<int>(bits(5)) + 257, ndist = static_cast<int>(bits(5)) + 1;
    const int ncode = static_cast<int>(bits(4)) + 4;
    if (nlit > 286 || ndist > 30) fail("the image data has too many length or distance codes");
    static const uint8_t kOrder[19] = {16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2, 14, 1, 15};
    uint8_t cl[19] = {};
    for (int i = 0; i < ncode; ++i) cl[kOrder[i]] = static_cast<uint8_t>(bits(3));
    const Huffman lengths_code = build(cl, 19, Use::lengths);
    uint8_t len[286 + 30] = {};
    for (int i = 0; i < nlit + ndist;) {
      const int sym = decode(lengths_code);
      if (sym < 16) {
        len[i++] = static_cast<uint8_t>(sym);
        continue;
      }
      uint8_t value = 0;
      int repeat;
      if (sym == 16) {
        if (i == 0) fail("the image data repeats a code length before the first one");
        value = len[i - 1];
        repeat = 3 + static_cast<int>(bits(2));
      } else if (sym == 17) {
        repeat = 3 + static_cast<int>(bits(3));
      } else {
        repeat = 11 + static_cast<int>(bits(7));
      }
      if (i + repeat > nlit + ndist) fail("the image data's code lengths overrun their count");
      while (repeat--) len[i++] = value;
    }
    if (len[256] == 0) fail("the image data's literal code has no end-of-block code");
    *lit = build(len, nlit, Use::literals);
    *dist = build(len + nlit, ndist, Use::distances);
  }

  void codes(const Huffman& lit, const Huffman& dist) {
    // RFC 1951 3.2.5: length codes 257..285 and distance codes 0..29, base and extra bits.
    static const std::array<uint16_t, 29> kLenBase = [] {
      std::array<uint16_t, 29> b{};
      b[0] = 3;
      for (int i = 0; i < 27; ++i) b[static_cast<size_t>(i + 1)] = static_cast<uint16_t>(b[static_cast<size_t>(i)] + (1 << len_extra(i)));
      b[28] = 258;
      return b;
    }();
    static const std::array<uint32_t, 30> kDistBase = [] {
      std::array<uint32_t, 30> b{};
      b[0] = 1;
      for (int i = 0; i < 29; ++i) b[static_cast<size_t>(i + 1)] = b[static_cast<size_t>(i)] + (1u << dist_extra(i));
      return b;
    }();
    for (;;) {
      const int sym = decode(lit);
      if (sym < 256) {
        put(static_cast<uint8_t>(sym));
        continue;
      }
      if (sym == 256) return;
      const int l = sym - 257;
      if (l >= 29) fail("the image data has an invalid length code");
      const uint32_t length = kLenBase[static_cast<size_t>(l)] + bits(len_extra(l));
      const int d = decode(dist);
      if (d >= 30) fail("the image data has an invalid distance code");
      const uint32_t distance = kDistBase[static_cast<size_t>(d)] + bits(dist_extra(d));
      copy(distance, length);
    }
  }
  static int len_extra(int l) { return l < 8 || l == 28 ? 0 : l / 4 - 1; }
  static int dist_extra(int d) { return d < 4 ? 0 : d / 2 - 1; }

  const uint8_t* file_;
  const std::vector<std::pair<size_t, size_t>>& parts_;
  size_t part_ = 0, pos_ = 0;  // the IDAT chunk being read and the offset in its data
  uint32_t buf_ = 0;
  int have_ = 0;
  uint64_t expected_, stride_, out_ = 0, row_left_ = 0;
  uint32_t max_distance_ = 0;
  uint32_t a_ = 1, b_ = 0, pending_ = 0;
  const std::string& path_;
  std::vector<uint8_t> window_;
};

// The JPEG's structure (ITU-T T.81, JFIF): SOI, marker segments with their lengths, one SOF0
// (baseline) or SOF1 (extended sequential) frame with 8-bit precision and 1 or 3 components, its
// scans (the entropy-coded data runs to the next marker; stuffed FF00 and RSTn belong to it), and
// the EOI marker as the last two bytes. Progressive (SOF2), lossless, hierarchical and
// arithmetic-coded frames are refused: docs/SCENE_FORMAT.md promises baseline JPEG only.
ImageHeader check_jpeg(const std::string& bytes, const std::string& path) {
  auto fail = [&](const std::string& msg) { throw Error(path + ": " + msg); };
  if (!looks_jpeg(bytes)) {
    if (looks_png(bytes)) fail("holds PNG data, but its name says JPEG");
    fail("is not a JPEG file (no SOI marker)");
  }
  const uint8_t* d = reinterpret_cast<const uint8_t*>(bytes.data());
  const size_t size = bytes.size();
  size_t pos = 2;
  ImageHeader h;
  bool frame = false, scan = false;
  for (;;) {
    if (pos >= size) fail("truncated: it ends without the EOI marker (FFD9)");
    if (d[pos] != 0xFF) fail("expected a marker at byte " + std::to_string(pos));
    const size_t at = pos;
    while (pos < size && d[pos] == 0xFF) ++pos;  // fill bytes
    if (pos >= size) fail("truncated: it ends without the EOI marker (FFD9)");
    const uint8_t m = d[pos++];
    if (m == 0xD9) {
      if (!scan) fail("an EOI marker before any image data");
      if (pos != size) fail(std::to_string(size - pos) + " bytes after the EOI marker");
      return h;
    }
    if (m == 0xD8) fail("a second SOI marker at byte " + std::to_string(at));
    if (m == 0x01) continue;  // TEM: no length
    if (m == 0x00 || (m >= 0xD0 && m <= 0xD7))
      fail("unexpected marker FF" + hex_byte(m) + " at byte " + std::to_string(at));
    if (size - pos < 2) fail("truncated: the segment at byte " + std::to_string(at) + " has no length");
    const size_t len = be16(d + pos);
    if (len < 2) fail("the segment at byte " + std::to_string(at) + " has an invalid length");
    if (size - pos < len)
      fail("truncated: the segment at byte " + std::to_string(at) + " runs past the end of the file");
    const uint8_t* seg = d + pos + 2;
    const size_t body = len - 2;
    const bool sof = m >= 0xC0 && m <= 0xCF && m != 0xC4 && m != 0xC8 && m != 0xCC;
    if (sof) {
      if (m == 0xC2) fail("progressive JPEG: only baseline (sequential) JPEG images are supported");
      if (m != 0xC0 && m != 0xC1)
        fail("lossless, hierarchical or arithmetic-coded JPEG (SOF marker FF" + hex_byte(m) +
             "): only baseline JPEG images are supported");
      if (frame) fail("a second frame header");
      if (body < 6) fail("the frame header is too short");
      if (seg[0] != 8) fail(std::to_string(seg[0]) + "-bit JPEG: only 8-bit images are supported");
      h.height = be16(seg + 1);
      h.width = be16(seg + 3);
      const int comps = seg[5];
      if (h.height == 0 || h.width == 0)
        fail("the frame header gives the size " + std::to_string(h.width) + " x " + std::to_string(h.height));
      if (comps != 1 && comps != 3)
        fail(std::to_string(comps) + " colour components: only greyscale or 3-component JPEG is supported");
      if (body != 6 + 3 * static_cast<size_t>(comps)) fail("the frame header has an invalid length");
      frame = true;
    }
    pos += len;
    if (m == 0xDA) {
      if (!frame) fail("a scan before the frame header");
      scan = true;
      // Entropy-coded data: up to an FF that is neither stuffing (FF00), a restart marker (RSTn)
      // nor a fill byte.
      for (;;) {
        if (pos + 1 >= size) fail("truncated: the image data ends without the EOI marker (FFD9)");
        const uint8_t n = d[pos + 1];
        if (d[pos] == 0xFF && n != 0x00 && n != 0xFF && !(n >= 0xD0 && n <= 0xD7)) break;
        ++pos;
      }
    }
  }
}

// The entropy-coded data of a JPEG whose markers check_jpeg accepted (ITU-T T.81 Annex F, Huffman
// sequential): every scan decodes, block by block, with the file's Huffman tables to exactly the
// MCUs the frame size and sampling give, restart markers where the restart interval puts them and
// nothing left before the next marker. Only the code structure is followed, no coefficient is
// kept. libjpeg decodes damaged data with a warning on stderr (bad code, data ending early,
// extraneous bytes, a missing restart marker); here it is refused instead.
class JpegScanCheck {
 public:
  JpegScanCheck(const std::string& bytes, const std::string& path)
      : d_(reinterpret_cast<const uint8_t*>(bytes.data())), size_(bytes.size()), path_(path) {}

  void run() {
    size_t pos = 2;
    for (;;) {
      while (pos + 1 < size_ && d_[pos] == 0xFF && d_[pos + 1] == 0xFF) ++pos;  // fill bytes
      if (pos + 1 >= size_ || d_[pos] != 0xFF) fail("the marker structure changed");  // checked before
      const uint8_t m = d_[pos + 1];
      pos += 2;
      if (m == 0xD9) break;
      if (m == 0x01) continue;
      if (pos + 2 > size_) fail("the marker structure changed");
      const size_t len = be16(d_ + pos);
      if (len < 2 || pos + len > size_) fail("the marker structure changed");
      const uint8_t* seg = d_ + pos + 2;
      const size_t body = len - 2;
      pos += len;
      if (m == 0xC0 || m == 0xC1) frame(seg, body);
      else if (m == 0xC4) tables(seg, body);
      else if (m == 0xDD) {
        if (body != 2) fail("the restart interval segment has an invalid length");
        restart_interval_ = be16(seg);
      } else if (m == 0xE0 && body >= 7 && std::memcmp(seg, "JFIF\0", 5) == 0 && seg[5] != 1) {
        fail("JFIF version " + std::to_string(seg[5]) + "." + std::to_string(seg[6]) + " (only 1.x is known)");
      } else if (m == 0xEE && body >= 12 && std::memcmp(seg, "Adobe", 5) == 0) {
        adobe_transform_ = seg[11];
      } else if (m == 0xDA) {
        // libjpeg warns about a colour transform it does not know and assumes YCbCr.
        if (comps_.size() == 3 && adobe_transform_ > 1)
          fail("unknown Adobe colour transform " + std::to_string(adobe_transform_));
        pos = scan(seg, body, pos);
      }
    }
    for (size_t c = 0; c < comps_.size(); ++c)
      if (!comps_[c].scanned) fail("colour component " + std::to_string(comps_[c].id) + " has no scan");
  }

 private:
  struct Table {
    bool defined = false;
    uint8_t count[17] = {};
    uint16_t first[17] = {};
    uint16_t offset[17] = {};
    uint8_t symbols[256] = {};
  };
  struct Component {
    int id = 0, h = 1, v = 1;
    bool scanned = false;
  };

  [[noreturn]] void fail(const std::string& msg) const { throw Error(path_ + ": " + msg); }

  void frame(const uint8_t* seg, size_t body) {
    height_ = be16(seg + 1);
    width_ = be16(seg + 3);
    const int n = seg[5];
    if (n < 1 || n > 4 || body != 6 + 3 * static_cast<size_t>(n)) fail("the frame header has an invalid length");
    for (int i = 0; i < n; ++i) {
      Component c;
      c.id = seg[6 + 3 * i];
      c.h = seg[7 + 3 * i] >> 4;
      c.v = seg[7 + 3 * i] & 15;
      if (c.h < 1 || c.h > 4 || c.v < 1 || c.v > 4) fail("invalid sampling factors in the frame header");
      for (const Component& o : comps_)
        if (o.id == c.id) fail("two colour components with the id " + std::to_string(c.id));
      hmax_ = std::max(hmax_, c.h);
      vmax_ = std::max(vmax_, c.v);
      comps_.push_back(c);
    }
  }

  // DHT: one or more tables; their codes are canonical (Annex C), and as libjpeg requires no code
  // may be all ones nor the lengths over-subscribe the code space.
  void tables(const uint8_t* seg, size_t body) {
    size_t at = 0;
    while (at < body) {
      if (body - at < 17) fail("a Huffman table segment is too short");
      const int cls = seg[at] >> 4, id = seg[at] & 15;
      if (cls > 1 || id > 3) fail("a Huffman table with an invalid class or id");
      Table t;
      t.defined = true;
      size_t total = 0;
      for (int len = 1; len <= 16; ++len) total += (t.count[len] = seg[at + static_cast<size_t>(len)]);
      if (total > 256 || body - at - 17 < total) fail("a Huffman table has an invalid length");
      uint32_t code = 0;
      uint16_t offset = 0;
      for (int len = 1; len <= 16; ++len) {
        t.first[len] = static_cast<uint16_t>(code);
        t.offset[len] = offset;
        code += t.count[len];
        offset = static_cast<uint16_t>(offset + t.count[len]);
        if (t.count[len] && code >= (1u << len)) fail("a Huffman table over-subscribes its codes");
        code <<= 1;
      }
      std::memcpy(t.symbols, seg + at + 17, total);
      if (cls == 0)
        for (size_t i = 0; i < total; ++i)
          if (t.symbols[i] > 15) fail("a DC Huffman table has an invalid symbol");
      (cls == 0 ? dc_ : ac_)[id] = t;
      at += 17 + total;
    }
  }

  // The bits of the entropy-coded data, most significant first; FF00 is a data byte FF, any other
  // marker ends the data.
  int bit() {
    if (have_ == 0) {
      if (pos_ >= size_) fail("truncated: the image data ends early");
      uint8_t b = d_[pos_];
      if (b == 0xFF) {
        if (pos_ + 1 >= size_ || d_[pos_ + 1] != 0x00) fail("the image data of a scan ends before its last block");
        ++pos_;
      }
      ++pos_;
      byte_ = b;
      have_ = 8;
    }
    --have_;
    return (byte_ >> have_) & 1;
  }
  void skip_bits(int n) {
    for (int i = 0; i < n; ++i) bit();
  }
  int decode(const Table& t) {
    uint32_t code = 0;
    for (int len = 1; len <= 16; ++len) {
      code = (code << 1) | static_cast<uint32_t>(bit());
      const uint32_t i = code - t.first[len];
      if (i < t.count[len]) return t.symbols[t.offset[len] + i];
    }
    fail("the image data has an invalid Huffman code");
  }
  void block(const Table& dc, const Table& ac) {
    skip_bits(decode(dc));
    for (int k = 1; k < 64;) {
      const int rs = decode(ac), r = rs >> 4, s = rs & 15;
      if (s == 0) {
        if (r != 15) return;  // end of block
        k += 16;
        if (k > 64) fail("the image data runs past the end of a block");
        continue;
      }
      k += r;
      if (k > 63) fail("the image data runs past the end of a block");
      skip_bits(s);
      ++k;
    }
  }
  // After an interval or the scan: what is left of the current byte is padding; the next bytes
  // must be a marker (after fill bytes), RSTn when `rst` >= 0.
  size_t end_of_data(int rst) {
    have_ = 0;
    size_t p = pos_;
    while (p + 1 < size_ && d_[p] == 0xFF && d_[p + 1] == 0xFF) ++p;
    if (p + 1 >= size_ || d_[p] != 0xFF || d_[p + 1] == 0x00)
      fail("extraneous bytes in the image data after " + std::string(rst >= 0 ? "a restart interval" : "the last block of a scan"));
    if (rst >= 0) {
      if (d_[p + 1] != 0xD0 + rst) fail("a restart marker is missing or out of order in the image data");
      p += 2;
    } else if (d_[p + 1] >= 0xD0 && d_[p + 1] <= 0xD7) {
      fail("a restart marker after the last block of a scan");
    }
    pos_ = p;
    return p;
  }

  size_t scan(const uint8_t* seg, size_t body, size_t data) {
    if (comps_.empty()) fail("a scan before the frame header");
    if (body < 1) fail("the scan header is too short");
    const int ns = seg[0];
    if (ns < 1 || ns > 4 || body != 4 + 2 * static_cast<size_t>(ns)) fail("the scan header has an invalid length");
    std::vector<int> in_scan;
    for (int i = 0; i < ns; ++i) {
      const int id = seg[1 + 2 * i], dc = seg[2 + 2 * i] >> 4, ac = seg[2 + 2 * i] & 15;
      int c = -1;
      for (size_t j = 0; j < comps_.size(); ++j)
        if (comps_[j].id == id) c = static_cast<int>(j);
      if (c < 0) fail("a scan names colour component " + std::to_string(id) + ", which the frame lacks");
      if (comps_[static_cast<size_t>(c)].scanned) fail("colour component " + std::to_string(id) + " is in two scans");
      if (dc > 3 || ac > 3 || !dc_[dc].defined || !ac_[ac].defined)
        fail("a scan uses a Huffman table the file does not define");
      comps_[static_cast<size_t>(c)].scanned = true;
      in_scan.push_back(c);
      dc_of_[c] = dc;
      ac_of_[c] = ac;
    }
    const uint8_t* p = seg + 1 + 2 * ns;
    if (p[0] != 0 || p[1] != 63 || p[2] != 0) fail("invalid spectral selection in a sequential scan");
    // The MCUs: one block each in a scan of one component (of that component's own size), else
    // h x v blocks of every component in each MCU of 8 hmax x 8 vmax pixels.
    uint64_t mcus = 0;
    int blocks_per_mcu = 0;
    if (ns == 1) {
      const Component& c = comps_[static_cast<size_t>(in_scan[0])];
      const uint64_t hm = static_cast<uint64_t>(hmax_), vm = static_cast<uint64_t>(vmax_);
      const uint64_t cw = (width_ * static_cast<uint64_t>(c.h) + hm - 1) / hm;
      const uint64_t ch = (height_ * static_cast<uint64_t>(c.v) + vm - 1) / vm;
      mcus = ((cw + 7) / 8) * ((ch + 7) / 8);
      blocks_per_mcu = 1;
    } else {
      const uint64_t mw = 8 * static_cast<uint64_t>(hmax_), mh = 8 * static_cast<uint64_t>(vmax_);
      mcus = ((width_ + mw - 1) / mw) * ((height_ + mh - 1) / mh);
      for (int c : in_scan) blocks_per_mcu += comps_[static_cast<size_t>(c)].h * comps_[static_cast<size_t>(c)].v;
      if (blocks_per_mcu > 10) fail("more than 10 blocks in an MCU");
    }
    pos_ = data;
    have_ = 0;
    int rst = 0;
    for (uint64_t m = 0; m < mcus; ++m) {
      if (restart_interval_ && m > 0 && m % restart_interval_ == 0) {
        end_of_data(rst);
        rst = (rst + 1) & 7;
      }
      if (ns == 1) {
        block(dc_[dc_of_[in_scan[0]]], ac_[ac_of_[in_scan[0]]]);
      } else {
        for (int c : in_scan)
          for (int b = 0; b < comps_[static_cast<size_t>(c)].h * comps_[static_cast<size_t>(c)].v; ++b)
            block(dc_[dc_of_[c]], ac_[ac_of_[c]]);
      }
    }
    return end_of_data(-1);
  }

  const uint8_t* d_;
  size_t size_;
  const std::string& path_;
  Table dc_[4], ac_[4];
  std::vector<Component> comps_;
  int dc_of_[4] = {}, ac_of_[4] = {};
  uint64_t width_ = 0, height_ = 0, restart_interval_ = 0;
  int hmax_ = 1, vmax_ = 1, adobe_transform_ = -1;
  size_t pos_ = 0;
  int have_ = 0;
  uint8_t byte_ = 0;
};

// Decoding proper, with libpng and libjpeg-turbo, of files whose structure has been checked: the
// result is 8-bit RGB, row by row into `row` (width x 3 bytes), each row handed to `take(y)`. The
// settings are those of OpenCV's imdecode(IMREAD_COLOR): a grey image is replicated, alpha is
// dropped, a palette is expanded; JPEG uses the library's default (accurate integer) IDCT and
// fancy upsampling, and no EXIF orientation is applied. A library error ends the decode through
// longjmp back to the setjmp of the function that started it, which holds no C++ object with a
// destructor between the two: the message is kept in a CodecError (runtime/codec_errors.h) and
// thrown by the caller.
using codec::CodecError;

// Takes one decoded row (0-based, top first) out of the row buffer.
using RowSink = void (*)(void* ctx, int64_t y, const uint8_t* row);

struct PngSource {
  const uint8_t* data = nullptr;
  size_t size = 0, pos = 0;
};

void png_read_bytes(png_structp png, png_bytep out, png_size_t n) {
  PngSource* src = static_cast<PngSource*>(png_get_io_ptr(png));
  if (n > src->size - src->pos) png_error(png, "the image data ends early");
  std::memcpy(out, src->data + src->pos, n);
  src->pos += n;
}

// Returns false, with the message in `error`, when libpng fails.
bool png_decode(const std::string& bytes, int64_t width, int64_t height, uint8_t* row, RowSink take, void* ctx,
                CodecError* error) {
  PngSource src;
  src.data = reinterpret_cast<const uint8_t*>(bytes.data());
  src.size = bytes.size();
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, error, codec::png_on_error, codec::png_on_warning);
  if (!png) {
    std::snprintf(error->message, sizeof error->message, "out of memory");
    return false;
  }
  png_infop info = png_create_info_struct(png);
  if (!info) {
    png_destroy_read_struct(&png, nullptr, nullptr);
    std::snprintf(error->message, sizeof error->message, "out of memory");
    return false;
  }
  png_set_read_fn(png, &src, png_read_bytes);
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_read_struct(&png, &info, nullptr);
    return false;
  }
  png_set_user_limits(png, static_cast<png_uint_32>(kSceneImageMaxSide), static_cast<png_uint_32>(kSceneImageMaxSide));
  png_read_info(png, info);
  const int colour = png_get_color_type(png, info);
  if (png_get_image_width(png, info) != static_cast<png_uint_32>(width) ||
      png_get_image_height(png, info) != static_cast<png_uint_32>(height) || png_get_bit_depth(png, info) != 8)
    png_error(png, "the decoder reads another size or bit depth than the header");
  if (colour == PNG_COLOR_TYPE_PALETTE) png_set_palette_to_rgb(png);
  if ((colour & PNG_COLOR_MASK_COLOR) == 0) png_set_gray_to_rgb(png);
  if (colour & PNG_COLOR_MASK_ALPHA) png_set_strip_alpha(png);
  png_read_update_info(png, info);
  if (png_get_rowbytes(png, info) != static_cast<size_t>(width) * 3)
    png_error(png, "the decoder does not give RGB rows");
  for (int64_t y = 0; y < height; ++y) {
    png_read_row(png, row, nullptr);
    take(ctx, y, row);
  }
  png_read_end(png, nullptr);
  png_destroy_read_struct(&png, &info, nullptr);
  return true;
}

bool jpeg_decode(const std::string& bytes, int64_t width, int64_t height, uint8_t* row, RowSink take, void* ctx,
                 CodecError* error) {
  jpeg_decompress_struct cinfo;
  codec::JpegErrors jerr;
  cinfo.err = codec::jpeg_errors(&jerr, error);
  if (setjmp(jerr.jump)) {
    jpeg_destroy_decompress(&cinfo);
    return false;
  }
  jpeg_create_decompress(&cinfo);
  jpeg_mem_src(&cinfo, reinterpret_cast<const unsigned char*>(bytes.data()), static_cast<unsigned long>(bytes.size()));
  jpeg_read_header(&cinfo, TRUE);
  cinfo.out_color_space = JCS_RGB;
  jpeg_start_decompress(&cinfo);
  bool ok = cinfo.output_width == static_cast<JDIMENSION>(width) &&
            cinfo.output_height == static_cast<JDIMENSION>(height) && cinfo.output_components == 3;
  if (!ok) std::snprintf(error->message, sizeof error->message, "the decoder reads another size than the header");
  for (int64_t y = 0; ok && y < height; ++y) {
    JSAMPROW rows[1] = {row};
    ok = jpeg_read_scanlines(&cinfo, rows, 1) == 1;
    if (!ok) std::snprintf(error->message, sizeof error->message, "the image data ends early");
    if (ok) take(ctx, y, row);
  }
  if (!ok) {
    jpeg_destroy_decompress(&cinfo);
    return false;
  }
  jpeg_finish_decompress(&cinfo);
  jpeg_destroy_decompress(&cinfo);
  return true;
}

// The rows of a decoded image into a SceneImage: RGB as decoded, or a mask's 0/1 from the first
// channel (red, or the grey value).
struct ImageSink {
  SceneImage* img = nullptr;
  bool mask = false;
  static void take(void* ctx, int64_t y, const uint8_t* row) {
    const ImageSink* s = static_cast<const ImageSink*>(ctx);
    const size_t w = static_cast<size_t>(s->img->width);
    if (s->mask) {
      uint8_t* out = s->img->pixels.data() + static_cast<size_t>(y) * w;
      for (size_t x = 0; x < w; ++x) out[x] = row[3 * x] > 127 ? 1 : 0;
    } else {
      std::memcpy(s->img->pixels.data() + static_cast<size_t>(y) * w * 3, row, w * 3);
    }
  }
};

// The extension in lower case with its dot ("" when none).
std::string lower_extension(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  const size_t dot = path.find_last_of('.');
  if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) return "";
  std::string e = path.substr(dot);
  for (char& c : e) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return e;
}

// The first of <base>.png, <base>.jpg, <base>.jpeg that exists, or "".
std::string find_image(const std::string& base) {
  for (const char* ext : {".png", ".jpg", ".jpeg"}) {
    if (entry_exists(base + ext)) return base + ext;
  }
  return "";
}

// A whole number in 1..32768 (width, height).
int64_t image_side(const JsonValue& v, const std::string& what) {
  const double x = v.number(what);
  if (!(x >= 1 && x <= static_cast<double>(kSceneImageMaxSide)) || x != std::floor(x))
    throw Error(what + " = " + v.number_text(what) + " is not a whole number in 1..32768");
  return static_cast<int64_t>(x);
}

// A JSON number as float32; refuses one that is finite as a double but not as a float (1e39).
float f32_value(const JsonValue& v, const std::string& what) {
  const float f = static_cast<float>(v.number(what));
  if (!std::isfinite(f)) throw Error(what + " = " + v.number_text(what) + " is not finite as float32");
  return f;
}

}  // namespace

std::string read_scene_file(const std::string& path, size_t max_bytes) {
  struct stat st {};
  // stat follows links: the checks are about what would be read.
  if (::stat(path.c_str(), &st) != 0) {
    const int e = errno;
    struct stat lst {};
    if (e == ELOOP) throw Error(path + ": symbolic link loop (too many levels of symbolic links)");
    if (e == ENOENT && ::lstat(path.c_str(), &lst) == 0 && S_ISLNK(lst.st_mode))
      throw Error(path + ": dangling symbolic link (its target does not exist)");
    if (e == ENOENT) throw Error(path + ": no such file");
    throw Error(path + ": cannot open (" + std::strerror(e) + ")");
  }
  // Before opening: opening a device or a FIFO may block or have effects of its own.
  if (!S_ISREG(st.st_mode)) throw Error(path + ": is " + file_type_name(st.st_mode) + ", not a regular file");
  auto too_big = [&](uint64_t n) {
    throw Error(path + ": is " + std::to_string(n) + " bytes, more than the limit of " + std::to_string(max_bytes) +
                " bytes for this file");
  };
  if (static_cast<uint64_t>(st.st_size) > max_bytes) too_big(static_cast<uint64_t>(st.st_size));
  // O_NONBLOCK: should the entry have been replaced by a FIFO since the stat, open does not wait
  // for a writer; fstat on the descriptor then checks what was actually opened.
  Fd f;
  f.fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC | O_NOCTTY);
  if (f.fd < 0) throw Error(path + ": cannot open (" + std::strerror(errno) + ")");
  if (::fstat(f.fd, &st) != 0) throw Error(path + ": cannot stat (" + std::strerror(errno) + ")");
  if (!S_ISREG(st.st_mode)) throw Error(path + ": is " + file_type_name(st.st_mode) + ", not a regular file");
  if (static_cast<uint64_t>(st.st_size) > max_bytes) too_big(static_cast<uint64_t>(st.st_size));
  // Reads to the end but never more than one byte past the limit, so a file that grows while it
  // is read is refused too.
  std::string out(static_cast<size_t>(st.st_size), '\0');
  size_t have = 0;
  for (;;) {
    if (have == out.size()) {
      if (out.size() > max_bytes) too_big(out.size());
      out.resize(std::min(max_bytes + 1, std::max<size_t>(out.size() * 2, 4096)));
    }
    const ssize_t n = ::read(f.fd, &out[have], out.size() - have);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw Error(path + ": read error (" + std::strerror(errno) + ")");
    }
    if (n == 0) break;
    have += static_cast<size_t>(n);
  }
  if (have > max_bytes) too_big(have);
  out.resize(have);
  return out;
}

SceneImage read_scene_image(const std::string& path, SceneImageKind kind, int64_t width,
                            int64_t height) {
  const bool mask = kind == SceneImageKind::mask;
  if (!mask && (width < 1 || height < 1 || width > kSceneImageMaxSide || height > kSceneImageMaxSide))
    throw Error(path + ": the expected image size " + std::to_string(width) + " x " + std::to_string(height) +
                " is outside 1..32768");
  const std::string ext = lower_extension(path);
  const bool png = ext == ".png";
  if (!png && (mask || (ext != ".jpg" && ext != ".jpeg")))
    throw Error(path + ": " +
                (mask ? "a drivable mask must be a .png file" : "an image must be a .png, .jpg or .jpeg file"));
  const std::string bytes = read_scene_file(path, kSceneImageMaxBytes);
  const ImageHeader h = png ? check_png(bytes, path) : check_jpeg(bytes, path);
  // The size decides before any pixel is decoded: a small file may declare a huge image.
  if (!mask && (h.width != width || h.height != height))
    throw Error(path + ": image is " + std::to_string(h.width) + " x " + std::to_string(h.height) +
                ", the calibration says " + std::to_string(width) + " x " + std::to_string(height));
  if (mask && (h.width > kSceneImageMaxSide || h.height > kSceneImageMaxSide ||
               h.width * h.height > kSceneMaskMaxPixels))
    throw Error(path + ": mask is " + std::to_string(h.width) + " x " + std::to_string(h.height) +
                ", more than the limit of 32768 per side and " + std::to_string(kSceneMaskMaxPixels) + " pixels");
  std::string critical;  // the PNG without its ancillary chunks, when it has any
  if (png) {
    const uint64_t stride = 1 + static_cast<uint64_t>(h.width) * static_cast<uint64_t>(h.channels);
    InflateCheck(bytes, h.idat, static_cast<uint64_t>(h.height), stride, path).run();
    // The decoder gets the critical chunks only: decoding to 8-bit RGB uses nothing else (no
    // gamma, colour profile, transparency or orientation is applied), and libpng would print
    // warnings about malformed ancillary chunks.
    if (h.ancillary) {
      critical.reserve(8 + 25 + (h.plte_end - h.plte_begin) + (h.idat_end - h.idat_begin) + 12);
      critical.append(bytes, 0, 33);  // the signature and IHDR
      critical.append(bytes, h.plte_begin, h.plte_end - h.plte_begin);
      critical.append(bytes, h.idat_begin, h.idat_end - h.idat_begin);
      critical.append(bytes, bytes.size() - 12, 12);  // IEND, always last
    }
  }
  if (!png) JpegScanCheck(bytes, path).run();
  const std::string& encoded = critical.empty() ? bytes : critical;
  SceneImage img;
  img.path = path;
  img.width = h.width;
  img.height = h.height;
  img.channels = mask ? 1 : 3;
  img.pixels.resize(static_cast<size_t>(h.width * h.height * img.channels));
  std::vector<uint8_t> row(static_cast<size_t>(h.width) * 3);
  ImageSink sink;
  sink.img = &img;
  sink.mask = mask;
  CodecError error;
  const bool ok = png ? png_decode(encoded, h.width, h.height, row.data(), ImageSink::take, &sink, &error)
                      : jpeg_decode(encoded, h.width, h.height, row.data(), ImageSink::take, &sink, &error);
  if (!ok) throw Error(path + ": cannot decode the image (" + (png ? "libpng: " : "libjpeg: ") + error.message + ")");
  return img;
}

Calibration parse_calibration(const std::string& text, const std::string& source) {
  const JsonValue doc = JsonValue::parse(text, source);
  Calibration cal;
  for (const JsonValue& c : doc.at("cameras", source).array(source + ": cameras")) {
    CameraCalibration cc;
    cc.name = c.at("name", source + ": a camera").str(source + ": camera name");
    const std::string what = source + ": camera " + cc.name + ": ";
    cc.width = image_side(c.at("width", what), what + "width");
    cc.height = image_side(c.at("height", what), what + "height");
    auto matrix = [&](const char* key, float* out) {
      const std::vector<JsonValue>& rows = c.at(key, what).array(what + key);
      if (rows.size() != 3) throw Error(what + key + " must have 3 rows, not " + std::to_string(rows.size()));
      for (size_t r = 0; r < 3; ++r) {
        const std::string row = what + key + "[" + std::to_string(r) + "]";
        const std::vector<JsonValue>& vals = rows[r].array(row);
        if (vals.size() != 3) throw Error(row + " must have 3 numbers, not " + std::to_string(vals.size()));
        for (size_t j = 0; j < 3; ++j) out[r * 3 + j] = f32_value(vals[j], row + "[" + std::to_string(j) + "]");
      }
    };
    matrix("intrinsics", cc.K);
    matrix("rotation_c2e", cc.R_c2e);
    const std::vector<JsonValue>& t = c.at("translation_c2e", what).array(what + "translation_c2e");
    if (t.size() != 3) throw Error(what + "translation_c2e must have 3 numbers, not " + std::to_string(t.size()));
    for (size_t j = 0; j < 3; ++j)
      cc.t_c2e[j] = f32_value(t[j], what + "translation_c2e[" + std::to_string(j) + "]");
    cal.cameras.push_back(cc);
  }
  validate_calibration(cal, source);
  return cal;
}

std::array<float, 32> parse_ego_status(const std::string& text, const std::string& source,
                                       std::string* command) {
  const JsonValue doc = JsonValue::parse(text, source);
  std::vector<const JsonValue*> frames = {&doc.at("current", source)};
  const std::vector<JsonValue>& history = doc.at("history", source).array(source + ": history");
  if (history.size() != 3)
    throw Error(source + ": history must have exactly 3 frames, not " + std::to_string(history.size()));
  for (const JsonValue& h : history) frames.push_back(&h);
  std::array<float, 32> ego{};
  for (size_t f = 0; f < 4; ++f) {
    const std::string what = source + ": " + (f == 0 ? "current" : "history[" + std::to_string(f - 1) + "]");
    const std::string& cmd = frames[f]->at("command", what).str(what + ".command");
    int ci = -1;
    for (int i = 0; i < kNavigationCommands; ++i)
      if (cmd == kNavigationCommandNames[i]) ci = i;
    if (ci < 0) throw Error(what + ".command: unknown command '" + cmd + "' (left, straight, right or unknown)");
    if (f == 0 && command) *command = cmd;
    float* o = ego.data() + f * kEgoFrameValues;
    o[ci] = 1.0f;
    const char* keys[2] = {"velocity", "acceleration"};
    for (int k = 0; k < 2; ++k) {
      const std::string field = what + "." + keys[k];
      const std::vector<JsonValue>& xy = frames[f]->at(keys[k], what).array(field);
      if (xy.size() != 2) throw Error(field + " must have 2 numbers, not " + std::to_string(xy.size()));
      for (int j = 0; j < 2; ++j) {
        const std::string at = field + "[" + std::to_string(j) + "]";
        const JsonValue& x = xy[static_cast<size_t>(j)];
        const float v = f32_value(x, at);
        // The limits are runtime/input_limits.h's (the planner's too), here with the field's name.
        const std::string why = check_ego_field(2 * k + j, v);
        if (!why.empty()) throw Error(at + " = " + x.number_text(at) + " " + why);
        o[4 + 2 * k + j] = v;
      }
    }
  }
  const std::string why = check_ego_status(ego.data());
  if (!why.empty()) throw Error(source + ": " + why);
  return ego;
}

Scene load_scene(const std::string& dir, const std::vector<std::string>& cameras, bool read_masks) {
  Scene s;
  s.dir = dir;
  s.calibration = parse_calibration(read_scene_file(dir + "/calibration.json", kSceneJsonMaxBytes),
                                    dir + "/calibration.json");
  s.ego_status = parse_ego_status(read_scene_file(dir + "/ego.json", kSceneJsonMaxBytes), dir + "/ego.json",
                                  &s.command);
  for (const std::string& cam : cameras) {
    const CameraCalibration* cc = s.calibration.find(cam);
    if (!cc) throw Error(dir + "/calibration.json: no camera '" + cam + "' (the model uses it)");
    const std::string path = find_image(dir + "/cameras/" + cam);
    if (path.empty()) throw Error(dir + "/cameras: no image for camera '" + cam + "' (" + cam + ".png or .jpg)");
    s.images[cam] = read_scene_image(path, SceneImageKind::camera, cc->width, cc->height);
    // Only when asked: a mask the run does not use must not decide whether the scene loads.
    const std::string mask = dir + "/drivable/" + cam + ".png";
    if (read_masks && entry_exists(mask)) s.drivable_masks[cam] = read_scene_image(mask, SceneImageKind::mask);
  }
  return s;
}

std::vector<std::string> model_cameras(const ModelFile& model, bool e2e, bool vla) {
  std::vector<std::string> cams;
  auto add = [&](const std::string& c) {
    if (std::find(cams.begin(), cams.end(), c) == cams.end()) cams.push_back(c);
  };
  const bool diffvla = model.get_string("diffvla_pp.graph") == "diffvla_pp";
  if (diffvla && e2e && model_has_branch(model, "e2e")) {
    for (const std::string& c : model.get_string_array("diffvla_pp.e2e.cameras")) add(c);
    add(model.get_string("diffvla_pp.e2e.drivable.camera"));
  }
  if (diffvla && vla && model_has_branch(model, "vla"))
    for (const std::string& c : model.get_string_array("diffvla_pp.vla.cameras")) add(c);
  return cams;
}

void bind_scene(Session& session, const Scene& scene) {
  for (const std::string& name : session.input_names()) {
    TensorRef in = session.input(name);
    if (name == "ego_status") {
      if (in.nbytes() != sizeof(float) * scene.ego_status.size())
        throw Error("the plan's ego_status has " + std::to_string(in.numel()) + " values, a scene gives 32");
      std::copy(scene.ego_status.begin(), scene.ego_status.end(), in.f32());
    } else if (name.rfind("image.", 0) == 0) {
      const std::string cam = name.substr(6);
      auto it = scene.images.find(cam);
      if (it == scene.images.end()) throw Error("scene " + scene.dir + " has no image for camera " + cam);
      if (it->second.pixels.size() != in.nbytes())
        throw Error(it->second.path + ": " + std::to_string(it->second.pixels.size()) +
                    " bytes, the plan's input " + name + " takes " + std::to_string(in.nbytes()));
      std::copy(it->second.pixels.begin(), it->second.pixels.end(), static_cast<uint8_t*>(in.data));
    } else if (name == "drivable_mask") {
      const std::string cam = session.model().get_string("diffvla_pp.e2e.drivable.camera");
      auto it = scene.drivable_masks.find(cam);
      if (it == scene.drivable_masks.end())
        throw Error("the plan takes a drivable mask but scene " + scene.dir + " has no drivable/" + cam + ".png");
      const SceneImage& m = it->second;
      if (m.pixels.size() != in.nbytes())
        throw Error(m.path + ": mask size differs from the plan's drivable_mask input");
      std::copy(m.pixels.begin(), m.pixels.end(), static_cast<uint8_t*>(in.data));
    } else if (name == "vla.trajectory" || name == "vla.available") {
      continue;  // the asynchronous planner binds these (runtime/planner.h)
    } else {
      throw Error("the plan has an input '" + name + "' that a scene does not provide");
    }
  }
}

}  // namespace dvr
