// Bytes from outside (job files and names, board replies) into JSON. nlohmann::json throws
// type_error.316 when it dumps a string that is not UTF-8, so every JSON text the host writes
// (API answers, the journal, the validation store) goes through dump_json(): valid UTF-8 is
// written as it is, and each byte of an ill-formed sequence becomes the four characters \xNN,
// so an operator still sees which byte of which line was wrong. A literal `\x` in the input
// is left as it is (the escape is for reading, not for decoding back).
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

namespace trunnion::host {

// Whether `text` is well-formed UTF-8 (RFC 3629: no overlong forms, no surrogates, nothing
// past U+10FFFF), exactly what nlohmann::json accepts.
bool is_utf8(std::string_view text);

// `text` with every byte that is not part of a well-formed UTF-8 sequence written as \xNN.
std::string escape_invalid_utf8(std::string_view text);

// `value` with every string and object key passed through escape_invalid_utf8.
template <class Json>
Json escape_json_strings(const Json& value) {
  if (value.is_string()) {
    const auto& text = value.template get_ref<const typename Json::string_t&>();
    return is_utf8(text) ? value : Json(escape_invalid_utf8(text));
  }
  if (value.is_array()) {
    Json out = Json::array();
    for (const Json& item : value) out.push_back(escape_json_strings(item));
    return out;
  }
  if (value.is_object()) {
    Json out = Json::object();
    for (auto it = value.begin(); it != value.end(); ++it) {
      out[escape_invalid_utf8(it.key())] = escape_json_strings(it.value());
    }
    return out;
  }
  return value;
}

// The JSON text of `value`; never throws: strings that are not UTF-8 are escaped (above).
template <class Json>
std::string dump_json(const Json& value, int indent = -1) {
  try {
    return value.dump(indent);
  } catch (const nlohmann::json::type_error&) {
    return escape_json_strings(value).dump(indent);
  }
}

}  // namespace trunnion::host
