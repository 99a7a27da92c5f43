#include "builder/build.h"

#include <algorithm>
#include <chrono>
#include <cstring>
#include <map>
#include <memory>
#include <optional>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "builder/keyframes.h"
#include "builder/layers/cdqa.h"
#include "builder/layers/evidence.h"
#include "builder/layers/motion_map.h"
#include "builder/layers/planning.h"
#include "builder/layers/templates.h"
#include "builder/paths.h"
#include "builder/rules.h"
#include "builder/spd/lane_map.h"
#include "builder/spd/reader.h"
#include "builder/spd/summary.h"
#include "builder/spd/transforms.h"
#include "builder/spd/validate.h"
#include "builder/split.h"
#include "builder/util/parallel.h"
#include "builder/util/sha256.h"
#include "builder/vlm/affinity.h"
#include "covlm/version.h"
#include "db/work_db.h"
#include "db/writer_lock.h"

namespace covlm {
namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

void log(FILE* f, const char* fmt, auto... args) {
  if (!f) return;
  std::fprintf(f, fmt, args...);
  std::fflush(f);
}

template <typename T>
void append_raw(std::string& buf, const T& v) {
  buf.append(reinterpret_cast<const char*>(&v), sizeof v);
}

// A digest of everything a sequence's rule layers read, so a changed tree is rebuilt.
std::string sequence_content_digest(const spd::Dataset& ds, const std::vector<const spd::CoopPair*>& pairs,
                                    const std::vector<const spd::VehicleFrame*>& vehicle) {
  std::string buf;
  for (const spd::VehicleFrame* fp : vehicle) {
    const spd::VehicleFrame& f = *fp;
    buf += f.frame_id;
    append_raw(buf, f.pointcloud_timestamp);
    const geom::Rigid3 T = spd::vehicle_lidar_to_world(f.calib);
    buf.append(reinterpret_cast<const char*>(T.R.data()), sizeof(double) * 9);
    buf.append(reinterpret_cast<const char*>(T.t.data()), sizeof(double) * 3);
    buf += f.image_path;
    for (const auto& l : f.labels_lidar) {
      buf += l.token;
      buf.append(reinterpret_cast<const char*>(l.center.data()), sizeof(double) * 3);
    }
  }
  for (const spd::CoopPair* p : pairs) {
    buf += p->vehicle_frame + "|" + p->infrastructure_frame;
    append_raw(buf, p->system_error_offset.delta_x);
    append_raw(buf, p->system_error_offset.delta_y);
    for (const auto& l : p->labels) {
      buf += l.token + l.track_id + std::string(spd::class_name(l.type));
      buf.append(reinterpret_cast<const char*>(l.center.data()), sizeof(double) * 3);
      append_raw(buf, l.yaw);
    }
    if (const spd::InfraFrame* inf = ds.find_infra(p->infrastructure_frame)) {
      buf += inf->image_path;
      append_raw(buf, inf->pointcloud_timestamp);
      buf.append(reinterpret_cast<const char*>(inf->calib.virtuallidar_to_world.R.data()), sizeof(double) * 9);
      buf.append(reinterpret_cast<const char*>(inf->calib.virtuallidar_to_world.t.data()), sizeof(double) * 3);
      for (const auto& l : inf->labels_virtuallidar) {
        buf += l.token;
        buf.append(reinterpret_cast<const char*>(l.center.data()), sizeof(double) * 3);
      }
    }
  }
  return sha256_hex(buf);
}

struct Sequence {
  std::string id, split;
  std::vector<const spd::CoopPair*> pairs;         // sorted by vehicle frame id
  std::vector<const spd::VehicleFrame*> vehicle;   // data_info order
  EgoTrack ego;                                    // every vehicle frame's pose, by time
  std::string content_digest;
  std::string motion_digest;                       // what the motion rule reads beyond the tree
  SequenceMotionRecord motion;                     // which motion rule decides, and why
  const spd::LaneIndex* lanes = nullptr;           // the map's lanes when it is the map rule
};

const EgoPose* pose_at_time(const EgoTrack& track, int64_t t) {
  auto it = std::lower_bound(track.begin(), track.end(), t, [](const EgoPose& p, int64_t v) { return p.t_us < v; });
  return it != track.end() && it->t_us == t ? &*it : nullptr;
}

std::vector<FrameRecord> key_frames_of(const spd::Dataset& ds, const Sequence& seq, const Rules& rules) {
  std::vector<std::string> ids;
  for (const auto* p : seq.pairs)
    if (ds.find_vehicle(p->vehicle_frame)) ids.push_back(p->vehicle_frame);
  const EgoTrack& ego = seq.ego;
  std::vector<FrameRecord> out;
  for (const auto& id : select_key_frames(ids, rules.keyframe_window)) {
    const spd::CoopPair* pair = ds.find_coop(id);
    const spd::VehicleFrame* vf = ds.find_vehicle(id);
    const spd::InfraFrame* inf = ds.find_infra(pair->infrastructure_frame);
    FrameRecord f;
    f.split = seq.split;
    f.sample_id = seq.split + "_" + id;
    f.sequence_id = seq.id;
    f.vehicle_frame = id;
    f.infra_frame = pair->infrastructure_frame;
    f.roadside_present = inf != nullptr;
    f.vehicle_timestamp_us = vf->pointcloud_timestamp;
    f.infra_timestamp_us = inf ? inf->pointcloud_timestamp : 0;
    f.ego_image = "vehicle-side/" + vf->image_path;
    f.infra_image = inf ? "infrastructure-side/" + inf->image_path : "";
    f.complete_horizon = has_complete_horizon(ego, vf->pointcloud_timestamp, rules.planning);
    out.push_back(std::move(f));
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// The stage table: every stage once, with what it reads and how it runs. The runner, the
// prerequisite checks and the database's invalidation (stages_reading) all follow it.

struct StageInput {
  const spd::Dataset& ds;
  const Sequence& seq;
  const Rules& rules;
  const TemplateSet& templates;
};

// One sequence's rows: those of the stages the running stage needs (read from the database on
// the main thread), and its own output.
struct SequenceRows {
  std::vector<FrameRecord> frames;
  std::vector<std::vector<ObjectRecord>> objects;  // per frame
  std::vector<PlanningTarget> plans;               // per frame
  std::vector<FrameCdqa> cdqa;                     // per frame
  SequenceMotionRecord motion;                     // evidence: the sequence's motion rule
};

struct Stage {
  const char* name;
  std::vector<std::string> needs;  // stages whose rows this one reads
  // Computes the stage's rows for one sequence (worker threads; touches only `rows`). Null for
  // the drafting stages, which run_build runs through builder/drafts/drafting.h.
  void (*run)(const StageInput&, SequenceRows&);
  // Writes them, inside the sequence's transaction.
  void (*store)(db::WorkDb&, const std::string& sequence_id, const SequenceRows&, const TemplateSet&);
};

const std::vector<Stage>& stage_table() {
  static const std::vector<Stage> table = {
      {"keyframes", {},
       [](const StageInput& in, SequenceRows& r) { r.frames = key_frames_of(in.ds, in.seq, in.rules); },
       [](db::WorkDb& w, const std::string& sequence_id, const SequenceRows& r, const TemplateSet&) {
         w.replace_frames(sequence_id, r.frames);
       }},
      {"evidence", {"keyframes"},
       [](const StageInput& in, SequenceRows& r) {
         const SequenceTracks tracks = build_tracks(in.ds, in.seq.pairs);
         for (const auto& f : r.frames)
           if (const spd::CoopPair* pair = in.ds.find_coop(f.vehicle_frame))
             r.objects.push_back(build_frame_evidence(in.ds, *pair, tracks, in.seq.ego, in.rules, in.seq.lanes));
           else
             r.objects.emplace_back();
         r.motion = in.seq.motion;
       },
       [](db::WorkDb& w, const std::string&, const SequenceRows& r, const TemplateSet&) {
         for (size_t i = 0; i < r.frames.size(); ++i) w.replace_objects(r.frames[i].sample_id, r.objects[i]);
         w.replace_sequence_motion(r.motion);
       }},
      {"planning", {"keyframes"},
       [](const StageInput& in, SequenceRows& r) {
         for (const auto& f : r.frames) {
           const EgoPose* key = pose_at_time(in.seq.ego, f.vehicle_timestamp_us);
           r.plans.push_back(key ? plan_at(in.seq.ego, *key, in.rules.planning) : PlanningTarget{});
         }
       },
       [](db::WorkDb& w, const std::string&, const SequenceRows& r, const TemplateSet&) {
         for (size_t i = 0; i < r.frames.size(); ++i) w.replace_plan(r.frames[i].sample_id, r.plans[i]);
       }},
      {"cdqa", {"keyframes", "evidence", "planning"},
       [](const StageInput& in, SequenceRows& r) {
         for (size_t i = 0; i < r.frames.size(); ++i)
           r.cdqa.push_back(build_frame_cdqa(r.frames[i], r.objects[i], r.plans[i], in.templates, in.rules));
       },
       [](db::WorkDb& w, const std::string&, const SequenceRows& r, const TemplateSet& t) {
         for (size_t i = 0; i < r.frames.size(); ++i) w.replace_cdqa(r.frames[i].sample_id, r.cdqa[i], t.conditions);
       }},
      {"drafts", {"cdqa"}, nullptr, nullptr},
      {"checks", {"drafts"}, nullptr, nullptr},
  };
  return table;
}

const Stage* find_stage(const std::string& name) {
  for (const auto& s : stage_table())
    if (name == s.name) return &s;
  return nullptr;
}

bool needs(const Stage& s, const std::string& other) {
  return std::find(s.needs.begin(), s.needs.end(), other) != s.needs.end();
}

// A sequence's input rows for `stage`, read from the database.
SequenceRows load_inputs(db::WorkDb& wdb, const Stage& stage, const std::string& sequence_id) {
  SequenceRows r;
  if (stage.needs.empty()) return r;
  r.frames = wdb.frames(sequence_id);
  for (const auto& f : r.frames) {
    if (needs(stage, "evidence")) r.objects.push_back(wdb.objects(f.sample_id));
    if (needs(stage, "planning")) r.plans.push_back(wdb.plan(f.sample_id).value_or(PlanningTarget{}));
  }
  return r;
}

std::string quoted_json_list(const std::vector<std::string>& v) {
  return nlohmann::json(v).dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

// Whether the build must leave the pair out: some reader problem concerns it, its vehicle frame
// or its roadside frame. Building it anyway would mean an identity pose, a zero timestamp or a
// box at a default position standing in for what the file failed to say.
bool pair_affected(const spd::Dataset& ds, const spd::CoopPair& p) {
  if (p.has_problems) return true;
  const spd::VehicleFrame* vf = ds.find_vehicle(p.vehicle_frame);
  const spd::InfraFrame* inf = ds.find_infra(p.infrastructure_frame);
  return vf == nullptr || vf->has_problems || (inf != nullptr && inf->has_problems);
}

// ---------------------------------------------------------------------------------------------
// rules-v3's map rule for motion states: which intersection each sequence is at, each map read
// once and only its lanes where the sequences' cooperative boxes are, and per sequence the rule
// that decides and why. Folded into the evidence stage's digest, so a changed, added or removed
// map redoes the evidence of the sequences it concerns.

using LaneIndexes = std::map<std::string, std::unique_ptr<spd::LaneIndex>>;

// The sequence's intersection_loc, or empty with `why` set.
std::string sequence_location(const Sequence& s, std::string& why) {
  std::vector<std::string> locs;
  for (const spd::VehicleFrame* f : s.vehicle)
    if (!f->intersection_loc.empty() && std::find(locs.begin(), locs.end(), f->intersection_loc) == locs.end())
      locs.push_back(f->intersection_loc);
  if (locs.empty()) why = "its vehicle frames name no intersection_loc";
  else if (locs.size() > 1) why = "its vehicle frames name several intersection_loc values: " + quoted_json_list(locs);
  else if (locs[0].find_first_of("/\\") != std::string::npos || locs[0] == "." || locs[0] == "..")
    why = "intersection_loc " + quoted_json_list(locs) + " is not a file name";
  else return locs[0];
  return "";
}

LaneIndexes attach_maps(const BuildOptions& o, const spd::Dataset& ds, const Rules& rules, std::vector<Sequence>& seqs,
                        BuildReport& report) {
  LaneIndexes indexes;
  if (!uses_map_rule(rules.evidence.motion)) {
    for (Sequence& s : seqs)
      s.motion = {s.id, MotionRule::Track, "", rules.version + " has no map rule (it came with rules-v3)"};
    return indexes;
  }
  const auto t0 = Clock::now();
  std::map<std::string, Eigen::AlignedBox2d> areas;  // per location: where its queried points lie
  std::vector<std::string> loc_of(seqs.size());
  for (size_t i = 0; i < seqs.size(); ++i) {
    Sequence& s = seqs[i];
    std::string why;
    loc_of[i] = sequence_location(s, why);
    s.motion = {s.id, MotionRule::Track, loc_of[i].empty() ? "" : "maps/" + loc_of[i] + ".json", why};
    if (loc_of[i].empty()) continue;
    Eigen::AlignedBox2d& area = areas[loc_of[i]];
    for (const spd::CoopPair* p : s.pairs)
      if (const spd::VehicleFrame* vf = ds.find_vehicle(p->vehicle_frame)) {
        const geom::Rigid3 to_world = spd::vehicle_lidar_to_world(vf->calib);
        for (const auto& l : p->labels) area.extend(Eigen::Vector2d((to_world * l.center).head<2>()));
      }
  }
  std::map<std::string, std::string> map_state;  // per location: the map's hash, or why it is not used
  for (auto& [loc, area] : areas) {
    const std::string rel = "maps/" + loc + ".json";
    // The boxes are placed through the vehicles' calibration here, which may be a few metres off.
    constexpr double kMargin = 10.0;
    if (!area.isEmpty())
      area.extend(area.min() - Eigen::Vector2d(kMargin, kMargin)).extend(area.max() + Eigen::Vector2d(kMargin, kMargin));
    spd::LaneMap m = spd::read_lane_map(o.spd_root / rel, rel, area);
    if (m.usable()) {
      log(o.log, "map %s: %zu of %d lanes near the sequences, read in %.2f s\n", rel.c_str(), m.lanes.size(),
          m.lanes_in_file, m.read_seconds);
      map_state[loc] = m.sha256;
      indexes[loc] = std::make_unique<spd::LaneIndex>(std::move(m.lanes));
      continue;
    }
    std::string why = "map not used: " + spd::to_string(m.problems.front());
    if (m.problems.size() > 1) why += " (and " + std::to_string(m.problems.size() - 1) + " more problems)";
    log(o.log, "map %s not used, its sequences keep the track rule:\n", rel.c_str());
    for (const auto& p : m.problems) {
      log(o.log, "  %s\n", spd::to_string(p).c_str());
      report.map_problems.push_back(spd::to_string(p));
    }
    map_state[loc] = why;
  }
  for (size_t i = 0; i < seqs.size(); ++i) {
    Sequence& s = seqs[i];
    if (!loc_of[i].empty()) {
      if (auto it = indexes.find(loc_of[i]); it != indexes.end()) {
        s.lanes = it->second.get();
        s.motion.rule = MotionRule::Map;
      } else {
        s.motion.note = map_state[loc_of[i]];
      }
    }
    s.motion_digest = std::string(motion_rule_name(s.motion.rule)) + "|" + s.motion.map_file + "|" +
                      (s.lanes ? map_state[loc_of[i]] : s.motion.note);
  }
  report.map_seconds = since(t0);
  return indexes;
}

void run_rule_stages(const BuildOptions& o, BuildReport& report, bool& committed);

}  // namespace

std::vector<std::string> stage_names() {
  std::vector<std::string> out;
  for (const auto& s : stage_table()) out.push_back(s.name);
  return out;
}

std::vector<std::string> stages_reading(const std::string& stage) {
  std::vector<std::string> out{stage};
  // The table is in data-flow order, so one pass collects the transitive readers.
  for (const auto& s : stage_table())
    for (const auto& n : s.needs)
      if (std::find(out.begin(), out.end(), n) != out.end() &&
          std::find(out.begin(), out.end(), s.name) == out.end()) {
        out.push_back(s.name);
        break;
      }
  out.erase(out.begin());
  return out;
}

BuildReport run_build(const BuildOptions& o) {
  std::string known;
  for (const auto& s : stage_table()) known += std::string(known.empty() ? "" : ", ") + s.name;
  bool any_rule_stage = false;
  for (const auto& name : o.stages) {
    const Stage* s = find_stage(name);
    if (!s) throw std::runtime_error("unknown stage '" + name + "' (expected " + known + ")");
    any_rule_stage |= s->run != nullptr;
  }
  // A bad rules file is refused before anything is written, the lock file included.
  if (any_rule_stage) (void)load_rules(o.rules_file.empty() ? default_rules_path() : o.rules_file);
  // One writer for the whole run: two builds interleaving their stages on one database left
  // rows of one build's stage deleted by the other's (and marked done).
  const db::WriterLock lock(o.work_db, o.wait);
  const bool created = !std::filesystem::exists(o.work_db);
  bool committed = false;
  BuildReport report;
  try {
    if (any_rule_stage) run_rule_stages(o, report, committed);
  } catch (...) {
    // A database this run created and never committed to holds only the schema: remove it, so
    // a failed first build does not look like an empty, valid one.
    if (created && !committed) {
      std::error_code ec;
      for (const char* suffix : {"", "-wal", "-shm", "-journal"})
        std::filesystem::remove(o.work_db.string() + suffix, ec);
    }
    throw;
  }
  const auto has = [&](const char* s) { return std::find(o.stages.begin(), o.stages.end(), s) != o.stages.end(); };
  DraftOptions d = o.drafts;
  d.spd_root = o.spd_root;
  d.work_db = o.work_db;
  d.rules_file = o.rules_file;
  d.templates_dir = o.templates_dir;
  d.log = o.log;
  if (has("drafts")) {
    report.drafts = run_drafts(d);
    const DraftReport& r = *report.drafts;
    log(o.log,
        "stage drafts    %lld items, %lld already drafted; drafted %lld (%lld passed, %lld kept with failures), "
        "%lld without a draft, %lld blocked; %lld requests, %lld cache hits, %lld re-asks, %zu image encodings, %.2f s\n",
        static_cast<long long>(r.items), static_cast<long long>(r.already_drafted), static_cast<long long>(r.drafted),
        static_cast<long long>(r.passed), static_cast<long long>(r.kept_with_failures),
        static_cast<long long>(r.no_draft), static_cast<long long>(r.blocked), static_cast<long long>(r.requests_sent),
        static_cast<long long>(r.cache_hits), static_cast<long long>(r.reasks), r.image_encodings, r.seconds);
    if (const std::string prefix = vlm::describe_prefix(r.prefix); !prefix.empty())
      log(o.log, "stage drafts    %s\n", prefix.c_str());
  }
  if (has("checks")) {
    auto t0 = Clock::now();
    report.checks = run_check_stage(d);
    log(o.log, "stage checks    %lld current versions, %lld pass every check, %lld results changed, %.2f s\n",
        static_cast<long long>(report.checks->versions), static_cast<long long>(report.checks->passed),
        static_cast<long long>(report.checks->changed), since(t0));
  }
  return report;
}

namespace {

void run_rule_stages(const BuildOptions& o, BuildReport& report, bool& committed) {
  const Rules rules = load_rules(o.rules_file.empty() ? default_rules_path() : o.rules_file);
  const SequenceSplit split = load_split(o.split_file.empty() ? default_split_path() : o.split_file);
  const TemplateSet templates = load_templates(o.templates_dir.empty() ? templates_dir() : o.templates_dir);

  auto t_read = Clock::now();
  spd::ReadOptions ro = o.read;
  ro.threads = o.threads;
  ro.check_media = false;
  const spd::Dataset ds = spd::read_dataset(o.spd_root, ro);
  report.read_seconds = since(t_read);
  for (const auto& p : ds.problems) report.problems.push_back(spd::to_string(p));
  report.notes = ds.notes;
  report.label_fixes = ds.label_fixes;
  if (!ds.label_fixes.file.empty())
    log(o.log, "label fixes %s: %zu entries, %zu applied, %zu not found\n",
        spd::escape_control(ds.label_fixes.file).c_str(), ds.label_fixes.entries, ds.label_fixes.applied,
        ds.label_fixes.not_found);
  if (!ds.problems.empty() && !o.allow_problems) {
    std::string msg = o.spd_root.string() + ": the reader found " + std::to_string(ds.problems.size()) +
                      " problem(s) (see covlm inspect; --allow-problems builds without the frames they concern):";
    for (size_t i = 0; i < std::min<size_t>(ds.problems.size(), 20); ++i) msg += "\n  " + report.problems[i];
    throw std::runtime_error(msg);
  }
  log(o.log, "read %zu vehicle, %zu roadside frames, %zu pairs in %.2f s\n", ds.vehicle.size(),
      ds.infra.size(), ds.coop.size(), report.read_seconds);

  // Sequences of the kept splits, from the cooperative pairs the reader had nothing against.
  std::map<std::string, Sequence> by_id;
  for (const auto& p : ds.coop) {
    if (pair_affected(ds, p)) {
      report.excluded_pairs.push_back(p.vehicle_frame);
      continue;
    }
    const std::string sp = split.lookup(p.vehicle_sequence);
    if (std::find(rules.keep_splits.begin(), rules.keep_splits.end(), sp) == rules.keep_splits.end()) {
      by_id[p.vehicle_sequence].split = "";  // dropped
      continue;
    }
    Sequence& s = by_id[p.vehicle_sequence];
    s.id = p.vehicle_sequence;
    s.split = sp;
    s.pairs.push_back(&p);
  }
  std::sort(report.excluded_pairs.begin(), report.excluded_pairs.end());
  std::vector<Sequence> seqs;
  for (auto& [id, s] : by_id) {
    if (s.split.empty() || s.pairs.empty()) {
      ++report.dropped_sequences;
      continue;
    }
    std::sort(s.pairs.begin(), s.pairs.end(), [](auto* a, auto* b) { return a->vehicle_frame < b->vehicle_frame; });
    seqs.push_back(std::move(s));
  }
  {
    std::map<std::string, size_t> index;
    for (size_t i = 0; i < seqs.size(); ++i) index[seqs[i].id] = i;
    for (const auto& f : ds.vehicle) {
      if (f.has_problems) {
        ++report.excluded_vehicle_frames;
        continue;
      }
      if (auto it = index.find(f.sequence_id); it != index.end()) seqs[it->second].vehicle.push_back(&f);
    }
  }
  if (!report.excluded_pairs.empty() || report.excluded_vehicle_frames > 0)
    log(o.log, "problems allowed: left out %zu cooperative pair(s) (vehicle frames %s) and %d vehicle frame(s) of the ego tracks\n",
        report.excluded_pairs.size(), quoted_json_list(report.excluded_pairs).c_str(), report.excluded_vehicle_frames);
  parallel_for(seqs.size(), o.threads, [&](size_t i) {
    seqs[i].ego = build_ego_track(seqs[i].vehicle);
    seqs[i].content_digest = sequence_content_digest(ds, seqs[i].pairs, seqs[i].vehicle);
  });
  const LaneIndexes lane_indexes = attach_maps(o, ds, rules, seqs, report);

  db::WorkDb wdb(o.work_db);
  wdb.check_integrity();
  const std::string base = std::string(kToolkitVersion) + "|" + rules.sha256 + "|" + split.sha256 + "|" +
                           templates.templates_sha256 + "|" + templates.bundle_sha256;
  // Provenance goes in with the first rows this run commits (or alone at the end when every
  // sequence was done already), so a run that fails before writing leaves it as it was.
  bool meta_written = false;
  const auto write_meta = [&] {
    if (meta_written) return;
    wdb.set_meta("toolkit_version", kToolkitVersion);
    wdb.set_meta("rules_version", rules.version);
    wdb.set_meta("rules_file", std::filesystem::path(rules.path).filename().string());
    wdb.set_meta("rules_sha256", rules.sha256);
    wdb.set_meta("split_file", split.path);
    wdb.set_meta("split_sha256", split.sha256);
    wdb.set_meta("templates_version", templates.templates_version);
    wdb.set_meta("templates_sha256", templates.templates_sha256);
    wdb.set_meta("eval_bundle_version", templates.bundle_version);
    wdb.set_meta("eval_bundle_sha256", templates.bundle_sha256);
    wdb.set_meta("spd_root", std::filesystem::absolute(o.spd_root).lexically_normal().string());
    wdb.set_meta("reader_problems", std::to_string(ds.problems.size()));
    wdb.set_meta("reader_problems_allowed", o.allow_problems && !ds.problems.empty() ? "true" : "false");
    wdb.set_meta("reader_problem_list", quoted_json_list(report.problems));
    wdb.set_meta("excluded_pairs", quoted_json_list(report.excluded_pairs));
    wdb.set_meta("reader_rotation_tolerance", std::to_string(ro.rotation_tolerance));
    wdb.set_meta("reader_notes", spd::notes_json(ds).dump());
    wdb.set_meta("label_fixes_file", ds.label_fixes.file);
    wdb.set_meta("label_fixes_sha256", ds.label_fixes.sha256);
    wdb.set_meta("label_fixes_applied", std::to_string(ds.label_fixes.applied));
    wdb.set_meta("label_fixes_not_found", std::to_string(ds.label_fixes.not_found));
    meta_written = true;
  };

  auto digest = [&](const std::string& stage, const Sequence& s) {
    // Only the evidence stage reads the map (the motion rule); the stages reading its rows
    // follow through their cleared marks.
    const std::string extra = stage == "evidence" && !s.motion_digest.empty() ? "|motion " + s.motion_digest : "";
    return sha256_hex(base + "|" + stage + "|" + s.content_digest + extra);
  };

  for (const Stage& stage : stage_table()) {
    if (!stage.run || std::find(o.stages.begin(), o.stages.end(), stage.name) == o.stages.end()) continue;
    auto t0 = Clock::now();
    StageReport sr;
    sr.stage = stage.name;
    std::vector<size_t> pending;
    for (size_t i = 0; i < seqs.size(); ++i) {
      if (wdb.stage_done(stage.name, seqs[i].id, digest(stage.name, seqs[i]))) {
        ++sr.sequences_skipped;
        continue;
      }
      for (const auto& need : stage.needs)
        if (!wdb.stage_done(need, seqs[i].id, digest(need, seqs[i])))
          throw std::runtime_error("stage '" + std::string(stage.name) + "' needs the " + need + " stage for sequence " +
                                   seqs[i].id + " with the current inputs: run --stages " + need + " first");
      pending.push_back(i);
    }

    // Inputs from the database are loaded here, on this thread: a connection is not shared.
    std::vector<SequenceRows> rows(pending.size());
    for (size_t k = 0; k < pending.size(); ++k) rows[k] = load_inputs(wdb, stage, seqs[pending[k]].id);

    parallel_for(pending.size(), o.threads, [&](size_t k) {
      stage.run(StageInput{ds, seqs[pending[k]], rules, templates}, rows[k]);
    });

    const std::vector<std::string> readers = stages_reading(stage.name);
    for (size_t k = 0; k < pending.size(); ++k) {
      const Sequence& s = seqs[pending[k]];
      db::Transaction tx(wdb.conn());
      // The rows read above are the current ones only while the stages that wrote them are
      // still marked done with the same digests (rewriting a stage clears its readers' marks in
      // the same transaction): recheck inside the transaction that writes.
      for (const auto& need : stage.needs)
        if (!wdb.stage_done(need, s.id, digest(need, s)))
          throw std::runtime_error("stage '" + std::string(stage.name) + "', sequence " + s.id + ": its " + need +
                                   " rows changed while it ran (another writer?); run the build again");
      write_meta();
      stage.store(wdb, s.id, rows[k], templates);
      wdb.clear_stages(readers, s.id);
      wdb.mark_stage_done(stage.name, s.id, digest(stage.name, s));
      tx.commit();
      committed = true;
      sr.frames += static_cast<int>(rows[k].frames.size());
      ++sr.sequences_run;
    }
    sr.seconds = since(t0);
    log(o.log, "stage %-9s %3d sequences run, %3d already done, %5d frames, %.2f s\n", stage.name,
        sr.sequences_run, sr.sequences_skipped, sr.frames, sr.seconds);
    report.stages.push_back(sr);
  }
  if (!meta_written) {
    db::Transaction tx(wdb.conn());
    write_meta();
    tx.commit();
    committed = true;
  }
}

}  // namespace
}  // namespace covlm
