#include "builder/keyframes.h"

#include <algorithm>
#include <charconv>
#include <stdexcept>
#include <string>

#include "builder/spd/validate.h"

namespace covlm {
namespace {

// The reader accepts only 6-digit frame ids; anything else reaching here is a bug upstream, said
// plainly rather than as std::stoll's "stoll".
long long frame_number(const std::string& id) {
  if (const std::string why = spd::frame_id_problem(id); !why.empty())
    throw std::invalid_argument("key-frame selection: " + why);
  long long v = 0;
  std::from_chars(id.data(), id.data() + id.size(), v);
  return v;
}

}  // namespace

std::vector<std::string> select_key_frames(std::vector<std::string> frames, int window) {
  std::vector<std::string> kept;
  if (frames.empty() || window <= 0) return kept;
  std::vector<std::pair<long long, std::string>> numbered;
  numbered.reserve(frames.size());
  for (auto& f : frames) numbered.emplace_back(frame_number(f), std::move(f));
  std::sort(numbered.begin(), numbered.end());
  const long long first = numbered.front().first;
  long long last_window = -1;
  for (auto& [n, f] : numbered) {
    const long long w = (n - first) / window;
    if (w != last_window) {
      kept.push_back(std::move(f));
      last_window = w;
    }
  }
  return kept;
}

}  // namespace covlm
