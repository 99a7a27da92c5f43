// The paper's evidence-statistics figure for a release: source assignment per road-user class
// (both / ego-only / roadside-only) and the number of roadside-only objects per frame, drawn
// with OpenCV into PNG bytes (deterministic for the same counts).
#pragma once

#include <map>
#include <string>

namespace covlm::exports {

struct EvidenceCounts {
  std::map<std::string, std::map<std::string, long long>> by_class;  // class -> source -> objects
  std::map<int, long long> roadside_only_per_frame;                   // count -> frames
};

std::string evidence_figure_png(const EvidenceCounts& counts);

}  // namespace covlm::exports
