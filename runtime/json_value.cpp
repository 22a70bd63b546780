#include "runtime/json_value.h"

#include <cmath>
#include <cstdlib>

#include "kernels/core/error.h"

namespace dvr {

class JsonParser {
 public:
  JsonParser(const std::string& text, const std::string& source) : t_(text), src_(source) {}

  JsonValue document() {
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
    if (depth > 64) fail("nesting is too deep");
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
      for (;;) {
        skip_ws();
        if (p_ >= t_.size() || t_[p_] != '"') fail("expected a member name in quotes");
        std::string key = string_body();
        for (const auto& m : v.members_)
          if (m.first == key) fail("member '" + key + "' appears twice");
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
      const char* begin = t_.c_str() + p_;
      char* end = nullptr;
      v.n_ = std::strtod(begin, &end);
      if (end == begin || !std::isfinite(v.n_)) fail("malformed number");
      p_ += static_cast<size_t>(end - begin);
      v.type_ = JsonValue::Type::number;
      return v;
    }
    fail(std::string("unexpected character '") + c + "'");
  }
  std::string string_body() {
    ++p_;  // opening quote
    std::string out;
    while (p_ < t_.size()) {
      const char c = t_[p_++];
      if (c == '"') return out;
      if (static_cast<unsigned char>(c) < 0x20) fail("control character in string");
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
          if (p_ + 4 > t_.size()) fail("short \\u escape");
          const unsigned cp = static_cast<unsigned>(std::strtoul(t_.substr(p_, 4).c_str(), nullptr, 16));
          p_ += 4;
          // Names and commands are ASCII; other code points are kept as UTF-8.
          if (cp < 0x80) {
            out += static_cast<char>(cp);
          } else if (cp < 0x800) {
            out += static_cast<char>(0xC0 | (cp >> 6));
            out += static_cast<char>(0x80 | (cp & 0x3F));
          } else {
            out += static_cast<char>(0xE0 | (cp >> 12));
            out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
            out += static_cast<char>(0x80 | (cp & 0x3F));
          }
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
