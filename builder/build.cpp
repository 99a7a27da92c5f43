#include "builder/build.h"

#include <algorithm>
#include <chrono>
#include <cstring>
#include <map>
#include <optional>
#include <stdexcept>

#include "builder/keyframes.h"
#include "builder/layers/cdqa.h"
#include "builder/layers/evidence.h"
#include "builder/layers/planning.h"
#include "builder/layers/templates.h"
#include "builder/paths.h"
#include "builder/rules.h"
#include "builder/spd/reader.h"
#include "builder/spd/transforms.h"
#include "builder/split.h"
#include "builder/util/parallel.h"
#include "builder/util/sha256.h"
#include "covlm/version.h"
#include "db/work_db.h"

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

void run_rule_stages(const BuildOptions& o, BuildReport& report);

}  // namespace

BuildReport run_build(const BuildOptions& o) {
  BuildReport report;
  bool any_rule_stage = false;
  for (const auto& s : o.stages) {
    const bool rule = std::find(db::kRuleStages.begin(), db::kRuleStages.end(), s) != db::kRuleStages.end();
    if (!rule && s != "drafts" && s != "checks")
      throw std::runtime_error("unknown stage '" + s + "' (expected keyframes, evidence, planning, cdqa, drafts, checks)");
    any_rule_stage |= rule;
  }
  if (any_rule_stage) run_rule_stages(o, report);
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

void run_rule_stages(const BuildOptions& o, BuildReport& report) {
  const Rules rules = load_rules(o.rules_file.empty() ? default_rules_path() : o.rules_file);
  const SequenceSplit split = load_split(o.split_file.empty() ? default_split_path() : o.split_file);
  const TemplateSet templates = load_templates(o.templates_dir.empty() ? templates_dir() : o.templates_dir);

  auto t_read = Clock::now();
  spd::ReadOptions ro;
  ro.threads = o.threads;
  ro.check_media = false;
  const spd::Dataset ds = spd::read_dataset(o.spd_root, ro);
  report.read_seconds = since(t_read);
  for (const auto& p : ds.problems) report.problems.push_back(spd::to_string(p));
  if (!ds.problems.empty() && !o.allow_problems) {
    std::string msg = o.spd_root.string() + ": the reader found " + std::to_string(ds.problems.size()) +
                      " problem(s) (see covlm inspect; --allow-problems builds anyway):";
    for (size_t i = 0; i < std::min<size_t>(ds.problems.size(), 20); ++i) msg += "\n  " + report.problems[i];
    throw std::runtime_error(msg);
  }
  log(o.log, "read %zu vehicle, %zu roadside frames, %zu pairs in %.2f s\n", ds.vehicle.size(),
      ds.infra.size(), ds.coop.size(), report.read_seconds);

  // Sequences of the kept splits, from the cooperative pairs.
  std::map<std::string, Sequence> by_id;
  for (const auto& p : ds.coop) {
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
    for (const auto& f : ds.vehicle)
      if (auto it = index.find(f.sequence_id); it != index.end()) seqs[it->second].vehicle.push_back(&f);
  }
  parallel_for(seqs.size(), o.threads, [&](size_t i) {
    seqs[i].ego = build_ego_track(seqs[i].vehicle);
    seqs[i].content_digest = sequence_content_digest(ds, seqs[i].pairs, seqs[i].vehicle);
  });

  db::WorkDb wdb(o.work_db);
  const std::string base = std::string(kToolkitVersion) + "|" + rules.sha256 + "|" + split.sha256 + "|" +
                           templates.templates_sha256 + "|" + templates.bundle_sha256;
  {
    db::Transaction tx(wdb.conn());
    wdb.set_meta("toolkit_version", kToolkitVersion);
    wdb.set_meta("rules_version", rules.version);
    wdb.set_meta("rules_sha256", rules.sha256);
    wdb.set_meta("split_file", split.path);
    wdb.set_meta("split_sha256", split.sha256);
    wdb.set_meta("templates_version", templates.templates_version);
    wdb.set_meta("templates_sha256", templates.templates_sha256);
    wdb.set_meta("eval_bundle_version", templates.bundle_version);
    wdb.set_meta("eval_bundle_sha256", templates.bundle_sha256);
    wdb.set_meta("spd_root", std::filesystem::absolute(o.spd_root).lexically_normal().string());
    tx.commit();
  }

  auto digest = [&](const std::string& stage, const Sequence& s) {
    return sha256_hex(base + "|" + stage + "|" + s.content_digest);
  };

  for (const std::string& stage : db::kRuleStages) {
    if (std::find(o.stages.begin(), o.stages.end(), stage) == o.stages.end()) continue;
    auto t0 = Clock::now();
    StageReport sr;
    sr.stage = stage;
    std::vector<size_t> pending;
    for (size_t i = 0; i < seqs.size(); ++i) {
      if (wdb.stage_done(stage, seqs[i].id, digest(stage, seqs[i]))) {
        ++sr.sequences_skipped;
        continue;
      }
      if (stage != "keyframes" && !wdb.stage_done("keyframes", seqs[i].id, digest("keyframes", seqs[i])))
        throw std::runtime_error("stage '" + stage + "' needs the keyframes stage for sequence " + seqs[i].id +
                                 " with the current inputs: run --stages keyframes first");
      if (stage == "cdqa")
        for (const char* need : {"evidence", "planning"})
          if (!wdb.stage_done(need, seqs[i].id, digest(need, seqs[i])))
            throw std::runtime_error(std::string("stage 'cdqa' needs the ") + need + " stage for sequence " +
                                     seqs[i].id + ": run --stages " + need + " first");
      pending.push_back(i);
    }

    // Inputs from the database are loaded here, on this thread: a connection is not shared.
    std::vector<std::vector<FrameRecord>> frames(pending.size());
    std::vector<std::vector<std::vector<ObjectRecord>>> objects(pending.size());
    std::vector<std::vector<PlanningTarget>> plans(pending.size());
    std::vector<std::vector<FrameCdqa>> cdqa(pending.size());
    if (stage != "keyframes")
      for (size_t k = 0; k < pending.size(); ++k) {
        frames[k] = wdb.frames(seqs[pending[k]].id);
        if (stage == "cdqa")
          for (const auto& f : frames[k]) {
            objects[k].push_back(wdb.objects(f.sample_id));
            plans[k].push_back(wdb.plan(f.sample_id).value_or(PlanningTarget{}));
          }
      }

    parallel_for(pending.size(), o.threads, [&](size_t k) {
      const Sequence& s = seqs[pending[k]];
      if (stage == "keyframes") {
        frames[k] = key_frames_of(ds, s, rules);
      } else if (stage == "evidence") {
        const SequenceTracks tracks = build_tracks(ds, s.pairs);
        for (const auto& f : frames[k])
          if (const spd::CoopPair* pair = ds.find_coop(f.vehicle_frame))
            objects[k].push_back(build_frame_evidence(ds, *pair, tracks, s.ego, rules));
          else
            objects[k].emplace_back();
      } else if (stage == "planning") {
        for (const auto& f : frames[k]) {
          const EgoPose* key = pose_at_time(s.ego, f.vehicle_timestamp_us);
          plans[k].push_back(key ? plan_at(s.ego, *key, rules.planning) : PlanningTarget{});
        }
      } else {
        for (size_t i = 0; i < frames[k].size(); ++i)
          cdqa[k].push_back(build_frame_cdqa(frames[k][i], objects[k][i], plans[k][i], templates, rules));
      }
    });

    for (size_t k = 0; k < pending.size(); ++k) {
      const Sequence& s = seqs[pending[k]];
      db::Transaction tx(wdb.conn());
      if (stage == "keyframes") {
        wdb.replace_frames(s.id, frames[k]);
      } else if (stage == "evidence") {
        for (size_t i = 0; i < frames[k].size(); ++i) wdb.replace_objects(frames[k][i].sample_id, objects[k][i]);
      } else if (stage == "planning") {
        for (size_t i = 0; i < frames[k].size(); ++i) wdb.replace_plan(frames[k][i].sample_id, plans[k][i]);
      } else {
        for (size_t i = 0; i < frames[k].size(); ++i)
          wdb.replace_cdqa(frames[k][i].sample_id, cdqa[k][i], templates.conditions);
      }
      wdb.clear_later_stages(stage, s.id);
      wdb.mark_stage_done(stage, s.id, digest(stage, s));
      tx.commit();
      sr.frames += static_cast<int>(frames[k].size());
      ++sr.sequences_run;
    }
    sr.seconds = since(t0);
    log(o.log, "stage %-9s %3d sequences run, %3d already done, %5d frames, %.2f s\n", stage.c_str(),
        sr.sequences_run, sr.sequences_skipped, sr.frames, sr.seconds);
    report.stages.push_back(sr);
  }
}

}  // namespace
}  // namespace covlm
