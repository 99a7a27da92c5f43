// The four roadside-input conditions of CDQA evaluation (paper §5 "Effect of roadside
// observations"; rules-v2 "Roadside-input conditions"), with their one name table. Adding a
// condition means adding it here; every module that lists, parses or prints conditions reads
// this table. Header-only so the evaluators can use it without linking the builder.
#pragma once

#include <array>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>

namespace covlm {

enum class Condition : unsigned char { Valid, EgoOnly, Blank, Shuffled };

struct ConditionInfo {
  Condition condition;
  std::string_view name;
  bool shows_roadside_image;  // a second image is in the prompt
};

// Report order (valid first; the two "absent" conditions; the shuffled control last).
inline constexpr std::array<ConditionInfo, 4> kConditionTable = {{
    {Condition::Valid, "valid", true},
    {Condition::EgoOnly, "ego_only", false},
    {Condition::Blank, "blank", true},
    {Condition::Shuffled, "shuffled", true},
}};

inline constexpr std::array<std::string_view, 4> kConditionNames = {
    kConditionTable[0].name, kConditionTable[1].name, kConditionTable[2].name, kConditionTable[3].name};

constexpr std::string_view condition_name(Condition c) {
  for (const auto& e : kConditionTable)
    if (e.condition == c) return e.name;
  return "unknown";
}

constexpr std::optional<Condition> parse_condition(std::string_view s) {
  for (const auto& e : kConditionTable)
    if (e.name == s) return e.condition;
  return std::nullopt;
}

// Throws naming `where` and the accepted names: an unknown condition is an error, never a
// silent fallback to one of the four.
inline Condition parse_condition_or_throw(std::string_view s, const std::string& where) {
  if (auto c = parse_condition(s)) return *c;
  std::string names;
  for (const auto& e : kConditionTable) names += (names.empty() ? "" : ", ") + std::string(e.name);
  throw std::runtime_error(where + ": unknown condition '" + std::string(s) + "' (expected one of " + names + ")");
}

}  // namespace covlm
