#include "exports/release_views.h"

#include <chrono>
#include <mutex>
#include <stdexcept>

#include "builder/util/parallel.h"

namespace covlm::exports {

std::string ego_view_path(const std::string& sample_id) {
  return std::string(kCdqaImagesDir) + "/" + sample_id + ".ego.jpg";
}
std::string roadside_view_path(const std::string& sample_id) {
  return std::string(kCdqaImagesDir) + "/" + sample_id + ".roadside.jpg";
}
std::string blank_view_path(cv::Size size) {
  return std::string(kCdqaImagesDir) + "/blank_" + std::to_string(size.width) + "x" + std::to_string(size.height) +
         ".jpg";
}

RenderedViews render_views(const std::filesystem::path& spd_root, const std::vector<ViewRequest>& requests,
                           const ViewRules& rules, int threads,
                           const std::function<void(const std::string&, const std::string&)>& write) {
  const auto t0 = std::chrono::steady_clock::now();
  // One job per (frame, side): a source image is decoded by exactly one job.
  struct Job {
    const ViewFrame* frame;
    bool ego;
  };
  std::vector<Job> jobs;
  for (const auto& r : requests) {
    if (r.ego) jobs.push_back({r.frame, true});
    if (r.roadside && !r.frame->infra_image.empty()) jobs.push_back({r.frame, false});
  }
  std::vector<cv::Size> sizes(jobs.size());
  std::vector<nlohmann::json> records(jobs.size());
  std::mutex write_mutex;
  RenderedViews out;
  parallel_for(jobs.size(), threads, [&](size_t i) {
    const Job& j = jobs[i];
    const ViewFrame& f = *j.frame;
    const cv::Mat src = views::decode_jpeg_file(spd_root / (j.ego ? f.ego_image : f.infra_image));
    const auto side = views::read_side_files(spd_root, j.ego, j.ego ? f.vehicle_frame : f.infra_frame);
    const auto boxes = views::view_boxes(f.objects, side, j.ego, src.size(), rules);
    std::vector<views::DrawnBox> what;
    const cv::Mat drawn = views::draw_annotated_view(src, boxes, rules, &what);
    const std::string bytes = views::encode_jpeg(drawn, rules.jpeg_quality);
    sizes[i] = drawn.size();
    records[i] = views::drawn_json(drawn.size(), what);
    const std::lock_guard lock(write_mutex);
    write(j.ego ? ego_view_path(f.sample_id) : roadside_view_path(f.sample_id), bytes);
  });
  out.images_decoded = static_cast<int64_t>(jobs.size());
  std::map<std::string, cv::Size> ego_size, road_size;
  for (size_t i = 0; i < jobs.size(); ++i) {
    const std::string& s = jobs[i].frame->sample_id;
    (jobs[i].ego ? out.ego : out.roadside)[s] = jobs[i].ego ? ego_view_path(s) : roadside_view_path(s);
    (jobs[i].ego ? ego_size : road_size)[s] = sizes[i];
    const std::string path = jobs[i].ego ? ego_view_path(s) : roadside_view_path(s);
    nlohmann::json& rec = out.drawn[path] = std::move(records[i]);
    rec["image"] = path;
    rec["sample_id"] = s;
    rec["view"] = jobs[i].ego ? "ego" : "roadside";
  }
  std::map<std::pair<int, int>, std::string> blanks;  // one file per size
  for (const auto& r : requests) {
    if (!r.roadside || !r.ego) continue;  // the blank condition shows the ego view and a black one
    const std::string& s = r.frame->sample_id;
    const auto it = road_size.find(s);
    const cv::Size size = it != road_size.end() ? it->second : ego_size.at(s);
    auto& path = blanks[{size.width, size.height}];
    if (path.empty()) {
      path = blank_view_path(size);
      write(path, views::blank_jpeg(size, rules.jpeg_quality));
    }
    out.blank[s] = path;
  }
  out.files = static_cast<int64_t>(jobs.size() + blanks.size());
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

}  // namespace covlm::exports
