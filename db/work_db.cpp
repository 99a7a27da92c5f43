#include "db/work_db.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <initializer_list>
#include <stdexcept>
#include <utility>

#include "db/audit_db.h"
#include "db/drafts_db.h"
#include "db/review_db.h"
#include "db/request_cache.h"
#include "db/review_retractions.h"

namespace covlm::db {
namespace {

using json = nlohmann::json;

constexpr const char* kSchemaV1 = R"sql(
CREATE TABLE IF NOT EXISTS meta(
  key TEXT PRIMARY KEY,
  value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS stage_progress(
  stage TEXT NOT NULL,
  sequence_id TEXT NOT NULL,
  digest TEXT NOT NULL,
  PRIMARY KEY(stage, sequence_id));
CREATE TABLE IF NOT EXISTS frames(
  sample_id TEXT PRIMARY KEY,
  split TEXT NOT NULL,
  sequence_id TEXT NOT NULL,
  vehicle_frame TEXT NOT NULL,
  infra_frame TEXT NOT NULL,
  roadside_present INTEGER NOT NULL,
  vehicle_ts INTEGER NOT NULL,
  infra_ts INTEGER NOT NULL,
  ego_image TEXT NOT NULL,
  infra_image TEXT NOT NULL,
  complete_horizon INTEGER NOT NULL);
CREATE INDEX IF NOT EXISTS frames_by_sequence ON frames(sequence_id, vehicle_frame);
CREATE TABLE IF NOT EXISTS objects(
  sample_id TEXT NOT NULL REFERENCES frames(sample_id) ON DELETE CASCADE,
  object_index INTEGER NOT NULL,
  coop_token TEXT NOT NULL,
  track_id TEXT NOT NULL,
  category TEXT NOT NULL,
  category_raw TEXT NOT NULL,
  source TEXT NOT NULL,
  ego_label_token TEXT NOT NULL,
  infra_label_token TEXT NOT NULL,
  ego_match_m REAL NOT NULL,
  infra_match_m REAL NOT NULL,
  local_x REAL NOT NULL,
  local_y REAL NOT NULL,
  x_lateral REAL NOT NULL,
  y_forward REAL NOT NULL,
  distance_m REAL NOT NULL,
  bearing_deg REAL NOT NULL,
  position_bin TEXT NOT NULL,
  speed_mps REAL NOT NULL,
  yaw_rad REAL NOT NULL,
  heading TEXT NOT NULL,
  motion_state TEXT NOT NULL,
  smoothed_speed_mps REAL NOT NULL,
  yaw_change_deg REAL NOT NULL,
  track_frames_in_window INTEGER NOT NULL,
  window_extent_sec REAL NOT NULL,
  future_distance_m REAL,
  PRIMARY KEY(sample_id, object_index));
CREATE TABLE IF NOT EXISTS plans(
  sample_id TEXT PRIMARY KEY REFERENCES frames(sample_id) ON DELETE CASCADE,
  complete INTEGER NOT NULL,
  waypoints TEXT NOT NULL,
  v0 REAL NOT NULL,
  v_first REAL NOT NULL,
  v_last REAL NOT NULL,
  psi REAL NOT NULL,
  command TEXT NOT NULL,
  command_id INTEGER NOT NULL,
  maneuver TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS catalog(
  sample_id TEXT NOT NULL REFERENCES frames(sample_id) ON DELETE CASCADE,
  position INTEGER NOT NULL,
  token TEXT NOT NULL,
  released_id TEXT NOT NULL,
  object_index INTEGER NOT NULL,
  PRIMARY KEY(sample_id, position));
CREATE TABLE IF NOT EXISTS cdqa_items(
  sample_id TEXT NOT NULL REFERENCES frames(sample_id) ON DELETE CASCADE,
  position INTEGER NOT NULL,
  template_id TEXT NOT NULL,
  use TEXT NOT NULL,
  answer_source TEXT NOT NULL,
  question_released TEXT NOT NULL,
  question_neutral TEXT NOT NULL,
  slot_tokens TEXT NOT NULL,
  rule_answer TEXT NOT NULL,
  rule_fields TEXT NOT NULL,
  eligible INTEGER NOT NULL,
  exclusion_reason TEXT NOT NULL,
  PRIMARY KEY(sample_id, template_id));
CREATE TABLE IF NOT EXISTS eval_bundles(
  sample_id TEXT NOT NULL REFERENCES frames(sample_id) ON DELETE CASCADE,
  position INTEGER NOT NULL,
  condition TEXT NOT NULL,
  bundle TEXT NOT NULL,
  PRIMARY KEY(sample_id, condition));
)sql";

// Version 2: the drafting request cache (db/request_cache.h).
constexpr const char* kSchemaV2 = kRequestCacheSchema;

// Version 5: each object's own next 3 s, which drafted behaviour answers are held to (NULL until
// the evidence stage runs again, and for objects not observed 3 s later).
// Each object's own next 3 s and its SPD class beside the public category. Added only where
// missing: a file whose objects table was created by a newer toolkit's version-1 schema already
// has them. An older file's objects keep their SPD words until the evidence stage runs again
// (the export refuses them until then).
void migrate_objects_v6(Connection& c) {
  const std::pair<const char*, const char*> columns[] = {{"future_speed_mps", "REAL"},
                                                         {"future_heading_change_deg", "REAL"},
                                                         {"future_lateral_m", "REAL"},
                                                         {"category_raw", "TEXT NOT NULL DEFAULT ''"}};
  for (const auto& [column, type] : columns) {
    Statement has(c, "SELECT 1 FROM pragma_table_info('objects') WHERE name = ?");
    has.bind(1, column);
    if (!has.step()) c.exec(std::string("ALTER TABLE objects ADD COLUMN ") + column + " " + type);
  }
}

// Version 8: per sequence, the rule that decided its stationary objects (map or track) and why.
constexpr const char* kSchemaV8 = R"sql(
CREATE TABLE IF NOT EXISTS sequence_motion(
  sequence_id TEXT PRIMARY KEY,
  motion_rule TEXT NOT NULL CHECK(motion_rule IN ('map', 'track')),
  map_file TEXT NOT NULL,
  note TEXT NOT NULL);
)sql";

// Version 10: each object's from_side, as its cooperative label says it (veh, inf, coop), beside
// the source view the L1 rule derives, so `covlm stats` can show where the two agree. Empty in
// rows written before, until the evidence stage runs again.
void migrate_objects_v10(Connection& c) {
  Statement has(c, "SELECT 1 FROM pragma_table_info('objects') WHERE name = 'from_side'");
  if (!has.step()) c.exec("ALTER TABLE objects ADD COLUMN from_side TEXT NOT NULL DEFAULT ''");
}

json to_json_or_null(const std::string& s) { return s.empty() ? json() : json::parse(s); }

// A derived number that is not finite (a speed over a zero time step, a distance from a 1e308
// coordinate) must never be stored: SQLite would keep it, JSON would print it as null and the
// text as "inf m". The stage fails instead, naming the frame and the field.
void require_finite(const std::string& sample_id, const char* what, std::initializer_list<std::pair<const char*, double>> values) {
  for (const auto& [field, v] : values)
    if (!std::isfinite(v))
      throw std::runtime_error(sample_id + ": " + what + " field " + field + " is not a finite number (" +
                               std::to_string(v) + "); refusing to store it (covlm inspect names the input at fault)");
}

}  // namespace

WorkDb::WorkDb(const std::filesystem::path& path, Durability durability)
    : conn_(std::make_unique<Connection>(path, /*create=*/true, durability)) {
  migrate();
}

WorkDb::WorkDb(const std::filesystem::path& path, Connection::ReadOnly ro)
    : conn_(std::make_unique<Connection>(path, ro)) {
  int v = conn_->user_version();
  if (v == 0) throw SqliteError(path.string() + ": not a work database (no schema; run covlm build first)");
  if (v < kSchemaVersion) {
    const std::string dir = std::filesystem::absolute(path).parent_path().string();
    if (::access(path.c_str(), W_OK) != 0 || ::access(dir.c_str(), W_OK) != 0)
      throw SqliteError(path.string() + ": schema version " + std::to_string(v) + " is older than this toolkit's " +
                        std::to_string(kSchemaVersion) +
                        " and the file is read-only; migrate a writable copy first (any writing command does)");
    conn_.reset();
    { WorkDb migrate_once(path); }
    conn_ = std::make_unique<Connection>(path, ro);
    v = conn_->user_version();
  }
  if (v > kSchemaVersion)
    throw SqliteError(path.string() + ": schema version " + std::to_string(v) + " is newer than this toolkit's " +
                      std::to_string(kSchemaVersion));
}

void WorkDb::migrate() {
  Connection& c = *conn_;
  const int v = c.user_version();
  if (v > kSchemaVersion)
    throw SqliteError(c.path() + ": schema version " + std::to_string(v) +
                      " is newer than this toolkit's " + std::to_string(kSchemaVersion));
  if (v == kSchemaVersion) return;
  Transaction tx(c);
  if (v < 1) c.exec(kSchemaV1);
  if (v < 2) c.exec(kSchemaV2);
  if (v < 3) c.exec(drafts_schema_v3());
  if (v < 4) c.exec(review_schema_v4());
  if (v < 5) migrate_review_v5(c);
  if (v < 6) migrate_objects_v6(c);
  if (v < 7) migrate_review_v7(c);
  if (v < 8) c.exec(kSchemaV8);
  if (v < 9) migrate_review_v9(c);
  if (v < 10) migrate_objects_v10(c);
  c.set_user_version(kSchemaVersion);
  tx.commit();
}

void WorkDb::set_meta(const std::string& key, const std::string& value) {
  Statement s(*conn_, "INSERT INTO meta(key, value) VALUES(?, ?) ON CONFLICT(key) DO UPDATE SET value = excluded.value");
  s.bind(1, key).bind(2, value).run();
}

std::optional<std::string> WorkDb::meta(const std::string& key) {
  Statement s(*conn_, "SELECT value FROM meta WHERE key = ?");
  s.bind(1, key);
  if (!s.step()) return std::nullopt;
  return s.text(0);
}

std::map<std::string, std::string> WorkDb::all_meta() {
  std::map<std::string, std::string> out;
  Statement s(*conn_, "SELECT key, value FROM meta ORDER BY key");
  while (s.step()) out[s.text(0)] = s.text(1);
  return out;
}

bool WorkDb::stage_done(const std::string& stage, const std::string& sequence_id, const std::string& digest) {
  Statement s(*conn_, "SELECT digest FROM stage_progress WHERE stage = ? AND sequence_id = ?");
  s.bind(1, stage).bind(2, sequence_id);
  return s.step() && s.text(0) == digest;
}

void WorkDb::mark_stage_done(const std::string& stage, const std::string& sequence_id, const std::string& digest) {
  Statement s(*conn_, "INSERT INTO stage_progress(stage, sequence_id, digest) VALUES(?, ?, ?) "
                     "ON CONFLICT(stage, sequence_id) DO UPDATE SET digest = excluded.digest");
  s.bind(1, stage).bind(2, sequence_id).bind(3, digest).run();
}

void WorkDb::check_integrity() {
  Statement s(*conn_, "PRAGMA quick_check");
  std::string report;
  while (s.step()) {
    const std::string line = s.text(0);
    if (line == "ok") continue;
    if (!report.empty()) report += "; ";
    report += line;
    if (report.size() > 300) break;
  }
  if (!report.empty())
    throw SqliteError(conn_->path() + ": the work database is corrupt (PRAGMA quick_check: " + report +
                      "); restore it from a copy, or delete it and build again");
}

void WorkDb::clear_stages(const std::vector<std::string>& dependants, const std::string& sequence_id) {
  Statement s(*conn_, "DELETE FROM stage_progress WHERE stage = ? AND sequence_id = ?");
  for (const auto& d : dependants) {
    ResetGuard g(s);
    s.bind(1, d).bind(2, sequence_id).run();
  }
}

int WorkDb::stage_sequences_done(const std::string& stage) {
  Statement s(*conn_, "SELECT COUNT(*) FROM stage_progress WHERE stage = ?");
  s.bind(1, stage);
  s.step();
  return s.integer(0);
}

void WorkDb::replace_frames(const std::string& sequence_id, const std::vector<FrameRecord>& frames) {
  // ON DELETE CASCADE removes the frames' rows in every later layer too.
  Statement del(*conn_, "DELETE FROM frames WHERE sequence_id = ?");
  del.bind(1, sequence_id).run();
  Statement del_motion(*conn_, "DELETE FROM sequence_motion WHERE sequence_id = ?");
  del_motion.bind(1, sequence_id).run();
  Statement s(*conn_, "INSERT INTO frames(sample_id, split, sequence_id, vehicle_frame, infra_frame, "
                     "roadside_present, vehicle_ts, infra_ts, ego_image, infra_image, complete_horizon) "
                     "VALUES(?,?,?,?,?,?,?,?,?,?,?)");
  for (const auto& f : frames) {
    ResetGuard g(s);
    s.bind(1, f.sample_id).bind(2, f.split).bind(3, f.sequence_id).bind(4, f.vehicle_frame)
        .bind(5, f.infra_frame).bind(6, f.roadside_present ? 1 : 0).bind(7, f.vehicle_timestamp_us)
        .bind(8, f.infra_timestamp_us).bind(9, f.ego_image).bind(10, f.infra_image)
        .bind(11, f.complete_horizon ? 1 : 0).run();
  }
}

std::vector<FrameRecord> WorkDb::frames(const std::string& sequence_id) {
  std::string sql = "SELECT sample_id, split, sequence_id, vehicle_frame, infra_frame, roadside_present, "
                    "vehicle_ts, infra_ts, ego_image, infra_image, complete_horizon FROM frames";
  if (!sequence_id.empty()) sql += " WHERE sequence_id = ?";
  sql += " ORDER BY sequence_id, vehicle_frame";
  Statement s(*conn_, sql);
  if (!sequence_id.empty()) s.bind(1, sequence_id);
  std::vector<FrameRecord> out;
  while (s.step()) {
    FrameRecord f;
    f.sample_id = s.text(0);
    f.split = s.text(1);
    f.sequence_id = s.text(2);
    f.vehicle_frame = s.text(3);
    f.infra_frame = s.text(4);
    f.roadside_present = s.integer(5) != 0;
    f.vehicle_timestamp_us = s.int64(6);
    f.infra_timestamp_us = s.int64(7);
    f.ego_image = s.text(8);
    f.infra_image = s.text(9);
    f.complete_horizon = s.integer(10) != 0;
    out.push_back(std::move(f));
  }
  return out;
}

std::vector<std::string> WorkDb::sequences() {
  Statement s(*conn_, "SELECT DISTINCT sequence_id FROM frames ORDER BY sequence_id");
  std::vector<std::string> out;
  while (s.step()) out.push_back(s.text(0));
  return out;
}

void WorkDb::replace_sequence_motion(const SequenceMotionRecord& r) {
  Statement s(*conn_, "INSERT INTO sequence_motion(sequence_id, motion_rule, map_file, note) VALUES(?,?,?,?) "
                     "ON CONFLICT(sequence_id) DO UPDATE SET motion_rule=excluded.motion_rule, "
                     "map_file=excluded.map_file, note=excluded.note");
  s.bind(1, r.sequence_id).bind(2, std::string(motion_rule_name(r.rule))).bind(3, r.map_file).bind(4, r.note).run();
}

std::vector<SequenceMotionRecord> WorkDb::sequence_motion() {
  Statement s(*conn_, "SELECT sequence_id, motion_rule, map_file, note FROM sequence_motion ORDER BY sequence_id");
  std::vector<SequenceMotionRecord> out;
  while (s.step())
    out.push_back({s.text(0), parse_motion_rule(s.text(1)).value_or(MotionRule::Track), s.text(2), s.text(3)});
  return out;
}

void WorkDb::replace_objects(const std::string& sample_id, const std::vector<ObjectRecord>& objects) {
  Statement del(*conn_, "DELETE FROM objects WHERE sample_id = ?");
  del.bind(1, sample_id).run();
  Statement s(*conn_,
              "INSERT INTO objects(sample_id, object_index, coop_token, track_id, category, category_raw, "
              "source, ego_label_token, infra_label_token, ego_match_m, infra_match_m, local_x, local_y, "
              "x_lateral, y_forward, distance_m, bearing_deg, position_bin, speed_mps, yaw_rad, heading, "
              "motion_state, smoothed_speed_mps, yaw_change_deg, track_frames_in_window, window_extent_sec, "
              "future_distance_m, future_speed_mps, future_heading_change_deg, future_lateral_m, from_side) "
              "VALUES(?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)");
  for (const auto& o : objects) {
    require_finite(sample_id, ("object " + std::to_string(o.object_index)).c_str(),
                   {{"ego_match_m", o.ego_match_m}, {"infra_match_m", o.infra_match_m}, {"local_x", o.local_x},
                    {"local_y", o.local_y}, {"x_lateral", o.x_lateral}, {"y_forward", o.y_forward},
                    {"distance_m", o.distance_m}, {"bearing_deg", o.bearing_deg}, {"speed_mps", o.speed_mps},
                    {"yaw_rad", o.yaw_rad}, {"smoothed_speed_mps", o.smoothed_speed_mps},
                    {"yaw_change_deg", o.yaw_change_deg}, {"window_extent_sec", o.window_extent_sec},
                    {"future_distance_m", o.future_distance_m.value_or(0.0)}});
    ResetGuard g(s);
    s.bind(1, sample_id).bind(2, o.object_index).bind(3, o.coop_token).bind(4, o.track_id)
        .bind(5, o.category).bind(6, o.category_raw).bind(7, source_view_name(o.source))
        .bind(8, o.ego_label_token).bind(9, o.infra_label_token).bind(10, o.ego_match_m)
        .bind(11, o.infra_match_m).bind(12, o.local_x).bind(13, o.local_y).bind(14, o.x_lateral)
        .bind(15, o.y_forward).bind(16, o.distance_m).bind(17, o.bearing_deg).bind(18, o.position_bin)
        .bind(19, o.speed_mps).bind(20, o.yaw_rad).bind(21, relative_heading_name(o.heading))
        .bind(22, motion_state_name(o.motion)).bind(23, o.smoothed_speed_mps).bind(24, o.yaw_change_deg)
        .bind(25, o.track_frames_in_window).bind(26, o.window_extent_sec).bind(27, o.future_distance_m)
        .bind(28, o.future_speed_mps).bind(29, o.future_heading_change_deg).bind(30, o.future_lateral_m)
        .bind(31, o.from_side)
        .run();
  }
}

std::vector<ObjectRecord> WorkDb::objects(const std::string& sample_id) {
  Statement s(*conn_,
              "SELECT object_index, coop_token, track_id, category, category_raw, source, ego_label_token, "
              "infra_label_token, ego_match_m, infra_match_m, local_x, local_y, x_lateral, y_forward, "
              "distance_m, bearing_deg, position_bin, speed_mps, yaw_rad, heading, motion_state, "
              "smoothed_speed_mps, yaw_change_deg, track_frames_in_window, window_extent_sec, "
              "future_distance_m, future_speed_mps, future_heading_change_deg, future_lateral_m, from_side "
              "FROM objects WHERE sample_id = ? ORDER BY object_index");
  s.bind(1, sample_id);
  std::vector<ObjectRecord> out;
  while (s.step()) {
    ObjectRecord o;
    o.object_index = s.integer(0);
    o.coop_token = s.text(1);
    o.track_id = s.text(2);
    o.category = s.text(3);
    o.category_raw = s.text(4);
    o.source = parse_source_view(s.text(5)).value_or(SourceView::Unmatched);
    o.ego_label_token = s.text(6);
    o.infra_label_token = s.text(7);
    o.ego_match_m = s.real(8);
    o.infra_match_m = s.real(9);
    o.local_x = s.real(10);
    o.local_y = s.real(11);
    o.x_lateral = s.real(12);
    o.y_forward = s.real(13);
    o.distance_m = s.real(14);
    o.bearing_deg = s.real(15);
    o.position_bin = s.text(16);
    o.speed_mps = s.real(17);
    o.yaw_rad = s.real(18);
    const std::string h = s.text(19);
    o.heading = h == "same direction" ? RelativeHeading::Same
                : h == "opposite direction" ? RelativeHeading::Opposite
                : h == "crossing" ? RelativeHeading::Crossing : RelativeHeading::Unknown;
    o.motion = parse_motion_state(s.text(20)).value_or(MotionState::Unknown);
    o.smoothed_speed_mps = s.real(21);
    o.yaw_change_deg = s.real(22);
    o.track_frames_in_window = s.integer(23);
    o.window_extent_sec = s.real(24);
    if (!s.is_null(25)) o.future_distance_m = s.real(25);
    if (!s.is_null(26)) o.future_speed_mps = s.real(26);
    if (!s.is_null(27)) o.future_heading_change_deg = s.real(27);
    if (!s.is_null(28)) o.future_lateral_m = s.real(28);
    o.from_side = s.text(29);
    out.push_back(std::move(o));
  }
  return out;
}

void WorkDb::replace_plan(const std::string& sample_id, const PlanningTarget& p) {
  require_finite(sample_id, "plan", {{"v0", p.v0}, {"v_first", p.v_first}, {"v_last", p.v_last}, {"psi", p.psi}});
  json w = json::array();
  for (const auto& v : p.waypoints) {
    require_finite(sample_id, "plan", {{"waypoint x", v.x()}, {"waypoint y", v.y()}});
    w.push_back({v.x(), v.y()});
  }
  Statement s(*conn_, "INSERT INTO plans(sample_id, complete, waypoints, v0, v_first, v_last, psi, command, "
                     "command_id, maneuver) VALUES(?,?,?,?,?,?,?,?,?,?) ON CONFLICT(sample_id) DO UPDATE SET "
                     "complete=excluded.complete, waypoints=excluded.waypoints, v0=excluded.v0, "
                     "v_first=excluded.v_first, v_last=excluded.v_last, psi=excluded.psi, "
                     "command=excluded.command, command_id=excluded.command_id, maneuver=excluded.maneuver");
  s.bind(1, sample_id).bind(2, p.complete ? 1 : 0).bind(3, w.dump()).bind(4, p.v0).bind(5, p.v_first)
      .bind(6, p.v_last).bind(7, p.psi).bind(8, command_name(p.command))
      .bind(9, static_cast<int>(p.command)).bind(10, std::string(1, p.maneuver)).run();
}

std::optional<PlanningTarget> WorkDb::plan(const std::string& sample_id) {
  Statement s(*conn_, "SELECT complete, waypoints, v0, v_first, v_last, psi, command, maneuver FROM plans "
                     "WHERE sample_id = ?");
  s.bind(1, sample_id);
  if (!s.step()) return std::nullopt;
  PlanningTarget p;
  p.complete = s.integer(0) != 0;
  const json w = json::parse(s.text(1));
  for (size_t i = 0; i < 6 && i < w.size(); ++i) p.waypoints[i] = {w[i][0].get<double>(), w[i][1].get<double>()};
  p.v0 = s.real(2);
  p.v_first = s.real(3);
  p.v_last = s.real(4);
  p.psi = s.real(5);
  p.command = parse_command(s.text(6)).value_or(Command::Unknown);
  const std::string m = s.text(7);
  p.maneuver = m.empty() ? '?' : m[0];
  return p;
}

void WorkDb::replace_cdqa(const std::string& sample_id, const FrameCdqa& cdqa,
                          const std::vector<Condition>& conditions) {
  for (const char* t : {"catalog", "cdqa_items", "eval_bundles"}) {
    Statement d(*conn_, std::string("DELETE FROM ") + t + " WHERE sample_id = ?");
    d.bind(1, sample_id).run();
  }
  Statement c(*conn_, "INSERT INTO catalog(sample_id, position, token, released_id, object_index) VALUES(?,?,?,?,?)");
  for (size_t i = 0; i < cdqa.catalog.size(); ++i) {
    ResetGuard g(c);
    const auto& e = cdqa.catalog[i];
    c.bind(1, sample_id).bind(2, static_cast<int64_t>(i)).bind(3, e.token).bind(4, e.released_id)
        .bind(5, e.object_index).run();
  }
  Statement q(*conn_, "INSERT INTO cdqa_items(sample_id, position, template_id, use, answer_source, "
                     "question_released, question_neutral, slot_tokens, rule_answer, rule_fields, eligible, "
                     "exclusion_reason) VALUES(?,?,?,?,?,?,?,?,?,?,?,?)");
  for (size_t i = 0; i < cdqa.items.size(); ++i) {
    ResetGuard g(q);
    const auto& it = cdqa.items[i];
    q.bind(1, sample_id).bind(2, static_cast<int64_t>(i)).bind(3, it.template_id).bind(4, it.use)
        .bind(5, it.answer_source).bind(6, it.question_released).bind(7, it.question_neutral)
        .bind(8, json(it.slot_tokens).dump()).bind(9, it.rule_answer.is_null() ? std::string() : it.rule_answer.dump())
        .bind(10, it.rule_fields.is_null() ? std::string() : it.rule_fields.dump())
        .bind(11, it.eligible ? 1 : 0).bind(12, it.exclusion_reason).run();
  }
  Statement b(*conn_, "INSERT INTO eval_bundles(sample_id, position, condition, bundle) VALUES(?,?,?,?)");
  for (size_t i = 0; i < cdqa.bundles.size() && i < conditions.size(); ++i) {
    ResetGuard g(b);
    b.bind(1, sample_id).bind(2, static_cast<int64_t>(i)).bind(3, std::string(condition_name(conditions[i]))).bind(4, cdqa.bundles[i].dump()).run();
  }
}

std::vector<CatalogEntry> WorkDb::catalog(const std::string& sample_id) {
  Statement s(*conn_, "SELECT token, released_id, object_index FROM catalog WHERE sample_id = ? ORDER BY position");
  s.bind(1, sample_id);
  std::vector<CatalogEntry> out;
  while (s.step()) out.push_back({s.text(0), s.text(1), s.integer(2)});
  return out;
}

std::vector<CdqaItem> WorkDb::cdqa_items(const std::string& sample_id) {
  Statement s(*conn_, "SELECT template_id, use, answer_source, question_released, question_neutral, slot_tokens, "
                     "rule_answer, rule_fields, eligible, exclusion_reason FROM cdqa_items WHERE sample_id = ? "
                     "ORDER BY position");
  s.bind(1, sample_id);
  std::vector<CdqaItem> out;
  while (s.step()) {
    CdqaItem it;
    it.template_id = s.text(0);
    it.use = s.text(1);
    it.answer_source = s.text(2);
    it.question_released = s.text(3);
    it.question_neutral = s.text(4);
    it.slot_tokens = json::parse(s.text(5)).get<std::vector<std::string>>();
    it.rule_answer = to_json_or_null(s.text(6));
    it.rule_fields = to_json_or_null(s.text(7));
    it.eligible = s.integer(8) != 0;
    it.exclusion_reason = s.text(9);
    out.push_back(std::move(it));
  }
  return out;
}

std::vector<std::pair<std::string, json>> WorkDb::bundles(const std::string& sample_id) {
  Statement s(*conn_, "SELECT condition, bundle FROM eval_bundles WHERE sample_id = ? ORDER BY position");
  s.bind(1, sample_id);
  std::vector<std::pair<std::string, json>> out;
  while (s.step()) out.emplace_back(s.text(0), json::parse(s.text(1)));
  return out;
}

}  // namespace covlm::db
