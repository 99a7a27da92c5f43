// `covlm synth --conventions real`: rewrites the generated records and chooses the writer's
// shapes so the tree carries every convention of the authors' own V2X-Seq-SPD files
// (docs/synthetic-data.md, "Real conventions"), so any test can run on a real-shaped tree.
// Only the written files change: scenes, actors and ground truth stay as generated.
#pragma once

#include "builder/spd/types.h"
#include "builder/spd/writer.h"
#include "builder/synth/options.h"

namespace covlm::synth {

// The roadside virtuallidar_to_camera written as the authors' combined 3x3: M * R with
// M = diag(kRealProjectionScaleX, kRealProjectionScaleY, 1) (det about 0.83), and K * M^-1 as
// cam_K, so every pixel stays where the rigid calibration put it.
inline constexpr double kRealProjectionScaleX = 1.0012, kRealProjectionScaleY = 0.829;

// What apply_real_conventions did, for tests.
struct RealConventionCounts {
  size_t projections = 0;          // roadside frames with the combined 3x3
  size_t edge_boxes = 0;           // side 2d_box values pushed past the edge by float noise
  size_t coop_garbage_boxes = 0;   // `inf` cooperative 2d_box values that are not image boxes
  size_t retyped_coop = 0;         // cooperative type differs from the vehicle side's (Car -> Van)
  size_t yaw_flips = 0;            // roadside-only boxes with their yaw turned by 180 deg
  size_t duplicate_track_boxes = 0;  // extra side boxes repeating a track id in one frame
  size_t unpaired_vehicle_frames = 0;
  size_t zero_offsets = 0;         // pairs whose system_error_offset is written as int 0
};

// Rewrites `ds` in place (deterministic for `o.seed`) and returns the writer variants.
spd::WriteVariants apply_real_conventions(spd::Dataset& ds, const SynthOptions& o,
                                          RealConventionCounts* counts = nullptr);

}  // namespace covlm::synth
