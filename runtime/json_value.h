#pragma once
// A small JSON reader for the files a scene carries (calibration.json, ego.json). Strict RFC 8259
// (docs/SCENE_FORMAT.md "Strict JSON"): the number grammar exactly, the RFC's escapes only (a
// surrogate pair is one code point, a lone surrogate is refused), valid UTF-8, no control
// characters in strings, no duplicate member names, at most 64 levels of nesting, nothing after
// the value. Errors name the file, the line and the column.
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace dvr {

class JsonValue {
 public:
  enum class Type : uint8_t { null, boolean, number, string, array, object };

  // Parses a whole document; throws dvr::Error "<source>:<line>:<col>: ..." on malformed input.
  static JsonValue parse(const std::string& text, const std::string& source);

  Type type() const { return type_; }
  bool is(Type t) const { return type_ == t; }
  // Typed access; throws dvr::Error naming `what` (e.g. "CAM_F0.width") and the expected type.
  double number(const std::string& what) const;
  // A number as written in the file (e.g. "1e39"), for messages about its value.
  const std::string& number_text(const std::string& what) const;
  const std::string& str(const std::string& what) const;
  const std::vector<JsonValue>& array(const std::string& what) const;
  // Member of an object, or nullptr; throws if this is not an object.
  const JsonValue* find(const std::string& key, const std::string& what) const;
  // Member that must exist.
  const JsonValue& at(const std::string& key, const std::string& what) const;
  // An array of exactly n numbers.
  std::vector<double> numbers(size_t n, const std::string& what) const;

 private:
  friend class JsonParser;
  Type type_ = Type::null;
  bool b_ = false;
  double n_ = 0;
  std::string s_;
  std::vector<JsonValue> items_;
  std::vector<std::pair<std::string, JsonValue>> members_;
};

}  // namespace dvr
