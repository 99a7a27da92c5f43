// Strict reading of JSON that people write (corrections, decision files): a key given twice in
// one object is refused, where a plain parse would silently keep the last value.
#pragma once

#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace covlm {

// The first key that appears twice in one object of `text`, or "" when none does (or the text
// is not JSON: the caller's own parse reports that).
inline std::string duplicate_json_key(const std::string& text) {
  std::vector<std::set<std::string>> open;
  std::string dup;
  using E = nlohmann::json::parse_event_t;
  const auto cb = [&](int, E event, nlohmann::json& parsed) {
    if (event == E::object_start) open.emplace_back();
    else if (event == E::object_end && !open.empty()) open.pop_back();
    else if (event == E::key && !open.empty() && !open.back().insert(parsed.get<std::string>()).second && dup.empty())
      dup = parsed.get<std::string>();
    return true;
  };
  const nlohmann::json parsed = nlohmann::json::parse(text, cb, /*allow_exceptions=*/false);
  (void)parsed;
  return dup;
}

}  // namespace covlm
