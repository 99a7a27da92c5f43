// What both evaluators share (paper Appendix C "Metrics and scoring"): the answer normalisation
// an exact-answer scorer needs to be fair to every model's answer style, JSON extraction from raw
// model text, JSONL reading with line numbers, and the input-problem type both report.
//
// Normalised answers are canonical strings: two answers are equal exactly when their keys are.
// Keys are also what the reports print, so a reader sees what the scorer compared.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "builder/layers/conditions.h"

namespace covlm::eval {

// One bad input: where it is and what was expected there.
struct InputProblem {
  std::string file;
  int line = 0;  // 1-based JSONL line; 0 when the problem is not on one line (unreadable file)
  std::string field;
  std::string expected;
};
// "file:line: field 'x': expected ..."
std::string describe(const InputProblem& p);

// Thrown when input cannot be scored. Carries every problem found, not only the first, so a
// user fixes a file in one pass; what() lists them.
struct InputError : std::runtime_error {
  explicit InputError(std::vector<InputProblem> problems);
  std::vector<InputProblem> problems;
};

struct JsonlRow {
  int line = 0;  // 1-based
  nlohmann::json value;
};
// Splits JSONL text into objects. Blank lines are skipped (an editor's trailing newline is not
// an error); a line that is not a JSON object is a problem and is left out.
std::vector<JsonlRow> parse_jsonl(std::string_view text, const std::string& file,
                                  std::vector<InputProblem>& problems);
// Whole file as bytes; throws InputError (line 0) when it cannot be read.
std::string read_text_file(const std::filesystem::path& path);

// The roadside-input conditions (paper §5 "Effect of roadside observations"), shared by CDQA and
// CP, in report order: the names of the one condition table.
inline constexpr const std::array<std::string_view, 4>& kConditions = covlm::kConditionNames;
// The public code's name for the matched roadside image (its structured prediction exports and
// its dataset's infra_condition): read as "valid".
inline constexpr std::string_view kPublicValidCondition = "normal";
// "ego-only", "Ego_Only", "ego only" -> "ego_only"; "normal" -> "valid"; nullopt if not one of
// the four (or "normal").
std::optional<std::string> normalize_condition(std::string_view condition);
// Lower-cased, ' ' and '-' read as '_', trimmed of '_': how keys and ids written by models or
// people are compared ("Ego-view prediction" -> "ego_view_prediction").
std::string normalize_key(std::string_view key);

// ASCII lower-case, whitespace runs collapsed to one space, trimmed, trailing periods removed:
// the comparison form of free text ("  B. Farther. " -> "b. farther").
std::string fold_text(std::string_view s);

// The first JSON object in raw model text for which `wanted` holds: inside a ``` or ```json
// fence first, then any balanced {...} in the text (string-aware brace matching), outermost
// first, so prose around the object or an echoed prompt does not hide it.
std::optional<nlohmann::json> extract_json_object(
    std::string_view text, const std::function<bool(const nlohmann::json&)>& wanted);

// A multiple-choice option split into its letter ("A. Closer" -> 'A', "closer"). Options
// without a letter prefix ("Yes", "Low") have letter 0 and match by text only.
struct ParsedOption {
  char letter = 0;          // 'A'..'Z' or 0
  std::string text_folded;  // fold_text of the text after the letter
};
std::vector<ParsedOption> parse_options(const std::vector<std::string>& options);

// Option answers match by letter ("B", "B.", "(B)", "B)", "b") or by text ("Farther",
// "B. Farther", "(B) Farther", case- and space-insensitive, trailing period ok). A letter with
// text must name the same option ("B. Closer" matches nothing). Key: the option's folded text,
// so "B" and "Farther" give the same key "farther". With no options, the key is the folded
// answer text itself (the diagnostics' Yes/No when a reference row lists no options).
std::optional<std::string> normalize_option_answer(const nlohmann::json& answer,
                                                   const std::vector<ParsedOption>& options);

// Token lists compared as sets: a JSON list, or a string holding one ("[\"O3\", \"O5\"]",
// "O3, O5", "[O3]", "O3; O5"); each token trimmed of brackets, quotes and angle brackets and
// upper-cased. The empty list, "[]", "none", "n/a" and ["none"] are all the empty set. Key:
// "[O3,O5]" (sorted, unique). null, "", objects and nested lists do not normalise.
std::optional<std::string> normalize_token_list(const nlohmann::json& answer);

// Distances: the one number in "7.3 m" / "7.25" / 7.3 / "about 7.3 metres", rounded to 0.1 m;
// "N/A", "n/a", "NA", "none", "not applicable" are N/A, which matches only N/A. Key: "7.3 m" or
// "N/A". A string with no number, two numbers ("7 or 8 m", "7,3 m") or another unit ("7.3 km")
// does not normalise; a number glued to a letter ("O3") is a token, not a number.
//
// Rounding rule: half away from zero on the DECIMAL value as written, done on the digits, so
// 7.25 -> 7.3, 7.34 -> 7.3, 7.35 -> 7.4, -0.05 -> -0.1. A JSON number is first turned into its
// shortest round-trip decimal (what the writer printed), so binary error cannot move a value
// across the half: 7.15 is stored as 7.1500000000000003..., yet 7.25 and 7.15 are treated as
// written. (Consequence: a literal with more digits than a double holds, such as
// 7.24999999999999999, reads as 7.25 when it arrives as a JSON number, not as a string.)
std::optional<std::string> normalize_distance(const nlohmann::json& answer);

// A decimal literal ("-7.25", ".5", "7.", "2.5e-1") in tenths, rounded as above; nullopt if it
// is not a decimal literal or does not fit in int64.
std::optional<int64_t> decimal_to_tenths(std::string_view literal);
// "7.3 m" from 73.
std::string format_tenths_m(int64_t tenths);

// Rounds for report output so JSON bytes are identical across runs and platforms; never -0.
double round_fixed(double v, int decimals);

}  // namespace covlm::eval
