#include "runtime/json_value.h"

#include <cctype>
#include <set>
#include <charconv>
#include <cmath>
#include <system_error>

#include "kernels/core/error.h"

namespace dvr {

class JsonParser {
 public:
  static constexpr int kMaxDepth = 64;
  JsonParser(const std::string& text, const std::string& source) : t_(text), src_(source) {}

  JsonValue document() {
    if (t_.compare(0, 3, "\xEF\xBB\xBF") == 0)
      fail("the file starts with a byte order mark (RFC 8259 JSON text has none)");
    JsonValue v = value(0);
    skip_ws();
    if (p_ != t_.size()) fail("unexpected text after the JSON value");
    return v;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    size_t line = 1, col = 1;
    for (size_t i = 0; i < p_ && i < t_.size(); ++i) {
      if (t_[i] == '\n') {
        ++line;
        col = 1;
      } else {
        ++col;
      }
    }
    throw Error(src_ + ":" + std::to_string(line) + ":" + std::to_string(col) + ": " + what);
  }
  void skip_ws() {
    while (p_ < t_.size() && (t_[p_] == ' ' || t_[p_] == '\t' || t_[p_] == '\n' || t_[p_] == '\r')) ++p_;
  }
  bool literal(const char* word) {
    const std::string w(word);
    if (t_.compare(p_, w.size(), w) == 0) {
      p_ += w.size();
      return true;
    }
    return false;
  }
  JsonValue value(int depth) {
    // Each level is a recursive call: the cap keeps a hostile file from overflowing the stack.
    if (depth > kMaxDepth) fail("nesting is deeper than " + std::to_string(kMaxDepth) + " levels");
    skip_ws();
    if (p_ >= t_.size()) fail("unexpected end of file");
    JsonValue v;
    const char c = t_[p_];
    if (c == '{') {
      v.type_ = JsonValue::Type::object;
      ++p_;
      skip_ws();
      if (p_ < t_.size() && t_[p_] == '}') {
        ++p_;
        return v;
      }
      std::set<std::string> keys;  // a set: a linear scan per member is quadratic in the member count
      for (;;) {
        skip_ws();
        if (p_ >= t_.size() || t_[p_] != '"') fail("expected a member name in quotes");
        const size_t key_at = p_;
        std::string key = string_body();
        if (!keys.insert(key).second) {
          p_ = key_at;
          fail("member '" + key + "' appears twice");
        }
        skip_ws();
        if (p_ >= t_.size() || t_[p_] != ':') fail("expected ':' after member name");
        ++p_;
        v.members_.emplace_back(std::move(key), value(depth + 1));
        skip_ws();
        if (p_ < t_.size() && t_[p_] == ',') {
          ++p_;
          continue;
        }
        if (p_ < t_.size() && t_[p_] == '}') {
          ++p_;
          return v;
        }
        fail("expected ',' or '}' in object");
      }
    }
    if (c == '[') {
      v.type_ = JsonValue::Type::array;
      ++p_;
      skip_ws();
      if (p_ < t_.size() && t_[p_] == ']') {
        ++p_;
        return v;
      }
      for (;;) {
        v.items_.push_back(value(depth + 1));
        skip_ws();
        if (p_ < t_.size() && t_[p_] == ',') {
          ++p_;
          continue;
        }
        if (p_ < t_.size() && t_[p_] == ']') {
          ++p_;
          return v;
        }
        fail("expected ',' or ']' in array");
      }
    }
    if (c == '"') {
      v.type_ = JsonValue::Type::string;
      v.s_ = string_body();
      return v;
    }
    if (literal("true")) {
      v.type_ = JsonValue::Type::boolean;
      v.b_ = true;
      return v;
    }
    if (literal("false")) {
      v.type_ = JsonValue::Type::boolean;
      return v;
    }
    if (literal("null")) return v;
    if (c == '-' || (c >= '0' && c <= '9')) {
      number(&v);
      return v;
    }
    if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7F)
      fail("unexpected byte 0x" + hex2(static_cast<unsigned char>(c)));
    fail(std::string("unexpected character '") + c + "'");
  }
  static std::string hex2(unsigned b) {
    const char* d = "0123456789ABCDEF";
    return std::string{d[b >> 4], d[b & 15]};
  }
  bool digit_at(size_t i) const { return i < t_.size() && t_[i] >= '0' && t_[i] <= '9'; }
  // RFC 8259 section 6: -? (0 | [1-9][0-9]*) (. [0-9]+)? ([eE] [+-]? [0-9]+)?. Anything else (hex,
  // leading zeros, '+', '.5', '5.', '1e') is refused rather than read by a laxer library parser.
  void number(JsonValue* v) {
    const size_t begin = p_;
    if (t_[p_] == '-') ++p_;
    if (!digit_at(p_)) fail("malformed number: a digit must follow '-'");
    if (t_[p_] == '0') {
      ++p_;
      if (digit_at(p_)) fail("malformed number: leading zero");
    } else {
      while (digit_at(p_)) ++p_;
    }
    if (p_ < t_.size() && t_[p_] == '.') {
      ++p_;
      if (!digit_at(p_)) fail("malformed number: digits must follow '.'");
      while (digit_at(p_)) ++p_;
    }
    if (p_ < t_.size() && (t_[p_] == 'e' || t_[p_] == 'E')) {
      ++p_;
      if (p_ < t_.size() && (t_[p_] == '+' || t_[p_] == '-')) ++p_;
      if (!digit_at(p_)) fail("malformed number: the exponent needs digits");
      while (digit_at(p_)) ++p_;
    }
    // A letter, '.', 'x' or '+' right after the number is part of a malformed one (0x8, 1.2.3).
    if (p_ < t_.size() && (std::isalnum(static_cast<unsigned char>(t_[p_])) || t_[p_] == '.' ||
                           t_[p_] == '+' || t_[p_] == '-')) {
      p_ = begin;
      fail("malformed number");
    }
    const char* first = t_.data() + begin;
    const char* last = t_.data() + p_;
    // from_chars: locale independent (strtod would read "8,0" under a German locale).
    const std::from_chars_result r = std::from_chars(first, last, v->n_);
    if (r.ec != std::errc() || r.ptr != last || !std::isfinite(v->n_)) {
      p_ = begin;
      fail("number " + std::string(first, last) + " is out of the range of a double");
    }
    v->s_.assign(first, last);
    v->type_ = JsonValue::Type::number;
  }
  unsigned hex4() {
    if (p_ + 4 > t_.size()) fail("\\u needs 4 hex digits");
    unsigned cp = 0;
    for (int i = 0; i < 4; ++i) {
      const char h = t_[p_];
      unsigned d;
      if (h >= '0' && h <= '9') d = static_cast<unsigned>(h - '0');
      else if (h >= 'a' && h <= 'f') d = static_cast<unsigned>(h - 'a' + 10);
      else if (h >= 'A' && h <= 'F') d = static_cast<unsigned>(h - 'A' + 10);
      else fail("\\u needs 4 hex digits");
      cp = cp * 16 + d;
      ++p_;
    }
    return cp;
  }
  static void put_utf8(std::string& out, unsigned cp) {
    if (cp < 0x80) {
      out += static_cast<char>(cp);
    } else if (cp < 0x800) {
      out += static_cast<char>(0xC0 | (cp >> 6));
      out += static_cast<char>(0x80 | (cp & 0x3F));
    } else if (cp < 0x10000) {
      out += static_cast<char>(0xE0 | (cp >> 12));
      out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
      out += static_cast<char>(0x80 | (cp & 0x3F));
    } else {
      out += static_cast<char>(0xF0 | (cp >> 18));
      out += static_cast<char>(0x80 | ((cp >> 12) & 0x3F));
      out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
      out += static_cast<char>(0x80 | (cp & 0x3F));
    }
  }
  // One UTF-8 encoded character starting at p_ (its lead byte >= 0x80), copied to out; overlong
  // forms, encoded surrogates and code points above U+10FFFF are refused (RFC 3629).
  void utf8_char(std::string& out) {
    const unsigned char b0 = static_cast<unsigned char>(t_[p_]);
    int n = 0;
    unsigned cp = 0, min = 0;
    if (b0 >= 0xC2 && b0 <= 0xDF) { n = 1; cp = b0 & 0x1Fu; min = 0x80; }
    else if (b0 >= 0xE0 && b0 <= 0xEF) { n = 2; cp = b0 & 0x0Fu; min = 0x800; }
    else if (b0 >= 0xF0 && b0 <= 0xF4) { n = 3; cp = b0 & 0x07u; min = 0x10000; }
    else fail("invalid UTF-8 byte 0x" + hex2(b0) + " in string");
    if (p_ + static_cast<size_t>(n) >= t_.size()) fail("truncated UTF-8 sequence in string");
    for (int i = 1; i <= n; ++i) {
      const unsigned char b = static_cast<unsigned char>(t_[p_ + static_cast<size_t>(i)]);
      if ((b & 0xC0) != 0x80) fail("invalid UTF-8 sequence in string");
      cp = (cp << 6) | (b & 0x3Fu);
    }
    if (cp < min || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) fail("invalid UTF-8 sequence in string");
    out.append(t_, p_, static_cast<size_t>(n) + 1);
    p_ += static_cast<size_t>(n) + 1;
  }
  std::string string_body() {
    ++p_;  // opening quote
    std::string out;
    while (p_ < t_.size()) {
      const char c = t_[p_];
      if (c == '"') {
        ++p_;
        return out;
      }
      if (static_cast<unsigned char>(c) < 0x20) fail("control character 0x" + hex2(static_cast<unsigned char>(c)) + " in string (escape it)");
      if (static_cast<unsigned char>(c) >= 0x80) {
        utf8_char(out);
        continue;
      }
      ++p_;
      if (c != '\\') {
        out += c;
        continue;
      }
      if (p_ >= t_.size()) break;
      const char e = t_[p_++];
      switch (e) {
        case '"': out += '"'; break;
        case '\\': out += '\\'; break;
        case '/': out += '/'; break;
        case 'b': out += '\b'; break;
        case 'f': out += '\f'; break;
        case 'n': out += '\n'; break;
        case 'r': out += '\r'; break;
        case 't': out += '\t'; break;
        case 'u': {
          unsigned cp = hex4();
          if (cp >= 0xDC00 && cp <= 0xDFFF) fail("lone low surrogate \\u escape");
          if (cp >= 0xD800 && cp <= 0xDBFF) {
            // A high surrogate must be followed by an escaped low one; together one code point.
            if (p_ + 2 > t_.size() || t_[p_] != '\\' || t_[p_ + 1] != 'u') fail("lone high surrogate \\u escape");
            p_ += 2;
            const unsigned lo = hex4();
            if (lo < 0xDC00 || lo > 0xDFFF) fail("high surrogate \\u escape not followed by a low one");
            cp = 0x10000 + ((cp - 0xD800) << 10) + (lo - 0xDC00);
          }
          put_utf8(out, cp);
          break;
        }
        default: fail(std::string("unknown escape '\\") + e + "'");
      }
    }
    fail("unterminated string");
  }

  const std::string& t_;
  const std::string& src_;
  size_t p_ = 0;
};

JsonValue JsonValue::parse(const std::string& text, const std::string& source) {
  return JsonParser(text, source).document();
}

namespace {
const char* type_name(JsonValue::Type t) {
  switch (t) {
    case JsonValue::Type::null: return "null";
    case JsonValue::Type::boolean: return "a boolean";
    case JsonValue::Type::number: return "a number";
    case JsonValue::Type::string: return "a string";
    case JsonValue::Type::array: return "an array";
    case JsonValue::Type::object: return "an object";
  }
  return "?";
}
[[noreturn]] void wrong(const std::string& what, JsonValue::Type want, JsonValue::Type got) {
  throw Error(what + " must be " + type_name(want) + ", not " + type_name(got));
}
}  // namespace

double JsonValue::number(const std::string& what) const {
  if (type_ != Type::number) wrong(what, Type::number, type_);
  return n_;
}
const std::string& JsonValue::number_text(const std::string& what) const {
  if (type_ != Type::number) wrong(what, Type::number, type_);
  return s_;
}
const std::string& JsonValue::str(const std::string& what) const {
  if (type_ != Type::string) wrong(what, Type::string, type_);
  return s_;
}
const std::vector<JsonValue>& JsonValue::array(const std::string& what) const {
  if (type_ != Type::array) wrong(what, Type::array, type_);
  return items_;
}
const JsonValue* JsonValue::find(const std::string& key, const std::string& what) const {
  if (type_ != Type::object) wrong(what, Type::object, type_);
  for (const auto& m : members_)
    if (m.first == key) return &m.second;
  return nullptr;
}
const JsonValue& JsonValue::at(const std::string& key, const std::string& what) const {
  const JsonValue* v = find(key, what);
  if (!v) throw Error(what + " has no '" + key + "'");
  return *v;
}
std::vector<double> JsonValue::numbers(size_t n, const std::string& what) const {
  const std::vector<JsonValue>& a = array(what);
  if (a.size() != n)
    throw Error(what + " must have " + std::to_string(n) + " numbers, not " + std::to_string(a.size()));
  std::vector<double> out;
  for (size_t i = 0; i < n; ++i) out.push_back(a[i].number(what + "[" + std::to_string(i) + "]"));
  return out;
}

}  // namespace dvr
