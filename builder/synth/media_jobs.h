// The images and point clouds a tree still needs after its records are made: one job per file,
// self-contained so workers can run them in any order and the bytes stay the same.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "builder/synth/labels.h"
#include "builder/synth/layout.h"
#include "builder/synth/options.h"
#include "builder/synth/render.h"
#include "builder/synth/scene.h"
#include "builder/synth/sequence_records.h"

namespace covlm::synth {

struct RenderJob {
  std::string path;  // relative to the V2X-Seq-SPD root ("vehicle-side/image/000123.jpg")
  RoadLayout layout;
  std::vector<RenderObject> objects;  // true poses at the image timestamp
  Camera camera;                      // true pose at the image timestamp
  double signal_phase = 0;
};

// The points are drawn by the worker (sample_cloud with an Rng seeded by `seed`), so a
// full-scale tree never holds every cloud in memory at once.
struct CloudJob {
  std::string path;  // relative to the V2X-Seq-SPD root
  std::vector<SensorBox> boxes;  // the boxes that side labels, in its sensor frame
  double ground_z = 0;           // the ground plane's z in that frame
  uint64_t seed = 0;
};

// Appends one sequence's jobs: JPEGs as SynthOptions::images asks, a PCD for every frame.
void add_media_jobs(const SynthOptions& options, const SequenceScene& scene, const SequenceRecords& records,
                    std::vector<RenderJob>& renders, std::vector<CloudJob>& clouds);

}  // namespace covlm::synth
