#include "builder/spd/summary.h"

#include <algorithm>
#include <cstdio>
#include <limits>
#include <map>
#include <set>

#include "builder/spd/validate.h"

namespace covlm::spd {
namespace {

void count(ClassCounts& c, const std::vector<Label>& labels) {
  for (const auto& l : labels) ++c.by_class[static_cast<size_t>(l.type)];
}

struct SequenceAccumulator {
  SequenceSummary s;
  int64_t t_min = std::numeric_limits<int64_t>::max(), t_max = std::numeric_limits<int64_t>::min();
  std::set<std::string> intersections;
};

std::string fixed1(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f", v);
  return buf;
}

// Rows of cells, each column as wide as its widest cell. Column 0 and columns from `text_from`
// on hold words and are left-aligned; the others hold numbers and are right-aligned.
std::string table(const std::vector<std::vector<std::string>>& rows, const std::string& indent,
                  size_t text_from = std::numeric_limits<size_t>::max()) {
  std::vector<size_t> width;
  for (const auto& r : rows) {
    if (width.size() < r.size()) width.resize(r.size(), 0);
    for (size_t i = 0; i < r.size(); ++i) width[i] = std::max(width[i], r[i].size());
  }
  std::string out;
  for (const auto& r : rows) {
    std::string line = indent;
    for (size_t i = 0; i < r.size(); ++i) {
      const std::string pad(width[i] - r[i].size(), ' ');
      if (i == 0)
        line += r[i] + pad;
      else if (i >= text_from)
        line += "  " + r[i] + pad;
      else
        line += "  " + pad + r[i];
    }
    while (!line.empty() && line.back() == ' ') line.pop_back();
    out += line + "\n";
  }
  return out;
}

std::string join_names(const std::vector<std::string>& names, const char* sep) {
  std::string out;
  for (const auto& n : names) {
    if (!out.empty()) out += sep;
    out += n;
  }
  return out;
}

nlohmann::ordered_json counts_json(const ClassCounts& c) {
  nlohmann::ordered_json j = nlohmann::ordered_json::object();
  for (int i = 0; i < kNumClasses; ++i)
    j[std::string(class_name(static_cast<ObjectClass>(i)))] = c.by_class[static_cast<size_t>(i)];
  j["total"] = c.total();
  return j;
}

}  // namespace

size_t ClassCounts::total() const {
  size_t n = 0;
  for (size_t v : by_class) n += v;
  return n;
}

Summary summarize(const Dataset& ds) {
  Summary s;
  s.root = ds.root;
  s.vehicle_frames = ds.vehicle.size();
  s.infra_frames = ds.infra.size();
  s.coop_pairs = ds.coop.size();
  s.maps = ds.maps;
  s.problems = ds.problems.size();

  std::map<std::string, SequenceAccumulator> seqs;
  const auto seq = [&](const std::string& id) -> SequenceAccumulator& {
    auto& a = seqs[id];
    a.s.sequence_id = id;
    return a;
  };
  for (const auto& f : ds.vehicle) {
    auto& a = seq(f.sequence_id);
    ++a.s.vehicle_frames;
    a.t_min = std::min(a.t_min, f.pointcloud_timestamp);
    a.t_max = std::max(a.t_max, f.pointcloud_timestamp);
    if (!f.intersection_loc.empty()) a.intersections.insert(f.intersection_loc);
    count(s.vehicle_lidar, f.labels_lidar);
    count(s.vehicle_camera, f.labels_camera);
    s.vehicle_images += f.image_present ? 1 : 0;
    s.vehicle_pointclouds += f.pointcloud_present ? 1 : 0;
  }
  for (const auto& f : ds.infra) {
    auto& a = seq(f.sequence_id);
    ++a.s.infra_frames;
    const double det = f.calib.virtuallidar_to_camera.A.determinant();
    s.infra_projection_det_min = s.infra_projections == 0 ? det : std::min(s.infra_projection_det_min, det);
    s.infra_projection_det_max = s.infra_projections == 0 ? det : std::max(s.infra_projection_det_max, det);
    ++s.infra_projections;
    if (!f.intersection_loc.empty()) a.intersections.insert(f.intersection_loc);
    count(s.infra_virtuallidar, f.labels_virtuallidar);
    count(s.infra_camera, f.labels_camera);
    s.infra_images += f.image_present ? 1 : 0;
    s.infra_pointclouds += f.pointcloud_present ? 1 : 0;
  }
  for (const auto& p : ds.coop) {
    ++seq(p.vehicle_sequence).s.coop_pairs;
    for (const auto& l : p.labels) {
      const auto c = static_cast<size_t>(l.type);
      ++s.coop.by_class[c];
      ++s.coop_by_side[static_cast<size_t>(l.from_side)].by_class[c];
    }
  }
  for (auto& [id, a] : seqs) {
    if (a.s.vehicle_frames >= 2) a.s.vehicle_span_s = static_cast<double>(a.t_max - a.t_min) * 1e-6;
    a.s.intersections.assign(a.intersections.begin(), a.intersections.end());
    s.sequences.push_back(std::move(a.s));
  }
  return s;
}

std::string render_text(const Summary& s) {
  std::string out;
  out += "V2X-Seq-SPD tree " + escape_control(s.root) + "\n";
  out += table({{"frames", "vehicle", std::to_string(s.vehicle_frames), "infrastructure",
                 std::to_string(s.infra_frames), "cooperative pairs", std::to_string(s.coop_pairs)},
                {"images present", "vehicle", std::to_string(s.vehicle_images), "infrastructure",
                 std::to_string(s.infra_images)},
                {"point clouds present", "vehicle", std::to_string(s.vehicle_pointclouds),
                 "infrastructure", std::to_string(s.infra_pointclouds)}},
               "");
  out += "maps (" + std::to_string(s.maps.size()) +
         "): " + (s.maps.empty() ? std::string("none") : escape_control(join_names(s.maps, ", "))) + "\n";
  if (s.infra_projections > 0) {
    char buf[160];
    std::snprintf(buf, sizeof buf,
                  "roadside virtuallidar_to_camera: determinant %.4f to %.4f over %zu frames (a general 3x3, "
                  "used as it is; information, not a problem)\n",
                  s.infra_projection_det_min, s.infra_projection_det_max, s.infra_projections);
    out += buf;
  }

  out += "\nsequences (" + std::to_string(s.sequences.size()) + ")\n";
  std::vector<std::vector<std::string>> rows{
      {"sequence", "vehicle", "infra", "pairs", "span_s", "intersection"}};
  size_t tv = 0, ti = 0, tc = 0;
  for (const auto& q : s.sequences) {
    rows.push_back({q.sequence_id.empty() ? std::string("(none)") : escape_control(q.sequence_id),
                    std::to_string(q.vehicle_frames), std::to_string(q.infra_frames),
                    std::to_string(q.coop_pairs), fixed1(q.vehicle_span_s),
                    q.intersections.empty() ? std::string("-") : escape_control(join_names(q.intersections, ","))});
    tv += q.vehicle_frames;
    ti += q.infra_frames;
    tc += q.coop_pairs;
  }
  rows.push_back({"total", std::to_string(tv), std::to_string(ti), std::to_string(tc)});
  out += table(rows, "  ", 5);

  out += "\nobjects per class (coop: cooperative labels; by from_side veh, inf, coop)\n";
  rows = {{"class", "veh/lidar", "veh/camera", "inf/virtuallidar", "inf/camera", "coop", "coop:veh",
           "coop:inf", "coop:coop"}};
  const ClassCounts* sets[] = {&s.vehicle_lidar,   &s.vehicle_camera, &s.infra_virtuallidar,
                               &s.infra_camera,    &s.coop,           &s.coop_by_side[0],
                               &s.coop_by_side[1], &s.coop_by_side[2]};
  for (int i = 0; i < kNumClasses; ++i) {
    std::vector<std::string> r{std::string(class_name(static_cast<ObjectClass>(i)))};
    for (const ClassCounts* c : sets)
      r.push_back(std::to_string(c->by_class[static_cast<size_t>(i)]));
    rows.push_back(std::move(r));
  }
  std::vector<std::string> total{"total"};
  for (const ClassCounts* c : sets) total.push_back(std::to_string(c->total()));
  rows.push_back(std::move(total));
  out += table(rows, "  ");
  return out;
}

nlohmann::ordered_json to_json(const Summary& s) {
  using ojson = nlohmann::ordered_json;
  ojson j = ojson::object();
  j["root"] = s.root;
  j["frames"] = {{"vehicle", s.vehicle_frames},
                 {"infrastructure", s.infra_frames},
                 {"cooperative_pairs", s.coop_pairs}};
  j["present"] = {
      {"vehicle", {{"images", s.vehicle_images}, {"pointclouds", s.vehicle_pointclouds}}},
      {"infrastructure", {{"images", s.infra_images}, {"pointclouds", s.infra_pointclouds}}}};
  j["maps"] = s.maps;
  ojson seqs = ojson::array();
  for (const auto& q : s.sequences)
    seqs.push_back({{"sequence_id", q.sequence_id},
                    {"vehicle_frames", q.vehicle_frames},
                    {"infra_frames", q.infra_frames},
                    {"coop_pairs", q.coop_pairs},
                    {"vehicle_span_s", q.vehicle_span_s},
                    {"intersections", q.intersections}});
  j["sequences"] = std::move(seqs);
  ojson by_side = ojson::object();
  for (size_t i = 0; i < 3; ++i)
    by_side[std::string(from_side_name(static_cast<FromSide>(i)))] = counts_json(s.coop_by_side[i]);
  j["objects"] = {{"vehicle_lidar", counts_json(s.vehicle_lidar)},
                  {"vehicle_camera", counts_json(s.vehicle_camera)},
                  {"infra_virtuallidar", counts_json(s.infra_virtuallidar)},
                  {"infra_camera", counts_json(s.infra_camera)},
                  {"cooperative", counts_json(s.coop)},
                  {"cooperative_by_from_side", std::move(by_side)}};
  j["infra_projection_determinant"] = {{"frames", s.infra_projections},
                                       {"min", s.infra_projection_det_min},
                                       {"max", s.infra_projection_det_max}};
  j["problems"] = s.problems;
  return j;
}

std::string render_notes(const Dataset& ds) {
  std::string out;
  const LabelFixReport& f = ds.label_fixes;
  if (!f.file.empty())
    out += "\nlabel fixes " + escape_control(f.file) + " (sha256 " + f.sha256 + "): " + std::to_string(f.entries) +
           " entries, " + std::to_string(f.applied) + " applied, " + std::to_string(f.not_found) + " not found\n";
  if (!ds.notes.empty()) {
    out += "\nhandled by rule, not problems (" + std::to_string(ds.notes.size()) + ")\n";
    for (const auto& n : ds.notes)
      out += "  " + std::to_string(n.count) + " x " + n.what + "; first: " + escape_control(n.first) + "\n";
  }
  return out;
}

nlohmann::ordered_json notes_json(const Dataset& ds) {
  using ojson = nlohmann::ordered_json;
  ojson notes = ojson::array();
  for (const auto& n : ds.notes) notes.push_back({{"what", n.what}, {"count", n.count}, {"first", n.first}});
  ojson j = {{"notes", std::move(notes)}};
  const LabelFixReport& f = ds.label_fixes;
  if (!f.file.empty())
    j["label_fixes"] = {{"file", f.file}, {"sha256", f.sha256}, {"entries", f.entries},
                        {"applied", f.applied}, {"not_found", f.not_found}};
  return j;
}

}  // namespace covlm::spd
