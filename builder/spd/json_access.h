// Checked access to simdjson DOM values for the SPD reader. Every accessor either stores the
// value or records a Problem (file, JSON path, what was expected and what was found) and
// returns false, so the caller keeps its default and carries on: bad input is never a crash
// and never stops the read.
#pragma once

#include <simdjson.h>

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "builder/spd/types.h"
#include "builder/spd/validate.h"

namespace covlm::spd::json {

// A JSON path built on the stack while descending; rendered to text ("[3].3d_location.x",
// "rotation[1][2]") only when a problem is reported, so the happy path never allocates.
// A child points at its parent: keep the parent alive (a named local) while the child is used.
class Path {
 public:
  Path() = default;  // the document root
  Path key(std::string_view k) const { return Path(this, k, 0, false); }
  Path index(size_t i) const { return Path(this, {}, i, true); }
  std::string str() const;

 private:
  Path(const Path* parent, std::string_view k, size_t i, bool is_index)
      : parent_(parent), key_(k), index_(i), is_index_(is_index) {}
  void append_to(std::string& out) const;

  const Path* parent_ = nullptr;
  std::string_view key_;
  size_t index_ = 0;
  bool is_index_ = false;
};

// `a string "abc"`, `an integer 5`, `a number 1.5`, `an array of 4`, `an object`, `null`.
std::string describe(simdjson::dom::element e);

// Where a document that simdjson rejected goes wrong, found by re-parsing it with nlohmann's SAX
// parser (slow, but only run on bad files): the JSON path being read and nlohmann's message
// with the byte position. Both empty when nlohmann accepts the text.
struct SyntaxErrorLocation {
  std::string path;
  std::string message;
};
SyntaxErrorLocation locate_syntax_error(std::string_view text);

// Collects the problems of one file.
class FileChecker {
 public:
  FileChecker(std::string file, std::vector<Problem>& out) : file_(std::move(file)), out_(&out) {}

  const std::string& file() const { return file_; }
  void problem(const Path& at, std::string message);
  void problem(std::string field, std::string message);
  size_t problem_count() const { return count_; }

  // A member of `obj` (at `obj_path`); a missing key is a problem only when `required`.
  bool member(simdjson::dom::object obj, const Path& obj_path, std::string_view key,
              simdjson::dom::element& out, bool required = true);

  bool as_object(simdjson::dom::element e, const Path& at, simdjson::dom::object& out);
  bool as_array(simdjson::dom::element e, const Path& at, simdjson::dom::array& out);
  bool as_string(simdjson::dom::element e, const Path& at, std::string& out);
  // A finite JSON number (integers are accepted).
  bool as_number(simdjson::dom::element e, const Path& at, double& out);
  // A JSON integer that fits an int; an integral float such as 1.0 is accepted too.
  bool as_int(simdjson::dom::element e, const Path& at, int& out);
  // Microseconds: a string of decimal digits (the release's form) or a JSON integer, after 0 and
  // before ranges::kTimestampMax.
  bool as_timestamp(simdjson::dom::element e, const Path& at, int64_t& out);
  // A non-negative count up to ranges::kNumFramesMax, given as a JSON integer or as a string of
  // digits (num_frames).
  bool as_count(simdjson::dom::element e, const Path& at, int& out);
  // rows*cols numbers, row-major, given either flat ([a, b, ...]) or as `rows` arrays of `cols`
  // numbers ([[a, b], ...]); numpy's reshape in the reference readers accepts both.
  bool as_matrix(simdjson::dom::element e, const Path& at, size_t rows, size_t cols,
                 std::span<double> out);

  // member() followed by the matching as_xxx().
  bool get_string(simdjson::dom::object obj, const Path& obj_path, std::string_view key,
                  std::string& out, bool required = true);
  bool get_number(simdjson::dom::object obj, const Path& obj_path, std::string_view key,
                  double& out);
  // get_number() of a value that must also lie in `range` (validate.h); out of range is a
  // problem and `out` keeps its default.
  bool get_number(simdjson::dom::object obj, const Path& obj_path, std::string_view key,
                  double& out, const Range& range);
  // A problem at `at` unless v lies in `range`.
  bool in_range(const Path& at, double v, const Range& range);
  bool get_int(simdjson::dom::object obj, const Path& obj_path, std::string_view key, int& out);
  bool get_timestamp(simdjson::dom::object obj, const Path& obj_path, std::string_view key,
                     int64_t& out);

 private:
  std::string file_;
  std::vector<Problem>* out_;
  size_t count_ = 0;
};

}  // namespace covlm::spd::json
