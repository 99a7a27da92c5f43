// The shuffled-control assignment of the release (paper §5 "Effect of roadside observations":
// "shuffled supplies a different scene"): every evaluated frame gets the roadside
// image of a frame from another sequence of the same split, and no donor is used twice.
//
// Donors come from all key frames of the split, not only the evaluated ones: with two
// sequences of 17 and 18 evaluated frames a permutation of the evaluated set cannot exist, and
// the evaluated set of the paper (654 CP examples of 2,196 frames) leaves ample donors.
//
// The draw uses the toolkit's generator (builder/util/rng.h: splitmix64 and a rejection-based
// range mapping), so
// it is the same on every platform and standard library: std::shuffle and the <random>
// distributions are implementation-defined and are never used here.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "builder/util/rng.h"

namespace covlm::exports {

struct ControlFrame {
  std::string sample_id, split, sequence_id;
  std::string infra_image;  // as the release writes it (prefixed)
};

struct ControlAssignment {
  std::string sample_id, split, sequence_id;
  std::string donor_sample_id, donor_sequence_id, donor_infra_image;
};

struct SplitControls {
  std::string split;
  int frames = 0;     // recipients
  int donors = 0;     // key frames of the split that may donate
  int sequences = 0;  // among the recipients
  bool assigned = false;
  std::string reason;  // why a split has no assignment
};

struct ShuffledControls {
  uint64_t seed = 0;
  std::vector<ControlAssignment> assignments;  // sorted by sample id
  std::vector<SplitControls> splits;           // sorted by split
};

// Each split is drawn from its own generator (seeded from `seed` and the split name), so a
// split's assignment does not depend on which other splits are evaluated. A split gets no
// assignment (and says why) when none can exist: by Hall's theorem, exactly when some sequence
// has more recipients than the split has donor frames in other sequences. Donors of a split
// without recipients are ignored.
ShuffledControls assign_shuffled_controls(std::vector<ControlFrame> recipients, std::vector<ControlFrame> donors,
                                          uint64_t seed);

// {seed, algorithm, assignments: [{sample_id, donor_sample_id, donor_infra_image, ...}], splits}
nlohmann::json shuffled_controls_json(const ShuffledControls& c);

}  // namespace covlm::exports
