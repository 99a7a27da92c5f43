#include "builder/keyframes.h"

#include <algorithm>
#include <string>

namespace covlm {

std::vector<std::string> select_key_frames(std::vector<std::string> frames, int window) {
  std::vector<std::string> kept;
  if (frames.empty() || window <= 0) return kept;
  std::sort(frames.begin(), frames.end(), [](const std::string& a, const std::string& b) {
    return std::stoll(a) < std::stoll(b);
  });
  const long long first = std::stoll(frames.front());
  long long last_window = -1;
  for (const auto& f : frames) {
    const long long w = (std::stoll(f) - first) / window;
    if (w != last_window) {
      kept.push_back(f);
      last_window = w;
    }
  }
  return kept;
}

}  // namespace covlm
