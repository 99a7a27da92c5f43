// Key-frame selection (rules-v1 "Frames and coordinates"; UniV2X gen_example_data --freq 2):
// per sequence, windows of `window` consecutive vehicle frame ids starting at the first
// cooperative vehicle frame; the first cooperative frame present in each window is kept.
#pragma once

#include <string>
#include <vector>

namespace covlm {

// `coop_vehicle_frames`: one sequence's cooperative vehicle frame ids (6-digit strings), any
// order. Returns the kept ids in ascending order.
std::vector<std::string> select_key_frames(std::vector<std::string> coop_vehicle_frames,
                                           int window = 5);

}  // namespace covlm
