// Validators for numeric command-line options. CLI::Range and CLI::NonNegativeNumber compare with
// < and >, so "nan" passes both (a NaN rotation tolerance turned the orthonormality check off);
// these also require a finite value.
#pragma once

#include <CLI/CLI.hpp>

#include <cmath>
#include <cstdlib>
#include <sstream>
#include <string>
#include <vector>

#include "builder/layers/layer.h"
#include "builder/spd/reader.h"

namespace covlm::cli {

// "L2,L4" -> the layers, for `option`; an unknown or undrafted name is a usage error.
inline std::vector<Layer> drafted_layer_list(const std::string& csv, const char* option) {
  std::vector<Layer> out;
  std::stringstream ss(csv);
  for (std::string name; std::getline(ss, name, ',');) {
    if (name.empty()) continue;
    const auto l = parse_layer(name);
    if (!l || !is_drafted_layer(name))
      throw CLI::ValidationError(option, "'" + name + "' is not a drafted layer (expected a list of L2, L3, L4)");
    out.push_back(*l);
  }
  if (out.empty()) throw CLI::ValidationError(option, "expected a list of L2, L3, L4");
  return out;
}

// The number written in full, finite, in [lo, hi]. Works for integer options too (CLI11 then
// rejects a fraction when converting).
inline CLI::Validator Finite(double lo, double hi) {
  auto show = [](double v) {
    std::string s = std::to_string(v);
    s.erase(s.find_last_not_of('0') + 1);
    if (!s.empty() && s.back() == '.') s.pop_back();
    return s;
  };
  const std::string range = "[" + show(lo) + ", " + show(hi) + "]";
  return CLI::Validator(
      [lo, hi, range](std::string& text) -> std::string {
        char* end = nullptr;
        const double v = std::strtod(text.c_str(), &end);
        if (text.empty() || end != text.c_str() + text.size())
          return "expected a number in " + range + ", found '" + text + "'";
        if (!std::isfinite(v) || v < lo || v > hi)
          return "expected a finite number in " + range + ", found '" + text + "'";
        return {};
      },
      "NUMBER in " + range);
}

// Worker threads: 0 (one per core) up to 1024.
inline CLI::Validator Threads() { return Finite(0, 1024); }

// The reader's tolerances and inputs, the same in `covlm inspect` and `covlm build`
// (docs/spd-reader.md).
inline void add_read_options(CLI::App& app, spd::ReadOptions& o) {
  app.add_option("--rotation-tolerance", o.rotation_tolerance,
                 "largest |R^T R - I| accepted in a rigid calibration rotation")
      ->capture_default_str()
      ->check(Finite(0, 1));
  app.add_option("--label-fixes", o.label_fixes,
                 "the official label fixes (UniV2X update_label_info.json), applied before anything else")
      ->check(CLI::ExistingFile);
}

}  // namespace covlm::cli
