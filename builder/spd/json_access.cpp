#include "builder/spd/json_access.h"

#include <array>

#include <charconv>
#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>

namespace covlm::spd::json {
namespace dom = simdjson::dom;

namespace {

std::string format_double(double v) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, r.ptr);
}

bool all_digits(std::string_view s) {
  if (s.empty()) return false;
  for (char c : s)
    if (c < '0' || c > '9') return false;
  return true;
}

// Quoted, shortened string for messages: a 10 MB string value should not become a 10 MB line.
std::string in_quotes(std::string_view s) {
  constexpr size_t kMax = 60;
  std::string out = "\"";
  if (s.size() <= kMax) {
    out.append(s);
  } else {
    size_t n = kMax;  // cut on a UTF-8 character boundary
    while (n > 0 && (static_cast<unsigned char>(s[n]) & 0xC0) == 0x80) --n;
    out.append(s.substr(0, n));
    out += "...";
  }
  out += '"';
  return out;
}

// nlohmann SAX handler that only remembers where it is; see locate_syntax_error.
class PathTracker {
 public:
  using json_t = nlohmann::json;
  bool null() { return value(); }
  bool boolean(bool) { return value(); }
  bool number_integer(json_t::number_integer_t) { return value(); }
  bool number_unsigned(json_t::number_unsigned_t) { return value(); }
  bool number_float(json_t::number_float_t, const json_t::string_t&) { return value(); }
  bool string(json_t::string_t&) { return value(); }
  bool binary(json_t::binary_t&) { return value(); }
  bool start_object(std::size_t) {
    value();
    frames_.push_back({false, -1, {}});
    return true;
  }
  bool key(json_t::string_t& k) {
    frames_.back().key = k;
    return true;
  }
  bool end_object() {
    frames_.pop_back();
    return true;
  }
  bool start_array(std::size_t) {
    value();
    frames_.push_back({true, -1, {}});
    return true;
  }
  bool end_array() {
    frames_.pop_back();
    return true;
  }
  bool parse_error(std::size_t, const std::string&, const json_t::exception& ex) {
    // "[json.exception.parse_error.101] parse error at line 1, column 281: ..." without the tag.
    std::string_view what = ex.what();
    if (what.starts_with("[json.exception.")) {
      const size_t close = what.find("] ");
      if (close != std::string_view::npos) what.remove_prefix(close + 2);
    }
    result_.message = std::string(what);
    result_.path = render();
    return false;
  }
  const SyntaxErrorLocation& result() const { return result_; }

 private:
  struct Frame {
    bool is_array;
    long index;       // last element started
    std::string key;  // last key seen
  };
  bool value() {
    if (!frames_.empty() && frames_.back().is_array) ++frames_.back().index;
    return true;
  }
  std::string render() const {
    std::string out;
    for (size_t i = 0; i < frames_.size(); ++i) {
      const Frame& f = frames_[i];
      if (f.is_array) {
        // The innermost array failed on the element after the last one it completed.
        const long idx = (i + 1 == frames_.size()) ? f.index + 1 : f.index;
        out += "[" + std::to_string(idx) + "]";
      } else if (!f.key.empty() || i + 1 < frames_.size()) {
        if (!out.empty()) out += '.';
        out += f.key;
      }
    }
    return out;
  }
  std::vector<Frame> frames_;
  SyntaxErrorLocation result_;
};

}  // namespace

void Path::append_to(std::string& out) const {
  if (parent_ == nullptr) return;  // the root renders as ""
  parent_->append_to(out);
  if (is_index_) {
    out += '[';
    out += std::to_string(index_);
    out += ']';
  } else {
    if (!out.empty()) out += '.';
    out.append(key_);
  }
}

std::string Path::str() const {
  std::string out;
  append_to(out);
  return out;
}

std::string describe(dom::element e) {
  // Each branch re-reads the value with the accessor matching type(), which cannot fail.
  switch (e.type()) {
    case dom::element_type::ARRAY: {
      dom::array a;
      return e.get_array().get(a) == simdjson::SUCCESS ? "an array of " + std::to_string(a.size())
                                                       : "an array";
    }
    case dom::element_type::OBJECT:
      return "an object";
    case dom::element_type::INT64: {
      int64_t v = 0;
      return e.get_int64().get(v) == simdjson::SUCCESS ? "an integer " + std::to_string(v)
                                                       : "an integer";
    }
    case dom::element_type::UINT64: {
      uint64_t v = 0;
      return e.get_uint64().get(v) == simdjson::SUCCESS ? "an integer " + std::to_string(v)
                                                        : "an integer";
    }
    case dom::element_type::DOUBLE: {
      double v = 0;
      return e.get_double().get(v) == simdjson::SUCCESS ? "a number " + format_double(v)
                                                        : "a number";
    }
    case dom::element_type::STRING: {
      std::string_view s;
      return e.get_string().get(s) == simdjson::SUCCESS ? "a string " + in_quotes(s) : "a string";
    }
    case dom::element_type::BOOL: {
      bool b = false;
      return e.get_bool().get(b) == simdjson::SUCCESS && b ? "true" : "false";
    }
    case dom::element_type::NULL_VALUE:
      return "null";
  }
  return "an unknown value";
}

SyntaxErrorLocation locate_syntax_error(std::string_view text) {
  PathTracker tracker;
  nlohmann::json::sax_parse(text.begin(), text.end(), &tracker);
  return tracker.result();
}

void FileChecker::problem(const Path& at, std::string message) {
  problem(at.str(), std::move(message));
}

void FileChecker::problem(std::string field, std::string message) {
  out_->push_back(Problem{file_, std::move(field), std::move(message)});
  ++count_;
}

bool FileChecker::member(dom::object obj, const Path& obj_path, std::string_view key,
                         dom::element& out, bool required) {
  if (obj.at_key(key).get(out) == simdjson::SUCCESS) return true;
  if (required) problem(obj_path.key(key), "required key missing");
  return false;
}

bool FileChecker::as_object(dom::element e, const Path& at, dom::object& out) {
  if (e.get_object().get(out) == simdjson::SUCCESS) {
    // A repeated key is legal JSON, but readers disagree on which value counts (simdjson finds
    // the first, Python's json the last): a problem, never a silent choice. Objects here have
    // a dozen keys, so the quadratic scan over a stack array is cheaper than hashing.
    std::array<std::string_view, 32> seen;
    size_t n = 0;
    for (auto field : out) {
      const std::string_view k = field.key;
      for (size_t i = 0; i < n && i < seen.size(); ++i)
        if (seen[i] == k) {
          problem(at.key(k), "duplicate key (readers disagree on which of its values counts)");
          break;
        }
      if (n < seen.size()) seen[n] = k;
      ++n;
    }
    return true;
  }
  problem(at, "expected an object, found " + describe(e));
  return false;
}

bool FileChecker::as_array(dom::element e, const Path& at, dom::array& out) {
  if (e.get_array().get(out) == simdjson::SUCCESS) return true;
  problem(at, "expected an array, found " + describe(e));
  return false;
}

bool FileChecker::as_string(dom::element e, const Path& at, std::string& out) {
  std::string_view s;
  if (e.get_string().get(s) == simdjson::SUCCESS) {
    out.assign(s);
    return true;
  }
  problem(at, "expected a string, found " + describe(e));
  return false;
}

bool FileChecker::as_number(dom::element e, const Path& at, double& out) {
  double v = 0;
  if (!e.is_number() || e.get_double().get(v) != simdjson::SUCCESS) {
    problem(at, "expected a number, found " + describe(e));
    return false;
  }
  // simdjson already rejects literals that overflow to infinity (as malformed JSON); this
  // guards the invariant that every stored number is finite.
  if (!std::isfinite(v)) {
    problem(at, "expected a finite number, found " + format_double(v));
    return false;
  }
  out = v;
  return true;
}

bool FileChecker::as_int(dom::element e, const Path& at, int& out) {
  constexpr auto kMin = std::numeric_limits<int>::min();
  constexpr auto kMax = std::numeric_limits<int>::max();
  int64_t i = 0;
  double d = 0;
  if (e.type() == dom::element_type::INT64 && e.get_int64().get(i) == simdjson::SUCCESS) {
    if (i >= kMin && i <= kMax) {
      out = static_cast<int>(i);
      return true;
    }
  } else if (e.type() == dom::element_type::DOUBLE && e.get_double().get(d) == simdjson::SUCCESS) {
    if (std::trunc(d) == d && d >= kMin && d <= kMax) {
      out = static_cast<int>(d);
      return true;
    }
  }
  problem(at, "expected an integer, found " + describe(e));
  return false;
}

namespace {
// A whole string of decimal digits that fits T (no sign, no spaces, no exponent).
template <class T>
bool parse_digits(std::string_view s, T& out) {
  if (!all_digits(s)) return false;
  T v{};
  const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  if (r.ec != std::errc() || r.ptr != s.data() + s.size()) return false;
  out = v;
  return true;
}
}  // namespace

bool FileChecker::as_timestamp(dom::element e, const Path& at, int64_t& out) {
  std::string_view s;
  int64_t i = -1;
  bool read = false;
  if (e.type() == dom::element_type::STRING && e.get_string().get(s) == simdjson::SUCCESS) {
    read = parse_digits(s, i);
  } else if (e.type() == dom::element_type::INT64 && e.get_int64().get(i) == simdjson::SUCCESS) {
    read = i >= 0;
  }
  if (read && i > 0 && static_cast<double>(i) < ranges::kTimestampMax) {
    out = i;
    return true;
  }
  if (read) {
    problem(at, "expected a timestamp in microseconds after 0 and before 1e17, found " + std::to_string(i));
    return false;
  }
  problem(at, "expected a timestamp in microseconds (a string of digits or an integer), found " +
                  describe(e));
  return false;
}

bool FileChecker::as_count(dom::element e, const Path& at, int& out) {
  std::string_view s;
  int64_t i = 0;
  if (e.type() == dom::element_type::STRING && e.get_string().get(s) == simdjson::SUCCESS) {
    if (parse_digits(s, out) && out <= ranges::kNumFramesMax) return true;
  } else if (e.type() == dom::element_type::INT64 && e.get_int64().get(i) == simdjson::SUCCESS) {
    if (i >= 0 && i <= ranges::kNumFramesMax) {
      out = static_cast<int>(i);
      return true;
    }
  }
  problem(at,
          "expected a count from 0 to " + std::to_string(ranges::kNumFramesMax) +
              " (an integer or a string of digits), found " + describe(e));
  return false;
}

bool FileChecker::as_matrix(dom::element e, const Path& at, size_t rows, size_t cols,
                            std::span<double> out) {
  dom::array a;
  if (!as_array(e, at, a)) return false;
  const size_t n = a.size();
  const bool nested = n > 0 && a.at(0).is_array();
  const auto shape_problem = [&] {
    problem(at, "expected " + std::to_string(rows * cols) + " numbers, flat or as " +
                    std::to_string(rows) + " rows of " + std::to_string(cols) + ", found " +
                    describe(e));
    return false;
  };
  bool ok = true;
  if (!nested) {
    if (n != rows * cols) return shape_problem();
    size_t i = 0;
    for (dom::element v : a) {
      ok = as_number(v, at.index(i), out[i]) && ok;
      ++i;
    }
    return ok;
  }
  if (n != rows) return shape_problem();
  size_t r = 0;
  for (dom::element row : a) {
    const Path row_path = at.index(r);
    dom::array ra;
    if (!as_array(row, row_path, ra)) {
      ok = false;
    } else if (ra.size() != cols) {
      problem(row_path,
              "expected an array of " + std::to_string(cols) + " numbers, found " + describe(row));
      ok = false;
    } else {
      size_t c = 0;
      for (dom::element v : ra) {
        ok = as_number(v, row_path.index(c), out[r * cols + c]) && ok;
        ++c;
      }
    }
    ++r;
  }
  return ok;
}

bool FileChecker::get_string(dom::object obj, const Path& obj_path, std::string_view key,
                             std::string& out, bool required) {
  dom::element e;
  return member(obj, obj_path, key, e, required) && as_string(e, obj_path.key(key), out);
}

bool FileChecker::get_number(dom::object obj, const Path& obj_path, std::string_view key,
                             double& out) {
  dom::element e;
  return member(obj, obj_path, key, e) && as_number(e, obj_path.key(key), out);
}

bool FileChecker::get_number(dom::object obj, const Path& obj_path, std::string_view key, double& out,
                             const Range& range) {
  double v = 0;
  if (!get_number(obj, obj_path, key, v)) return false;
  if (!in_range(obj_path.key(key), v, range)) return false;
  out = v;
  return true;
}

bool FileChecker::in_range(const Path& at, double v, const Range& range) {
  std::string why = range_problem(v, range);
  if (why.empty()) return true;
  problem(at, std::move(why));
  return false;
}

bool FileChecker::get_int(dom::object obj, const Path& obj_path, std::string_view key, int& out) {
  dom::element e;
  return member(obj, obj_path, key, e) && as_int(e, obj_path.key(key), out);
}

bool FileChecker::get_timestamp(dom::object obj, const Path& obj_path, std::string_view key,
                                int64_t& out) {
  dom::element e;
  return member(obj, obj_path, key, e) && as_timestamp(e, obj_path.key(key), out);
}

}  // namespace covlm::spd::json
