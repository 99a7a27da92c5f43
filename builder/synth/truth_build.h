// The ground truth of one sequence, from its scene and its records: the ego rows (pose,
// scripted segment, clean flag, key frame), the object rows (one per cooperative label, with
// true visibility, pose and scripted behaviour) and the sequence's manifest entry.
#pragma once

#include <nlohmann/json.hpp>

#include "builder/synth/scene.h"
#include "builder/synth/sequence_records.h"
#include "builder/synth/truth.h"

namespace covlm::synth {

void add_sequence_truth(const SequenceScene& scene, const SequenceRecords& records, Truth& truth);
nlohmann::ordered_json sequence_manifest(const SequenceScene& scene, const SequenceRecords& records);

}  // namespace covlm::synth
