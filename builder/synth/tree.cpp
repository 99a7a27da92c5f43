#include "builder/synth/tree.h"

#include <unistd.h>

#include <stdexcept>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "builder/spd/writer.h"
#include "builder/synth/cloud.h"
#include "builder/synth/generate.h"
#include "builder/synth/map_json.h"
#include "builder/synth/pcd.h"
#include "builder/synth/real_conventions.h"
#include "builder/synth/render.h"
#include "builder/util/parallel.h"

namespace covlm::synth {
namespace fs = std::filesystem;

namespace {

void write_bytes(const fs::path& p, const std::vector<uchar>& bytes) {
  spd::write_text_file(p, std::string(bytes.begin(), bytes.end()));
}

}  // namespace

fs::path staging_path(const fs::path& out) {
  fs::path abs = fs::absolute(out).lexically_normal();
  if (abs.filename().empty()) abs = abs.parent_path();
  return abs.parent_path() / (abs.filename().string() + ".partial-" + std::to_string(::getpid()));
}

TreeSummary generate_tree(const SynthOptions& o, const fs::path& out_arg) {
  validate(o);
  fs::path out = fs::absolute(out_arg).lexically_normal();
  if (out.filename().empty()) out = out.parent_path();
  if (fs::exists(out) && !o.force)
    throw std::runtime_error(out.string() + " already exists (pass --force to replace it)");
  fs::create_directories(out.parent_path());
  const fs::path staging = staging_path(out);
  fs::remove_all(staging);

  TreeSummary summary;
  try {
    GeneratedData g = generate_dataset(o);
    const fs::path spd_root = staging / "V2X-Seq-SPD";
    const spd::WriteVariants variants =
        o.conventions == Conventions::Real ? apply_real_conventions(g.dataset, o) : spd::WriteVariants{};
    spd::write_dataset_json(g.dataset, spd_root, variants);
    for (const auto& layout : g.maps) spd::write_text_file(spd_root / "maps" / (layout.name + ".json"), map_json(layout));
    for (const char* side : {"vehicle-side", "infrastructure-side"}) fs::create_directories(spd_root / side / "image");

    const size_t n_render = g.renders.size();
    // Each index writes its own file, so the output does not depend on the schedule.
    covlm::parallel_for(n_render + g.clouds.size(), o.threads, [&](size_t i) {
      if (i < n_render) {
        const RenderJob& job = g.renders[i];
        const cv::Mat img = render_view(job.layout, job.objects, job.camera, job.signal_phase);
        std::vector<uchar> jpg;
        if (!cv::imencode(".jpg", img, jpg, {cv::IMWRITE_JPEG_QUALITY, 90}))
          throw std::runtime_error(job.path + ": JPEG encoding failed");
        write_bytes(spd_root / job.path, jpg);
      } else {
        const CloudJob& job = g.clouds[i - n_render];
        Rng rng(job.seed);
        spd::write_text_file(spd_root / job.path, pcd_bytes(sample_cloud(job.boxes, job.ground_z, rng)));
      }
    });
    write_truth(g.truth, staging / "ground-truth");

    const auto& c = g.truth.manifest.at("counts");
    summary.sequences = o.sequences;
    summary.vehicle_frames = g.dataset.vehicle.size();
    summary.infra_frames = g.dataset.infra.size();
    summary.pairs = g.dataset.coop.size();
    summary.actors = c.at("actors").get<size_t>();
    summary.coop_labels = c.at("coop_labels").get<size_t>();
    summary.roadside_only_share = c.at("roadside_only_share").get<double>();
    summary.images = n_render;
    summary.point_clouds = g.clouds.size();

    // Into place: the old tree (with --force) is moved aside first and deleted last.
    if (fs::exists(out)) {
      const fs::path old = out.parent_path() / (out.filename().string() + ".old-" + std::to_string(::getpid()));
      fs::remove_all(old);
      fs::rename(out, old);
      fs::rename(staging, out);
      fs::remove_all(old);
    } else {
      fs::rename(staging, out);
    }
  } catch (...) {
    std::error_code ec;
    fs::remove_all(staging, ec);
    throw;
  }
  return summary;
}

}  // namespace covlm::synth
